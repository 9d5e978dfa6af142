r"""Every dataset class takes the one constructor contract of
:class:`~metatra_pyg.datasets.TrajectoryDataset` (docs/architecture.md):
:obj:`Cls(root, split, *, target, obs_len, pred_len, relations, transform,
pre_transform, force_reload, ...)`, the options keyword-only."""
import inspect

import pytest

from metatra_pyg.datasets import registry

CONTRACT = ('target', 'obs_len', 'pred_len', 'relations', 'transform',
            'pre_transform', 'force_reload', 'min_agents', 'processed_dir',
            'pre_filter')


@pytest.mark.parametrize('name', sorted(registry.DATASETS))
def test_every_dataset_takes_the_contract(name):
    params = inspect.signature(registry.dataset_class(name)).parameters
    positional = [p for p in params.values()
                  if p.kind is inspect.Parameter.POSITIONAL_OR_KEYWORD]
    assert [p.name for p in positional] == ['root', 'split'], name
    assert positional[0].default is None
    for option in CONTRACT:
        if option in ('obs_len', 'pred_len') and option not in params:
            continue  # fixed by the protocol (e.g. NBA's horizons)
        assert option in params, (name, option)
        assert params[option].kind is inspect.Parameter.KEYWORD_ONLY
