import glob
import os.path as osp

import pytest
import torch

from metatra_pyg.checkpoint import (build_model, load_checkpoint, load_model,
                                    model_entry, save_checkpoint)
from metatra_pyg.models import MetaTra
from metatra_pyg.predict import checkpoint_protocol

COMMITTED = sorted(glob.glob(osp.join(
    osp.dirname(__file__), '..', 'benchmarks', 'checkpoints', '*', '*.pt')))


def test_round_trip_and_errors(tmp_path):
    model = MetaTra(['pedestrian'], [['pedestrian', 'neighbor',
                                      'pedestrian']], hidden_channels=8,
                    latent_dim=4, heads=2)
    path = str(tmp_path / 'a' / 'best.pt')
    save_checkpoint({'model': model_entry(model),
                     'state_dict': model.state_dict()}, path)
    assert not glob.glob(path + '.tmp*')  # written atomically
    again = load_model(path)
    for a, b in zip(model.state_dict().values(), again.state_dict().values()):
        assert torch.equal(a, b)
    assert not again.training
    with pytest.raises(FileNotFoundError, match='no such checkpoint'):
        load_checkpoint(str(tmp_path / 'missing.pt'))
    (tmp_path / 'junk.pt').write_bytes(b'not a checkpoint')
    with pytest.raises(ValueError, match='not a readable checkpoint'):
        load_checkpoint(str(tmp_path / 'junk.pt'))
    with pytest.raises(ValueError, match='unknown model class'):
        build_model({'class': 'Nope', 'config': {}})


@pytest.mark.skipif(not COMMITTED, reason='no committed checkpoints')
def test_committed_checkpoints_load_and_carry_their_protocol():
    for path in COMMITTED:
        model = load_model(path)
        protocol = checkpoint_protocol(path)
        assert protocol.schema.metadata()[0] == model.config['node_types']
        assert [list(et) for et in protocol.schema.edge_types] == \
            model.config['edge_types']
