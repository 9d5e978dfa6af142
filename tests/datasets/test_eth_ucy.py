import json
import os
import os.path as osp
import shutil

import numpy as np
import pytest
import torch
from torch_geometric.loader import DataLoader

from metatra_pyg.data import (GroupRelation, NeighborRelation,
                              TrackFormatError, absolute)
from metatra_pyg.datasets import eth_ucy, registry
from metatra_pyg.datasets.splits import SPLITS
from metatra_pyg.datasets.eth_ucy import (ETHUCY, FOLDS, RAW_URL,
                                          SCENE_DOMAIN, SHA256, fold_files,
                                          scene_of)
from metatra_pyg.io.social_gan import read_social_gan_txt

PED = 'pedestrian'
NEIGHBOR = (PED, 'neighbor', PED)
GROUP = (PED, 'group', PED)


@pytest.fixture(scope='module')
def eth_root(data_root):
    return osp.join(data_root, 'eth_ucy')


@pytest.fixture(scope='module')
def hotel_test(eth_root, tmp_path_factory):
    return ETHUCY(eth_root, 'test', target='hotel',
                  processed_dir=str(tmp_path_factory.mktemp('hotel')))


def social_gan_windows(path, seq_len):
    """Social-GAN's ``TrajectoryDataset`` loop (``skip=1``, ``min_ped=1``),
    written out plainly: a list of ``(start_frame, ped_ids, [N, L, 2])``."""
    rows = []
    with open(path) as f:
        for line in f:
            rows.append([float(v) for v in line.strip().split('\t')])
    data = np.asarray(rows)
    frames = np.unique(data[:, 0]).tolist()
    frame_data = [data[data[:, 0] == frame] for frame in frames]
    num_sequences = len(frames) - seq_len + 1
    windows = []
    # Social-GAN's bound also visits one start past the last full window.
    for idx in range(num_sequences + 1):
        curr_seq_data = np.concatenate(frame_data[idx:idx + seq_len])
        peds, seqs = [], []
        for ped_id in np.unique(curr_seq_data[:, 1]):
            curr_ped_seq = curr_seq_data[curr_seq_data[:, 1] == ped_id]
            pad_front = frames.index(curr_ped_seq[0, 0]) - idx
            pad_end = frames.index(curr_ped_seq[-1, 0]) - idx + 1
            if pad_end - pad_front != seq_len:
                continue
            assert len(curr_ped_seq) == seq_len  # Social-GAN would crash
            peds.append(int(ped_id))
            seqs.append(curr_ped_seq[:, 2:])
        if len(peds) > 1:
            windows.append((frames[idx], peds, np.stack(seqs)))
    return windows


# -- the fold table -------------------------------------------------------
def test_fold_table_equals_splits_json(eth_root):
    with open(osp.join(eth_root, 'splits.json')) as f:
        splits = json.load(f)
    folds = {fold: {split: ['raw/' + name for name in fold_files(fold, split)]
                    for split in ('train', 'val', 'test')} for fold in FOLDS}
    assert folds == splits['folds']
    assert {'raw/' + name: h for name, h in SHA256.items()} == splits['sha256']


@pytest.mark.parametrize('fold', FOLDS)
def test_domains_of_fold(fold):
    held_out = {SCENE_DOMAIN[scene_of(n)] for n in fold_files(fold, 'test')}
    assert held_out == {fold}
    for split in ('train', 'val'):
        domains = {SCENE_DOMAIN[scene_of(n)] for n in fold_files(fold, split)}
        assert domains == set(SCENE_DOMAIN.values()) - {fold}


def test_domain_of_every_scene():
    assert SCENE_DOMAIN == {
        'biwi_eth': 'eth', 'biwi_hotel': 'hotel', 'students001': 'univ',
        'students003': 'univ', 'crowds_zara01': 'zara1',
        'crowds_zara02': 'zara2', 'crowds_zara03': 'zara3',
        'uni_examples': 'uni_examples'}
    assert scene_of('train/crowds_zara03_train.txt') == 'crowds_zara03'
    assert scene_of('all_data/uni_examples.txt') == 'uni_examples'
    with pytest.raises(ValueError, match='not an ETH-UCY file'):
        scene_of('all_data/sdd.txt')


