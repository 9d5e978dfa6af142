import numpy as np
import pytest
import torch

from metatra_pyg.data import sliding_windows
from metatra_pyg.datasets import synthetic
from metatra_pyg.datasets.synthetic import (DOMAINS, CrowdParams,
                                            SyntheticCrowds, generate_domain)

NUM_FRAMES = 300
SMALL = {'train': 50, 'val': 30, 'test': 30}

# The intended orders of the built-in domains.
DENSITY_ASCENDING = ['sparse_fast', 'erratic', 'plaza', 'corridor',
                     'dense_slow']
SPEED_DESCENDING = ['sparse_fast', 'plaza', 'corridor', 'erratic',
                    'dense_slow']


@pytest.fixture(scope='module')
def domain_tracks():
    return {name: generate_domain(p, NUM_FRAMES, seed=0)
            for name, p in DOMAINS.items()}


@pytest.fixture(scope='module')
def small_sets(tmp_path_factory):
    root = tmp_path_factory.mktemp('synthetic')
    return {split: SyntheticCrowds(root, split, frames_per_split=SMALL)
            for split in SyntheticCrowds.splits}


def crowd_statistics(tracks):
    # Mean agents per frame, mean speed (m/s), mean acceleration (m/s^2).
    order = np.lexsort((tracks.frame, tracks.agent))
    agent, xy = tracks.agent[order], tracks.xy[order]
    same = agent[1:] == agent[:-1]
    vel = np.diff(xy, axis=0) / tracks.dt
    acc = np.diff(vel, axis=0) / tracks.dt
    density = len(tracks) / len(np.unique(tracks.frame))
    speed = np.linalg.norm(vel[same], axis=1).mean()
    accel = np.linalg.norm(acc[same[1:] & same[:-1]], axis=1).mean()
    return density, speed, accel


def absolute_windows(dataset):
    # Each scene's observed absolute positions, as bytes, per domain.
    out = set()
    for data in dataset:
        pos = data['pedestrian'].x[..., :2] + data.origin.view(1, 1, 2)
        out.add((data.domain, pos.round(decimals=3).numpy().tobytes()))
    return out


def test_generate_domain_is_deterministic():
    params = DOMAINS['plaza']
    a = generate_domain(params, 80, seed=3)
    b = generate_domain(params, 80, seed=3)
    c = generate_domain(params, 80, seed=4)
    for name in ('frame', 'agent', 'xy'):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert len(a) != len(c) or not np.array_equal(a.xy, c.xy)


def test_tracks_are_valid_meters(domain_tracks):
    for name, tracks in domain_tracks.items():
        tracks.validate()
        assert tracks.dt == 0.4 and tracks.unit == 'm'
        assert np.isfinite(tracks.xy).all()
        np.testing.assert_array_equal(np.unique(tracks.frame),
                                      np.arange(NUM_FRAMES))
        size = np.array(DOMAINS[name].size)
        assert (tracks.xy >= 0).all() and (tracks.xy <= size).all(), name
        for agent in np.unique(tracks.agent)[:50]:
            frames = tracks.frame[tracks.agent == agent]
            assert (np.diff(frames) == 1).all(), (name, agent)


def test_agents_enter_and_leave(domain_tracks):
    for name, tracks in domain_tracks.items():
        agents = np.unique(tracks.agent)
        first = np.array([tracks.frame[tracks.agent == a].min()
                          for a in agents])
        last = np.array([tracks.frame[tracks.agent == a].max()
                         for a in agents])
        assert (first > 0).sum() >= 10, name
        assert (last < NUM_FRAMES - 1).sum() >= 10, name
        per_frame = np.bincount(tracks.frame.astype(int))
        assert len(np.unique(per_frame)) >= 3, name


def test_domains_differ_in_density_speed_and_acceleration(domain_tracks):
    stats = {name: crowd_statistics(t) for name, t in domain_tracks.items()}
    # The simulation is chaotic (congestion in the corridor): one seed's
    # density moves with small numerical differences between installs (seed
    # 0 alone stopped passing with a fresh install of 2026-12-18, old code
    # included), and the corridor's spans 19-28 agents over seeds 0-3. The
    # order holds for the mean over three seeds.
    density = [np.mean([stats[n][0]] + [
        crowd_statistics(generate_domain(DOMAINS[n], NUM_FRAMES, seed=s))[0]
        for s in (1, 2)]) for n in DENSITY_ASCENDING]
    speed = [stats[n][1] for n in SPEED_DESCENDING]
    assert all(b > 1.1 * a for a, b in zip(density, density[1:])), density
    assert all(a > 1.1 * b for a, b in zip(speed, speed[1:])), speed
    accel = {n: s[2] for n, s in stats.items()}
    others = [a for n, a in accel.items() if n not in ('sparse_fast',
                                                       'erratic')]
    assert accel['sparse_fast'] < min(others), accel
    assert accel['erratic'] > 2 * max(others), accel


