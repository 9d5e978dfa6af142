r"""Encoder features per agent and how well they tell domains apart.

The paper claims that MGTP aligns the feature distributions of the source
and target domains (its t-SNE figure). This module turns the claim into
numbers: :func:`encoder_features` collects a trained model's past encodings
(``model.encode(batch)[0]``, one row per agent) with the domain label of each
agent's scene, and :func:`domain_probe` measures how separable the domains
are in that space:

* the cross-validated accuracy of a linear (multinomial logistic) domain
  classifier on class-balanced samples, against chance ``1 / num_domains``;
* the silhouette score of the domain labels (``-1..1``; near 0 means the
  domains overlap).

Lower is better aligned on both. Features are standardized per dimension
(statistics of the training folds only) before the classifier.
"""
from typing import Dict, List, Optional, Sequence, Tuple

import torch
from torch import Tensor
from torch_geometric.loader import DataLoader


@torch.inference_mode()
def encoder_features(model, dataset, batch_size: int = 128,
                     domain_of: Optional[Dict[str, str]] = None,
                     ) -> Tuple[Tensor, List[str]]:
    r"""Past encodings of every agent of :obj:`dataset`.

    Args:
        model: A learned predictor with ``encode(batch) -> (h, past)`` and
            ``node_types`` (e.g. :class:`~metatra_pyg.models.MetaTra`),
            whose ``h`` :obj:`[N, F]` concatenates the node types in
            :obj:`model.node_types` order.
        dataset: Scenes with a string ``domain`` attribute.
        batch_size (int): Scenes per batch.
        domain_of (Dict[str, str], optional): Maps scene labels to the domain
            reported (e.g. :func:`~metatra_pyg.data.domains.
            resolve_domain_groups`); unmapped labels stay as they are.

    Returns:
        Features :obj:`[N, F]` (float32) and the domain of each agent.
    """
    domain_of = domain_of or {}
    model.eval()
    features, domains = [], []
    for batch in DataLoader(dataset, batch_size=batch_size):
        h, _ = model.encode(batch)
        labels = batch.domain if isinstance(batch.domain, list) \
            else [batch.domain]
        for nt in model.node_types:
            for scene in batch[nt].batch.tolist():
                domains.append(domain_of.get(labels[scene], labels[scene]))
        features.append(h.float())
    if not features:
        raise ValueError('encoder_features: the dataset holds no scene')
    return torch.cat(features), domains


def balanced_sample(domains: Sequence[str], per_domain: int,
                    generator: Optional[torch.Generator] = None
                    ) -> Tensor:
    r"""Indices of at most :obj:`per_domain` agents of every domain, the
    same number for each (the smallest domain's size when it is smaller),
    drawn without replacement."""
    names = sorted(set(domains))
    if not names:
        raise ValueError('balanced_sample: no agents')
    by_domain = {d: [i for i, x in enumerate(domains) if x == d]
                 for d in names}
    n = min(per_domain, *(len(v) for v in by_domain.values()))
    picked = []
    for d in names:
        idx = torch.tensor(by_domain[d])
        picked.append(idx[torch.randperm(len(idx), generator=generator)[:n]])
    return torch.cat(picked)


def silhouette(x: Tensor, labels: Tensor) -> float:
    r"""Mean silhouette coefficient of :obj:`labels` :obj:`[N]` (integers)
    for points :obj:`x` :obj:`[N, F]`, Euclidean distance; every label needs
    at least two points."""
    names, labels = torch.unique(labels, return_inverse=True)
    if len(names) < 2:
        raise ValueError('silhouette needs at least two labels')
    dist = torch.cdist(x.double(), x.double())
    onehot = torch.nn.functional.one_hot(labels, len(names)).double()
    counts = onehot.sum(0)
    if bool((counts < 2).any()):
        raise ValueError('silhouette needs two points of every label')
    mean_to = dist @ onehot / counts  # [N, L] mean distance to each label
    own = onehot.bool()
    a = (mean_to[own] * counts[labels] / (counts[labels] - 1))  # no self
    b = mean_to.masked_fill(own, float('inf')).min(1).values
    return float(((b - a) / torch.maximum(a, b)).mean())


def linear_probe_accuracy(x: Tensor, labels: Tensor, folds: int = 5,
                          epochs: int = 200, weight_decay: float = 1e-3,
                          seed: int = 0) -> float:
    r"""Cross-validated accuracy of a multinomial logistic classifier.

    Args:
        x (Tensor): Features :obj:`[N, F]`.
        labels (Tensor): Integer labels :obj:`[N]`.
        folds (int): Folds of the cross-validation (a random partition).
        epochs (int): Full-batch L-BFGS iterations per fold.
        weight_decay (float): L2 penalty on the weights.
        seed (int): Seed of the partition.

    Returns:
        float: Accuracy on the held-out folds, all predictions pooled.
    """
    names, labels = torch.unique(labels, return_inverse=True)
    n = x.size(0)
    if folds < 2 or n < folds:
        raise ValueError(f'need at least {max(folds, 2)} points and 2 folds')
    order = torch.randperm(n, generator=torch.Generator().manual_seed(seed))
    correct = 0
    x = x.double()
    for part in order.chunk(folds):
        train = torch.ones(n, dtype=torch.bool)
        train[part] = False
        mean = x[train].mean(0)
        std = x[train].std(0).clamp_min(1e-8)
        xs = (x - mean) / std
        linear = torch.nn.Linear(x.size(1), len(names), dtype=torch.float64)
        torch.nn.init.zeros_(linear.weight)
        torch.nn.init.zeros_(linear.bias)
        opt = torch.optim.LBFGS(linear.parameters(), max_iter=epochs,
                                line_search_fn='strong_wolfe')

        def closure():
            opt.zero_grad()
            loss = torch.nn.functional.cross_entropy(
                linear(xs[train]), labels[train]) + \
                weight_decay * linear.weight.square().sum()
            loss.backward()
            return loss

        with torch.enable_grad():
            opt.step(closure)
        with torch.no_grad():
            pred = linear(xs[part]).argmax(1)
        correct += int((pred == labels[part]).sum())
    return correct / n


def domain_probe(features: Tensor, domains: Sequence[str],
                 per_domain: int = 300, seed: int = 0) -> Dict:
    r"""How separable the domains of :obj:`features` are.

    Args:
        features (Tensor): :obj:`[N, F]`, e.g. from :func:`encoder_features`.
        domains (Sequence[str]): The domain of each row.
        per_domain (int): Agents drawn per domain (the same number for
            each, see :func:`balanced_sample`).
        seed (int): Seed of the sample and of the cross-validation.

    Returns:
        Dict: :obj:`domains` (names), :obj:`per_domain` (agents used per
        domain), :obj:`chance`, :obj:`probe_accuracy` (5-fold linear
        classifier) and :obj:`silhouette`.
    """
    if len(domains) != features.size(0):
        raise ValueError(f'{features.size(0)} feature rows but '
                         f'{len(domains)} domain labels')
    names = sorted(set(domains))
    if len(names) < 2:
        raise ValueError('domain_probe needs at least two domains')
    gen = torch.Generator().manual_seed(seed)
    idx = balanced_sample(domains, per_domain, gen)
    index = {d: i for i, d in enumerate(names)}
    labels = torch.tensor([index[domains[i]] for i in idx.tolist()])
    x = features[idx]
    return {'domains': names, 'per_domain': len(idx) // len(names),
            'chance': 1 / len(names),
            'probe_accuracy': linear_probe_accuracy(x, labels, seed=seed),
            'silhouette': silhouette(x, labels)}