def test_all_scenes_protocol_holds_nothing_out():
    # Every scene's _train files train; their _val files validate and test.
    train, val, test = (fold_files(None, split) for split in SPLITS)
    assert [scene_of(n) for n in train] == list(SCENE_DOMAIN)
    assert all(n.startswith('train/') for n in train)
    assert val == test == [n.replace('train', 'val') for n in train]
    assert ETHUCY.standard_protocol == 'all'
    assert registry.protocols('eth_ucy') == ['loo', 'all']


@pytest.mark.parametrize('fold, split', [('hoteL', 'test'), ('hotel', 'tst')])
def test_unknown_fold_or_split(fold, split):
    with pytest.raises(ValueError, match='must be one of'):
        fold_files(fold, split)
    with pytest.raises(ValueError, match='must be one of'):
        ETHUCY('unused_root', split, target=fold)


# -- the reader -----------------------------------------------------------
def test_read_real_file(eth_root):
    path = osp.join(eth_root, 'raw', 'all_data', 'biwi_hotel.txt')
    tracks = read_social_gan_txt(path)
    assert len(tracks) == 6543
    assert len(np.unique(tracks.agent)) == 389
    assert len(np.unique(tracks.frame)) == 1168
    assert tracks.unit == 'm' and tracks.dt == 0.4 and tracks.source == path
    assert tracks.xy.shape == (6543, 2)
    with open(path) as f:
        first = f.readline().split('\t')
    assert tracks.frame[0] == float(first[0])
    assert tracks.xy[0].tolist() == [float(first[2]), float(first[3])]


def test_int_and_float_frames_read_alike(eth_root):
    # biwi_eth prints frames as `780` in all_data and `780.0` in train/val.
    raw = osp.join(eth_root, 'raw')
    whole = read_social_gan_txt(osp.join(raw, 'all_data', 'biwi_eth.txt'))
    train = read_social_gan_txt(osp.join(raw, 'train', 'biwi_eth_train.txt'))
    val = read_social_gan_txt(osp.join(raw, 'val', 'biwi_eth_val.txt'))
    np.testing.assert_array_equal(whole.frame,
                                  np.concatenate([train.frame, val.frame]))
    np.testing.assert_array_equal(whole.agent,
                                  np.concatenate([train.agent, val.agent]))
    np.testing.assert_array_equal(whole.xy,
                                  np.concatenate([train.xy, val.xy]))


def test_spaces_crlf_and_blank_lines(tmp_path):
    path = tmp_path / 'ok.txt'
    path.write_bytes(b'10 1 0.5 1.5\r\n\r\n10.0  2.0\t-1e-1 2\r\n  \n\n')
    tracks = read_social_gan_txt(str(path), dt=0.5)
    assert tracks.frame.tolist() == [10.0, 10.0]
    assert tracks.agent.tolist() == [1, 2]
    assert tracks.xy.tolist() == [[0.5, 1.5], [-0.1, 2.0]]
    assert tracks.line.tolist() == [1, 3]
    assert tracks.dt == 0.5


GOOD = '0\t1\t0.5\t0.5\n0\t2\t1.5\t0.5\n'