def test_agents_rarely_overlap(domain_tracks):
    for name, tracks in domain_tracks.items():
        close = pairs = 0
        for frame in range(0, NUM_FRAMES, 3):
            pos = tracks.xy[tracks.frame == frame]
            dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
            upper = dist[np.triu_indices(len(pos), 1)]
            close += int((upper < 0.3).sum())
            pairs += len(upper)
        assert close / pairs < 0.005, (name, close, pairs)


def test_domains_of_one_seed_differ():
    renamed = CrowdParams(**{**DOMAINS['plaza'].__dict__, 'name': 'other'})
    a = generate_domain(DOMAINS['plaza'], 40, seed=0)
    b = generate_domain(renamed, 40, seed=0)
    assert len(a) != len(b) or not np.array_equal(a.xy, b.xy)


def test_bad_parameters_raise():
    base = DOMAINS['plaza'].__dict__
    with pytest.raises(ValueError, match='layout'):
        CrowdParams(**{**base, 'layout': 'ring'})
    with pytest.raises(ValueError, match='speed must be positive'):
        CrowdParams(**{**base, 'speed': 0.0})
    with pytest.raises(ValueError, match='group_prob'):
        CrowdParams(**{**base, 'group_prob': 1.5})
    with pytest.raises(ValueError, match='size'):
        CrowdParams(**{**base, 'size': (1.0, 20.0)})
    with pytest.raises(ValueError, match='num_frames'):
        generate_domain(DOMAINS['plaza'], 0)


def test_scenes_are_valid(small_sets):
    dataset = small_sets['train']
    assert dataset.domains == sorted(DOMAINS)
    counts, group_edges = set(), 0
    for data in dataset:
        store = data['pedestrian']
        n = store.x.size(0)
        counts.add(n)
        assert n >= 2
        assert store.x.shape == (n, 8, 4) and store.y.shape == (n, 12, 2)
        assert torch.isfinite(store.x).all() and torch.isfinite(store.y).all()
        assert data.unit == 'm' and data.dt == pytest.approx(0.4)
        near = data['pedestrian', 'neighbor', 'pedestrian'].edge_index
        if near.numel():
            assert near.max() < n and (near[0] != near[1]).all()
            last = store.x[:, -1, :2]
            dist = (last[near[0]] - last[near[1]]).norm(dim=-1)
            assert (dist <= 3.0 + 1e-5).all()
        group_edges += data['pedestrian', 'group', 'pedestrian'].num_edges
    assert len(counts) >= 5
    assert group_edges > 0


def test_scenes_follow_the_windowing(small_sets):
    dataset = small_sets['test']
    per_domain = {d: len(i) for d, i in dataset.domain_indices().items()}
    seed = SyntheticCrowds.splits.index('test')  # 3 * seed + split index
    for name, params in DOMAINS.items():
        tracks = generate_domain(params, SMALL['test'], seed)
        assert per_domain.get(name, 0) == len(sliding_windows(tracks, 20))


def test_same_seed_gives_identical_scenes(small_sets, tmp_path):
    again = SyntheticCrowds(tmp_path / 'a', 'val', frames_per_split=SMALL)
    reference = small_sets['val']
    assert len(again) == len(reference)
    for a, b in zip(again, reference):
        assert torch.equal(a['pedestrian'].x, b['pedestrian'].x)
        assert torch.equal(a['pedestrian'].y, b['pedestrian'].y)
        assert torch.equal(a.origin, b.origin)
    other = SyntheticCrowds(tmp_path / 'b', 'val', frames_per_split=SMALL,
                            seed=1)
    assert absolute_windows(other).isdisjoint(absolute_windows(reference))


def test_splits_never_share_windows(small_sets):
    windows = {s: absolute_windows(d) for s, d in small_sets.items()}
    assert windows['train'].isdisjoint(windows['val'])
    assert windows['train'].isdisjoint(windows['test'])
    assert windows['val'].isdisjoint(windows['test'])


def test_leave_one_domain_out(tmp_path):
    train, val, test = SyntheticCrowds.leave_one_domain_out(
        'erratic', tmp_path, frames_per_split=SMALL)
    others = sorted(set(DOMAINS) - {'erratic'})
    assert train.domains == others and val.domains == others
    assert test.domains == ['erratic'] and test.split == 'test'
    assert (train.split, val.split) == ('train', 'val')
    target = absolute_windows(test)
    assert target.isdisjoint(absolute_windows(train))
    assert target.isdisjoint(absolute_windows(val))
    with pytest.raises(ValueError, match='unknown target'):
        SyntheticCrowds.leave_one_domain_out('mall', tmp_path)


