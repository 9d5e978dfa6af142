import pytest
import torch

from metatra_pyg.analysis.metrics import (ErrorAccumulator, Protocol,
                                          concat_node_types, min_ade, min_fde,
                                          per_agent_errors)

# Two agents, two steps, K = 2; errors hand-computed below.
TARGET = torch.zeros(2, 2, 2)
PRED = torch.tensor([
    # sample 0: agent 0 errors (1, 1), agent 1 errors (0, 4)
    [[[1., 0.], [0., 1.]], [[0., 0.], [4., 0.]]],
    # sample 1: agent 0 errors (0, 3), agent 1 errors (2, 2)
    [[[0., 0.], [3., 0.]], [[0., 2.], [0., 2.]]],
])
# per-sample ADE: s0 = [1, 2], s1 = [1.5, 2]; FDE: s0 = [1, 4], s1 = [3, 2]


def test_agent_independent_minimum():
    ade, fde = per_agent_errors(PRED, TARGET, 'agent')
    assert ade.tolist() == [1.0, 2.0]
    assert fde.tolist() == [1.0, 2.0]
    assert min_ade(PRED, TARGET) == 1.5 and min_fde(PRED, TARGET) == 1.5


def test_fde_selected():
    ade, fde = per_agent_errors(PRED, TARGET, 'fde')
    # agent 0 picks s0 (FDE 1) -> ADE 1; agent 1 picks s1 (FDE 2) -> ADE 2.
    assert ade.tolist() == [1.0, 2.0] and fde.tolist() == [1.0, 2.0]
    # A case where FDE selection differs from the independent ADE minimum:
    pred = torch.tensor([[[[1., 0.], [1., 0.]]], [[[0., 0.], [0.5, 0.]]],
                         [[[0., 0.], [2., 0.]]]])
    target = torch.zeros(1, 2, 2)
    assert per_agent_errors(pred, target, 'fde')[0].item() == 0.25
    assert per_agent_errors(pred, target, 'agent')[0].item() == 0.25
    pred[1, 0, 0, 0] = 1.0  # s1: ADE 0.75, FDE 0.5
    pred[2, 0, 1, 0] = 1.2  # s2: ADE 0.6, FDE 1.2
    assert per_agent_errors(pred, target, 'fde')[0].item() == 0.75
    assert per_agent_errors(pred, target, 'agent')[0].item() == \
        pytest.approx(0.6)


def test_scene_joint_minimum():
    # One scene: ADE sums s0 = 3, s1 = 3.5 -> s0; FDE sums s0 = 5, s1 = 5
    # (tie -> first).
    ade, fde = per_agent_errors(PRED, TARGET, 'scene')
    assert ade.tolist() == [1.0, 2.0] and fde.tolist() == [1.0, 4.0]
    # Two scenes: each agent alone -> equals the per-agent minimum.
    ade, fde = per_agent_errors(PRED, TARGET, 'scene', torch.tensor([0, 1]))
    assert ade.tolist() == [1.0, 2.0] and fde.tolist() == [1.0, 2.0]


def test_horizon_and_accumulator():
    ade, fde = per_agent_errors(PRED, TARGET, 'agent', horizon=1)
    assert ade.tolist() == [0.0, 0.0] and fde.tolist() == [0.0, 0.0]
    acc = ErrorAccumulator('agent', horizons=[1])
    acc.update(PRED, TARGET, torch.tensor([0, 0]))
    acc.update(PRED[:, :1], TARGET[:1], torch.tensor([0]))
    out = acc.compute()
    assert out['num_agents'] == 3 and out['num_windows'] == 2
    assert out['minADE'] == pytest.approx(4 / 3)
    assert out['horizons']['1'] == {'minADE': 0.0, 'minFDE': 0.0}
    with pytest.raises(ValueError):
        ErrorAccumulator().compute()


def test_bad_shapes_and_options():
    with pytest.raises(ValueError, match='must be'):
        per_agent_errors(PRED[0], TARGET)
    with pytest.raises(ValueError, match='reduction'):
        per_agent_errors(PRED, TARGET, 'mean')
    with pytest.raises(ValueError, match='horizon'):
        per_agent_errors(PRED, TARGET, horizon=3)
    assert Protocol(8, 12, 0.4, 'm', 20).to_dict()['reduction'] == 'agent'


def test_scene_minimum_is_joint_over_node_types():
    # One scene, K = 2, one step: a player and a ball whose best samples
    # differ. Player errors: s0 = 1, s1 = 3; ball errors: s0 = 4, s1 = 1.
    # Per node type the minima are 1 and 1 (mean 1); jointly the sums are
    # s0 = 5, s1 = 4, so s1 for both: player 3, ball 1 (mean 2).
    from torch_geometric.data import HeteroData
    scene = HeteroData()
    scene['player'].y = torch.zeros(1, 1, 2)
    scene['ball'].y = torch.zeros(1, 1, 2)
    samples = {'player': torch.tensor([1., 3.]).view(2, 1, 1, 1) *
               torch.tensor([1., 0.]),
               'ball': torch.tensor([4., 1.]).view(2, 1, 1, 1) *
               torch.tensor([0., 1.])}
    per_type = [per_agent_errors(samples[nt], scene[nt].y, 'scene')
                for nt in ('player', 'ball')]
    assert [ade.item() for ade, _ in per_type] == [1.0, 1.0]
    pred, target, batch = concat_node_types(samples, scene,
                                            ['player', 'ball'])
    assert pred.shape == (2, 2, 1, 2) and batch.tolist() == [0, 0]
    ade, fde = per_agent_errors(pred, target, 'scene', batch)
    assert ade.tolist() == [3.0, 1.0] and fde.tolist() == [3.0, 1.0]
    assert per_agent_errors(pred, target, 'agent', batch)[0].tolist() == \
        [1.0, 1.0]
    # A node type without agents is left out.
    scene['ball'].y = torch.zeros(0, 1, 2)
    samples['ball'] = torch.zeros(2, 0, 1, 2)
    pred, _, _ = concat_node_types(samples, scene, ['player', 'ball'])
    assert pred.shape == (2, 1, 1, 2)