@pytest.mark.parametrize('text, line, message', [
    (GOOD + '10\t1\t0.6\n', 3, 'expected 4 fields'),
    (GOOD + '10\t1\t0.6\t0.5\t7\n', 3, 'expected 4 fields'),
    (GOOD + '10\t1\tabc\t0.5\n', 3, "x 'abc' is not a number"),
    (GOOD + '1O\t1\t0.6\t0.5\n', 3, "frame '1O' is not a number"),
    ('0\t1\t0.5\t0.5\n0\t2\t1.5\tnan\n', 2, 'non-finite'),
    (GOOD + '10\t1\tinf\t0.5\n', 3, 'non-finite'),
    (GOOD + '0\t1\t0.7\t0.7\n', 3, 'duplicate row for frame 0, agent 1'),
    (GOOD + '10\t1.5\t0.7\t0.7\n', 3, 'ped_id .*1.5.* is not an integer'),
    (GOOD + '10\tnan\t0.7\t0.7\n', 3, 'ped_id .*nan.* is not an integer'),
    ('', None, 'no rows'),
])
def test_bad_file(tmp_path, text, line, message):
    path = tmp_path / 'bad.txt'
    path.write_text(text)
    with pytest.raises(TrackFormatError, match=message) as info:
        read_social_gan_txt(str(path))
    assert info.value.path == str(path)
    assert info.value.line == line
    where = f'{path}:{line}: ' if line is not None else f'{path}: '
    assert str(info.value).startswith(where)


def test_missing_file(tmp_path):
    path = str(tmp_path / 'absent.txt')
    with pytest.raises(TrackFormatError, match='file is missing') as info:
        read_social_gan_txt(path)
    assert info.value.path == path and info.value.line is None


# -- the scenes -----------------------------------------------------------
def test_windows_equal_social_gan(eth_root, hotel_test):
    path = osp.join(eth_root, 'raw', 'all_data', 'biwi_hotel.txt')
    expected = social_gan_windows(path, seq_len=20)
    assert len(hotel_test) == len(expected) == 301
    assert hotel_test.num_agents() == sum(len(p) for _, p, _ in expected)
    for data, (start, peds, seqs) in zip(hotel_test, expected):
        assert data.start_frame.item() == start
        assert data[PED].agent_id.tolist() == peds
        origin = data.origin.double().numpy()
        obs = data[PED].x[..., :2].double().numpy() + origin
        fut = data[PED].y.double().numpy() + origin
        np.testing.assert_allclose(obs, seqs[:, :8], atol=1e-4)
        np.testing.assert_allclose(fut, seqs[:, 8:], atol=1e-4)


def test_scene_layout(hotel_test):
    assert hotel_test.domains == ['hotel']
    assert hotel_test.schema.edge_types == [NEIGHBOR, GROUP]
    num_without_group = 0
    for data in hotel_test:
        n = data[PED].num_nodes
        assert data.node_types == [PED]
        assert set(data.edge_types) == {NEIGHBOR, GROUP}
        assert data[PED].x.shape == (n, 8, 4)
        assert data[PED].y.shape == (n, 12, 2)
        assert data[PED].agent_id.shape == (n, )
        assert data.origin.shape == (1, 2)
        assert data.domain == 'hotel' and data.source == 'biwi_hotel.txt'
        assert data.unit == 'm' and data.dt == 0.4
        for et in (NEIGHBOR, GROUP):
            store = data[et]
            assert store.edge_index.size(0) == 2
            assert (store.frame_edge_index.size(1) ==
                    store.frame_edge_time.numel())
            if store.edge_index.numel():
                assert store.edge_index.max() < n
        num_without_group += data[GROUP].edge_index.size(1) == 0
    # Both cases occur, so "declared even when empty" is exercised.
    assert 0 < num_without_group < len(hotel_test)


def test_batching_with_and_without_groups(hotel_test):
    with_group = next(d for d in hotel_test if d[GROUP].num_edges > 0)
    without = next(d for d in hotel_test if d[GROUP].num_edges == 0)
    batch = next(iter(DataLoader([without, with_group], batch_size=2)))
    n0 = without[PED].num_nodes
    assert batch[PED].x.size(0) == n0 + with_group[PED].num_nodes
    assert batch.origin.shape == (2, 2)
    assert batch.domain == ['hotel', 'hotel']
    torch.testing.assert_close(batch[GROUP].edge_index,
                               with_group[GROUP].edge_index + n0)
    torch.testing.assert_close(batch[GROUP].frame_edge_time,
                               with_group[GROUP].frame_edge_time)
    torch.testing.assert_close(
        batch[NEIGHBOR].edge_index,
        torch.cat([without[NEIGHBOR].edge_index,
                   with_group[NEIGHBOR].edge_index + n0], dim=1))
    fut = absolute(batch[PED].y, batch.origin, batch[PED].batch)
    torch.testing.assert_close(fut[n0:], with_group[PED].y +
                               with_group.origin.unsqueeze(1))

    empty = next(iter(DataLoader([without, without], batch_size=2)))
    assert empty[GROUP].edge_index.shape == (2, 0)
    assert empty[GROUP].frame_edge_time.shape == (0, )


