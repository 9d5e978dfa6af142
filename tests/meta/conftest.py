import pytest

from metatra_pyg.datasets import SyntheticCrowds

#: Small leave-one-domain-out split of the synthetic crowds: four source
#: domains, the target domain 'plaza'.
CROWDS = dict(frames_per_split={'train': 60, 'val': 30, 'test': 30},
              obs_len=4, pred_len=3)
TARGET = 'plaza'


@pytest.fixture(scope='session')
def crowds_kwargs():
    r"""The keyword arguments of :obj:`crowds`."""
    return dict(CROWDS)


@pytest.fixture(scope='session')
def crowds_root(tmp_path_factory):
    return str(tmp_path_factory.mktemp('crowds'))


@pytest.fixture(scope='session')
def crowds(crowds_root, crowds_kwargs):
    r"""(source_train, source_val, target_test) of the fold 'plaza'."""
    return SyntheticCrowds.leave_one_domain_out(TARGET, crowds_root,
                                                **crowds_kwargs)
