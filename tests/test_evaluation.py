import pytest
import torch

from metatra_pyg.analysis.evaluation import evaluate, horizon_steps
from metatra_pyg.models.baselines import CVMS, ConstantVelocity


def test_horizon_steps_must_be_whole_steps():
    assert horizon_steps([0.8, 2.0, 4.0], 0.4, 10) == [2, 5, 10]
    with pytest.raises(ValueError, match='1 s is not a whole number'):
        horizon_steps([1.0], 0.4, 10)
    with pytest.raises(ValueError, match='within'):
        horizon_steps([8.0], 0.4, 10)


def test_evaluate_reports_counts_protocol_and_horizons(crowds):
    test = crowds[2]
    res = evaluate(ConstantVelocity(test.pred_len), test, k=1,
                   horizons_s=[0.4, 1.2], progress=False)
    agents = sum(test[i]['pedestrian'].x.size(0) for i in range(len(test)))
    assert res['num_windows'] == len(test) and res['num_agents'] == agents
    assert res['protocol'] == {'obs_len': 4, 'pred_len': 3, 'dt': 0.4,
                               'unit': 'm', 'k': 1, 'reduction': 'agent',
                               'node_types': ['pedestrian']}
    assert set(res['horizons']) == {'0.4s', '1.2s'}
    assert res['horizons']['1.2s']['minFDE'] == pytest.approx(res['minFDE'])
    # More samples can only lower the best-of-K error, and the seed fixes
    # the draws.
    k20 = evaluate(CVMS(test.pred_len), test, k=20, seed=1, progress=False)
    k1 = evaluate(CVMS(test.pred_len), test, k=1, seed=1, progress=False)
    assert k20['minADE'] < k1['minADE']
    again = evaluate(CVMS(test.pred_len), test, k=20, seed=1,
                     progress=False)
    assert again['minADE'] == k20['minADE']


def test_evaluate_rejects_an_empty_dataset(crowds):
    with pytest.raises(ValueError, match='no scenes'):
        evaluate(ConstantVelocity(3), crowds[2][:0], progress=False)


def test_evaluate_rejects_windows_of_other_lengths(crowds):
    # A model built for other window lengths than the test set's is a
    # one-line error, not an indexing error deep in the model.
    from metatra_pyg.models.metatra import MetaTra
    test = crowds[2]
    model = MetaTra(*test.schema.metadata(), obs_len=test.obs_len + 1,
                    pred_len=test.pred_len, hidden_channels=8, latent_dim=4)
    with pytest.raises(ValueError, match=r'obs_len=5, the test windows have '
                       r'obs_len=4; build them with obs_len=5'):
        evaluate(model, test, progress=False)
    with pytest.raises(ValueError, match='pred_len=4'):
        evaluate(ConstantVelocity(test.pred_len + 1), test, k=1,
                 progress=False)


class _TwoTypeScenes(list):
    # Two scenes of one player and one ball each, 2 steps of 0.4 s, with
    # the attributes evaluate reads.
    obs_len, pred_len = 2, 2

    class schema:
        node_types = ('player', 'ball')

    def __init__(self):
        from torch_geometric.data import HeteroData
        scenes = []
        for _ in range(2):
            scene = HeteroData(dt=0.4, unit='m')
            for nt in self.schema.node_types:
                scene[nt].x = torch.zeros(1, 2, 4)
                scene[nt].y = torch.zeros(1, 2, 2)
            scenes.append(scene)
        super().__init__(scenes)


class _FixedOffsets:
    # Sample j of every agent of type t is its ground truth shifted by
    # OFFSETS[t][j] along x: its ADE and FDE are both that offset.
    OFFSETS = {'player': [1.0, 3.0], 'ball': [4.0, 1.0]}

    def sample(self, batch, k, generator=None):
        out = {}
        for nt, offsets in self.OFFSETS.items():
            y = batch[nt].y
            shift = torch.zeros(k, 1, 1, 2)
            shift[:, 0, 0, 0] = torch.tensor(offsets[:k])
            out[nt] = y.unsqueeze(0) + shift
        return out


def test_scene_reduction_is_joint_over_node_types():
    # Per node type the best samples are s0 (player, 1) and s1 (ball, 1):
    # a per-type minimum would give 1. Jointly the scene sums are
    # s0 = 1 + 4 = 5 and s1 = 3 + 1 = 4, so s1: player 3, ball 1, mean 2.
    scenes = _TwoTypeScenes()
    res = evaluate(_FixedOffsets(), scenes, k=2, reduction='scene',
                   progress=False)
    assert res['num_windows'] == 2 and res['num_agents'] == 4
    assert res['minADE'] == pytest.approx(2.0)
    assert res['minFDE'] == pytest.approx(2.0)
    res = evaluate(_FixedOffsets(), scenes, k=2, reduction='agent',
                   progress=False)
    assert res['minADE'] == pytest.approx(1.0)
    # Only the players scored: their own minimum, 1.
    res = evaluate(_FixedOffsets(), scenes, k=2, reduction='scene',
                   node_types=['player'], progress=False)
    assert res['minADE'] == pytest.approx(1.0) and res['num_agents'] == 2


def test_per_type_figures_come_from_the_same_samples():
    # per_type scores each node type alone, as node_types=[t] does: with
    # the fixed offsets, players 1 (their best sample) and the ball 1.
    scenes = _TwoTypeScenes()
    res = evaluate(_FixedOffsets(), scenes, k=2, reduction='scene',
                   per_type=True, progress=False)
    assert res['minADE'] == pytest.approx(2.0)  # the joint figure stays
    for nt in ('player', 'ball'):
        alone = evaluate(_FixedOffsets(), scenes, k=2, reduction='scene',
                         node_types=[nt], progress=False)
        assert res['per_type'][nt] == {
            k: alone[k] for k in ('minADE', 'minFDE', 'num_agents')}
    assert res['per_type']['ball']['minFDE'] == pytest.approx(1.0)
    assert 'per_type' not in evaluate(_FixedOffsets(), scenes, k=2,
                                      progress=False)