def test_leave_one_domain_out_over_chosen_domains(tmp_path):
    narrow = CrowdParams(**{**DOMAINS['corridor'].__dict__,
                            'name': 'narrow', 'size': (30.0, 3.0)})
    train, _, test = SyntheticCrowds.leave_one_domain_out(
        'plaza', tmp_path, domains=['plaza', narrow], frames_per_split=SMALL)
    assert train.domains == ['narrow'] and test.domains == ['plaza']


def test_nothing_is_downloaded(tmp_path, monkeypatch):
    def no_network(*args, **kwargs):
        raise AssertionError('download_url must not be called')

    monkeypatch.setattr('torch_geometric.data.download_url', no_network)
    dataset = SyntheticCrowds(tmp_path, 'test', domains=['sparse_fast'],
                              frames_per_split=SMALL)
    assert dataset.raw_file_names == [] and dataset.checksums == {}
    assert dataset.download() is None
    assert len(dataset) > 0


def test_cache_is_reused_and_keyed_by_options(tmp_path, monkeypatch):
    first = SyntheticCrowds(tmp_path, 'val', domains=['corridor'],
                            frames_per_split=SMALL)

    def no_simulation(*args, **kwargs):
        raise AssertionError('simulated again')

    monkeypatch.setattr(synthetic, 'generate_domain', no_simulation)
    again = SyntheticCrowds(tmp_path, 'val', domains=['corridor'],
                            frames_per_split=SMALL)
    assert len(again) == len(first)
    for change in ({'frames_per_split': {**SMALL, 'val': 31}},
                   {'seed': 5}, {'domains': ['plaza']}):
        options = {'domains': ['corridor'], 'frames_per_split': SMALL,
                   **change}
        with pytest.raises(AssertionError, match='simulated again'):
            SyntheticCrowds(tmp_path, 'val', **options)


def test_bad_options_raise(tmp_path):
    with pytest.raises(ValueError, match='unknown synthetic domain'):
        SyntheticCrowds(tmp_path, 'train', domains=['mall'])
    with pytest.raises(ValueError, match='distinct'):
        SyntheticCrowds(tmp_path, 'train', domains=['plaza', 'plaza'])
    with pytest.raises(TypeError, match='sequence'):
        SyntheticCrowds(tmp_path, 'train', domains='plaza')
    with pytest.raises(ValueError, match='lacks the splits'):
        SyntheticCrowds(tmp_path, 'train', frames_per_split={'train': 10})
    with pytest.raises(ValueError, match='split'):
        SyntheticCrowds(tmp_path, 'dev')


def test_domain_tables_simulate_each_domain(tmp_path):
    tables = SyntheticCrowds.domain_tables(str(tmp_path), ['plaza', 'erratic'],
                                           num_frames=30, seed=1)
    assert [d for d, _ in tables] == ['plaza', 'erratic']
    expected = generate_domain(DOMAINS['plaza'], 30, 1)
    np.testing.assert_array_equal(tables[0][1].xy, expected.xy)
    assert not any(tmp_path.iterdir())  # nothing written


def test_merged_relations_keep_the_edges(small_sets, tmp_path):
    # relations="merged": one relation type with the union of the default
    # rules' edges, window by window.
    typed = small_sets['test']
    merged = SyntheticCrowds(tmp_path, 'test', frames_per_split=SMALL,
                             relations='merged')
    assert len(merged) == len(typed)
    assert merged.schema.edge_types == [
        ('pedestrian', 'interacts', 'pedestrian')]
    for i in range(0, len(typed), max(1, len(typed) // 7)):
        a, b = typed[i], merged[i]
        union = {tuple(e) for et in a.edge_types
                 for e in a[et].edge_index.t().tolist()}
        got = b['pedestrian', 'interacts', 'pedestrian'].edge_index
        assert {tuple(e) for e in got.t().tolist()} == union


def test_generated_data_and_caches_stay_out_of_the_data_root(
        tmp_path, monkeypatch):
    # A simulator's default root is in the cache, never under the staged
    # data; a root under $METATRA_DATA caches in $METATRA_CACHE even when it
    # is writable (root ignores write bits).
    from metatra_pyg.datasets.cache import default_cache_dir
    monkeypatch.setenv('METATRA_DATA', str(tmp_path / 'staged'))
    monkeypatch.setenv('METATRA_CACHE', str(tmp_path / 'cache'))
    assert SyntheticCrowds.default_root().startswith(default_cache_dir())
    root = tmp_path / 'staged' / 'mine'
    data = SyntheticCrowds(str(root), 'val', frames_per_split=SMALL)
    assert data.processed_dir.startswith(str(tmp_path / 'cache'))
    assert not (root / 'processed').exists()
