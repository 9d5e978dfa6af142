r"""Domain groups: what a *domain* is when training draws scenes per domain
(MGTP's tasks, :mod:`metatra_pyg.meta.tasks`, and ERM's
:obj:`"domain_balanced"` sampling,
:func:`metatra_pyg.engine.train.epoch_loader`),
the :obj:`domain_groups` option of both.

By default (:obj:`None` or :obj:`"scene_labels"`) every scene label of the
dataset is a domain. On ETH-UCY these are the labels of
:obj:`~metatra_pyg.datasets.eth_ucy.SCENE_DOMAIN`, i.e. six source domains on
most folds: zara3 and uni_examples are labels of their own, although they
come from the zara and univ scenes. The preset :obj:`"merged"` makes the
domains the source scenes of the five-fold protocol instead: uni_examples
joins univ and zara3 joins zara2 (zara1 on the zara2 fold), so there are
four source domains on the eth, hotel, zara1 and zara2 folds (on the univ
fold, univ is the target, and uni_examples stays a domain of its own:
five). A dict maps labels to groups (see :func:`resolve_domain_groups`);
labels it does not name stay domains of their own. The grouping only changes
which scenes are drawn together; the scenes keep their labels.
"""
from typing import Dict, List, Optional, Tuple, Union

import torch
from torch import Tensor

#: Presets of :obj:`domain_groups`: label -> candidate groups, the first
#: candidate that is a domain of the dataset wins (see
#: :func:`resolve_domain_groups`).
DOMAIN_GROUP_PRESETS: Dict[str, Dict[str, Tuple[str, ...]]] = {
    'scene_labels': {},
    'merged': {'uni_examples': ('univ', ), 'zara3': ('zara2', 'zara1')},
}

#: A :obj:`domain_groups` option: :obj:`None`, a preset name or a dict.
DomainGroups = Optional[Union[str, Dict[str, Union[str, List[str]]]]]


def check_domain_groups(groups: DomainGroups) -> None:
    r"""Raises :obj:`ValueError` unless :obj:`groups` is a valid
    :obj:`domain_groups` option (see :func:`resolve_domain_groups`)."""
    if groups is None:
        return
    if isinstance(groups, str):
        if groups not in DOMAIN_GROUP_PRESETS:
            raise ValueError(f'unknown domain_groups preset {groups!r}; '
                             f'expected one of {tuple(DOMAIN_GROUP_PRESETS)} '
                             f'or a dict of label -> group')
        return
    if not isinstance(groups, dict):
        raise ValueError(f'domain_groups must be None, a preset name or a '
                         f'dict of label -> group (got {groups!r})')
    for label, target in groups.items():
        targets = [target] if isinstance(target, str) else target
        valid = (isinstance(label, str) and isinstance(targets, (list, tuple))
                 and len(targets) > 0
                 and all(isinstance(t, str) for t in targets))
        if not valid:
            raise ValueError(f'domain_groups maps a label to a group name or '
                             f'a non-empty list of candidate group names '
                             f'(got {label!r}: {target!r})')


def resolve_domain_groups(groups: DomainGroups,
                          domains: List[str]) -> Dict[str, str]:
    r"""The group of every domain label of a dataset.

    Args:
        groups: :obj:`None` or :obj:`"scene_labels"` (every label is its own
            group), :obj:`"merged"` (ETH-UCY's source scenes, see the module
            docstring) or a dict mapping labels to a group name, or to a list
            of candidate group names of which the first that is itself a
            label of :obj:`domains` is taken (a label none of whose
            candidates is present stays its own group). Labels the dict does
            not name stay their own group.
        domains (List[str]): The labels present in the dataset.

    Returns:
        Dict[str, str]: label -> group, for every label of :obj:`domains`.
    """
    check_domain_groups(groups)
    if groups is None or isinstance(groups, str):
        groups = DOMAIN_GROUP_PRESETS[groups or 'scene_labels']
    present = set(domains)
    out = {}
    for label in domains:
        target = groups.get(label, label)
        if isinstance(target, str):
            out[label] = target
        else:
            out[label] = next((t for t in target if t in present), label)
    return out


def group_domain_indices(domain_indices: Dict[str, Tensor],
                         groups: DomainGroups) -> Dict[str, Tensor]:
    r"""Scene indices per domain group (see :func:`resolve_domain_groups`).

    Groups come in the order of their first label in :obj:`domain_indices`,
    and a group's indices in the order of its labels there (so without
    grouping the result equals :obj:`domain_indices`).
    """
    mapping = resolve_domain_groups(groups, list(domain_indices))
    parts: Dict[str, List[Tensor]] = {}
    for label, idx in domain_indices.items():
        parts.setdefault(mapping[label], []).append(idx)
    return {g: idx[0] if len(idx) == 1 else torch.cat(idx)
            for g, idx in parts.items()}
