import json

import numpy as np
import pytest

from metatra_pyg.data import Tracks
from metatra_pyg.analysis.stats import (domain_statistics, format_table,
                                        plot_statistics, save_statistics,
                                        track_motion)


def tracks(rows, name='t'):
    r = np.array(rows, dtype=float)
    return Tracks(r[:, 0], r[:, 1], r[:, 2:], 0.5, 'm', name)


def test_speed_and_acceleration_by_hand():
    # Agent 0: 1 m/s constant; agent 1 accelerates 0 -> 1 -> 3 m per step.
    t = tracks([(f, 0, 0.5 * f, 0) for f in range(4)] +
               [(0, 1, 0, 0), (1, 1, 0, 1), (2, 1, 0, 3)])
    speeds, acc = track_motion(t)
    assert sorted(speeds.tolist()) == [1.0, 1.0, 1.0, 2.0, 4.0]
    assert sorted(acc.tolist()) == [0.0, 0.0, 4.0]


def test_gaps_do_not_count():
    # Frame 2 is absent for agent 0 but exists for agent 1.
    t = tracks([(0, 0, 0, 0), (1, 0, 1, 0), (3, 0, 10, 0)] +
               [(f, 1, 0, 0) for f in range(4)])
    speeds, _ = track_motion(t)
    assert sorted(speeds.tolist()) == [0.0, 0.0, 0.0, 2.0]


def test_domain_statistics_table_plot(tmp_path):
    a = tracks([(f, i, 0.5 * f, i) for f in range(4) for i in range(3)], 'a')
    b = tracks([(f, 0, 0, 0) for f in range(4)], 'b')
    stats = domain_statistics([('busy', a), ('calm', b), ('calm', b)])
    assert stats['busy']['density'] == 3.0
    assert stats['calm']['density'] == 1.0
    assert stats['busy']['speed'] == pytest.approx(1.0)
    assert stats['calm']['speed'] == 0.0
    assert stats['calm']['num_agents'] == 2
    assert 'busy' in format_table(stats)
    plot_statistics(stats, str(tmp_path / 's.png'))
    assert (tmp_path / 's.png').stat().st_size > 1000
    save_statistics(stats, str(tmp_path / 's.json'))
    assert json.load(open(tmp_path / 's.json'))['busy']['unit'] == 'm'


def test_mixed_units_rejected():
    a = tracks([(0, 0, 0, 0), (1, 0, 1, 0)])
    b = Tracks(a.frame, a.agent, a.xy, 0.5, 'px', 'b')
    with pytest.raises(ValueError, match='mixes units'):
        domain_statistics([('d', a), ('d', b)])


def test_every_registered_dataset_has_domain_tables():
    from metatra_pyg.datasets import TrajectoryDataset, registry
    for name in registry.DATASETS:
        cls = registry.dataset_class(name)
        assert cls.domain_tables.__func__ is not (
            TrajectoryDataset.domain_tables.__func__), name


def test_statistics_of_synthetic_domain_tables():
    from metatra_pyg.datasets import DOMAINS, SyntheticCrowds
    stats = domain_statistics(SyntheticCrowds.domain_tables('unused',
                                                            num_frames=60))
    assert list(stats) == sorted(DOMAINS)
    assert {s['unit'] for s in stats.values()} == {'m'}
    assert stats['plaza']['density'] != stats['sparse_fast']['density']


def test_undefined_statistics_are_null_in_the_json(tmp_path):
    # One frame per agent: no speed, no acceleration (NaN means).
    lone = tracks([(0, 0, 0, 0), (0, 1, 1, 0)], 'lone')
    with np.errstate(all='ignore'), pytest.warns(RuntimeWarning):
        stats = domain_statistics([('lone', lone)])
    assert np.isnan(stats['lone']['speed'])
    path = tmp_path / 's.json'
    save_statistics(stats, str(path))
    text = path.read_text()
    assert 'NaN' not in text
    loaded = json.loads(text)
    assert loaded['lone']['speed'] is None
    assert loaded['lone']['density'] == 2.0
