import pytest

from metatra_pyg.evaluation import evaluate, horizon_steps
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