def test_options_change_the_cache(eth_root, hotel_test, tmp_path):
    default = ETHUCY(eth_root, 'test', target='eth',
                     processed_dir=str(tmp_path))
    near = ETHUCY(eth_root, 'test', target='eth',
                  relations=(NeighborRelation(1.0, name='neighbor'),
                             GroupRelation(name='group')),
                  processed_dir=str(tmp_path))
    assert near.processed_file_names != default.processed_file_names
    assert len(near) == len(default) == 70
    assert (near._data[NEIGHBOR].edge_index.size(1) <
            default._data[NEIGHBOR].edge_index.size(1))
    assert hotel_test.processed_file_names != default.processed_file_names


def test_eth_test_scale_is_mids_convention(eth_root, tmp_path):
    meters = ETHUCY(eth_root, 'test', target='eth',
                    processed_dir=str(tmp_path))
    scaled = ETHUCY(eth_root, 'test', target='eth', eth_test_scale=0.6,
                    processed_dir=str(tmp_path))
    assert scaled.processed_file_names != meters.processed_file_names
    assert len(scaled) == len(meters) == 70
    for i in (0, 35, 69):
        a, b = meters[i], scaled[i]
        for key in ('x', 'y'):
            assert torch.allclose(b[PED][key], 0.6 * a[PED][key], atol=1e-5)
        assert torch.allclose(b.origin, 0.6 * a.origin, atol=1e-5)
        assert (a.unit, b.unit) == ('m', '0.6 m')
    # The relations are computed on the scaled scene: 3 m reach further.
    assert (scaled._data[NEIGHBOR].edge_index.size(1) >
            meters._data[NEIGHBOR].edge_index.size(1))


@pytest.mark.parametrize('fold,split', [('hotel', 'test'), ('eth', 'val')])
def test_eth_test_scale_leaves_other_splits_alone(eth_root, fold, split):
    default = ETHUCY(eth_root, split, target=fold)
    other = ETHUCY(eth_root, split, target=fold, eth_test_scale=0.6)
    assert other.position_scale == 1.0
    assert other.processed_file_names == default.processed_file_names


@pytest.mark.parametrize('value', [0, -0.6, float('nan'), float('inf'),
                                   True, '0.6'])
def test_bad_eth_test_scale(eth_root, value):
    with pytest.raises(ValueError, match='eth_test_scale must be a positive'):
        ETHUCY(eth_root, 'test', target='eth', eth_test_scale=value)


def test_leave_one_domain_out(eth_root, tmp_path, monkeypatch):
    # Only the first 25 annotated frames of each file, to keep this fast.
    read = eth_ucy.read_social_gan_txt

    def read_start(path):
        tracks = read(path)
        return tracks.subset(np.flatnonzero(
            tracks.frame <= np.unique(tracks.frame)[24]))

    monkeypatch.setattr(eth_ucy, 'read_social_gan_txt', read_start)
    train, val, test = ETHUCY.leave_one_domain_out(
        'univ', eth_root, obs_len=4, pred_len=8, processed_dir=str(tmp_path))
    assert (train.split, val.split, test.split) == ('train', 'val', 'test')
    assert train.target == val.target == test.target == 'univ'
    others = ['eth', 'hotel', 'uni_examples', 'zara1', 'zara2', 'zara3']
    assert train.domains == val.domains == others
    assert test.domains == ['univ']
    assert {d.source for d in test} == {'students001.txt', 'students003.txt'}
    for dataset in (train, val, test):
        assert dataset[0][PED].x.shape[1:] == (4, 4)
        assert dataset[0][PED].y.shape[1:] == (8, 2)


# -- raw files: download and checksums ------------------------------------
def _link_root(eth_root, root, names):
    for name in names:
        dst = root / 'raw' / name
        dst.parent.mkdir(parents=True, exist_ok=True)
        os.symlink(osp.join(eth_root, 'raw', name), dst)


def test_download_fetches_each_file(eth_root, tmp_path, monkeypatch):
    urls = []

    def fake_download_url(url, folder):
        urls.append(url)
        name = url[len(RAW_URL) + 1:]
        assert folder == osp.join(str(tmp_path), 'raw', osp.dirname(name))
        os.makedirs(folder, exist_ok=True)
        shutil.copy(osp.join(eth_root, 'raw', name), folder)

    monkeypatch.setattr(eth_ucy, 'download_url', fake_download_url)
    dataset = ETHUCY(str(tmp_path), 'test', target='eth')
    assert urls == [f'{RAW_URL}/all_data/biwi_eth.txt']
    assert RAW_URL.startswith('https://raw.githubusercontent.com/StanfordASL/'
                              'Trajectron-plus-plus/1031c7bd1a444273af378c1ec1'
                              'dcca907ba59830/experiments/pedestrians/raw/raw')
    assert len(dataset) == 70
    assert dataset.processed_dir == osp.join(str(tmp_path), 'processed')


def test_checksum_mismatch(eth_root, tmp_path):
    _link_root(eth_root, tmp_path, ['all_data/students001.txt'])
    changed = tmp_path / 'raw' / 'all_data' / 'students003.txt'
    with open(osp.join(eth_root, 'raw', 'all_data', 'students003.txt')) as f:
        changed.write_text(f.read().replace('\t', ' ', 1))
    with pytest.raises(TrackFormatError, match='sha256 mismatch') as info:
        ETHUCY(str(tmp_path), 'test', target='univ')
    assert info.value.path == str(changed)


def test_missing_raw_file(eth_root, tmp_path, monkeypatch):
    _link_root(eth_root, tmp_path, ['all_data/students001.txt'])
    fetched = []
    monkeypatch.setattr(eth_ucy, 'download_url',
                        lambda url, folder: fetched.append(url))
    with pytest.raises(TrackFormatError, match='file is missing') as info:
        ETHUCY(str(tmp_path), 'test', target='univ')
    assert info.value.path == str(tmp_path / 'raw' / 'all_data' /
                                  'students003.txt')
    assert f'{RAW_URL}/all_data/students003.txt' in fetched


def test_domain_tables_are_the_whole_recordings(eth_root):
    tables = ETHUCY.domain_tables(eth_root)
    assert [d for d, _ in tables] == ['eth', 'hotel', 'zara1', 'zara2',
                                      'zara3', 'univ', 'univ',
                                      'uni_examples']
    assert [len(t) for _, t in tables] == [5492, 6543, 5153, 9722, 5005,
                                           21813, 17953, 2747]
    assert tables[0][1].source == 'biwi_eth.txt'


def test_no_window_spans_a_gap_so_even_spacing_changes_nothing(
        eth_root, hotel_test, tmp_path):
    # biwi_hotel has 26 frame gaps (nobody present), but no pedestrian is
    # on both sides of one, so no Social-GAN window spans a gap.
    tracks = read_social_gan_txt(
        osp.join(eth_root, 'raw', 'all_data', 'biwi_hotel.txt'))
    assert (np.diff(np.unique(tracks.frame)) != 10).sum() == 26
    even = ETHUCY(eth_root, 'test', target='hotel', even_spacing=True,
                  processed_dir=str(tmp_path))
    assert even.processed_paths != hotel_test.processed_paths
    assert [int(d.start_frame) for d in even] == [
        int(d.start_frame) for d in hotel_test]
