r"""Protocols on the command line (issue 11): ``--protocol`` of evaluate,
train, plot and stats; evaluate builds only the test split it scores."""
import json
import os
import os.path as osp

import pytest

from metatra_pyg import cli
from metatra_pyg.engine.checkpoint import load_checkpoint
from metatra_pyg.datasets import registry
from metatra_pyg.datasets.nba import NBAArrays
from metatra_pyg.datasets.sdd import SDD

SMALL = {'train': 30, 'val': 30, 'test': 30}


def write_track_files(root):
    # Two recordings of straight walkers; frames 10 apart, 0.4 s.
    for name, speed in (('plaza', 0.3), ('station', 0.5)):
        rows = [f'{10 * f}\t{a}\t{speed * (f - 10 * a):.3f}\t{a:.1f}'
                for a in range(12) for f in range(10 * a, 10 * a + 80)]
        (root / f'{name}.txt').write_text('\n'.join(rows) + '\n')


def processed_files(folder):
    return sorted(name for _, _, names in os.walk(folder) for name in names
                  if name.endswith('.pt'))


def test_protocols_of_the_datasets():
    assert registry.protocols('eth_ucy') == ['loo', 'all']
    assert registry.protocols('sdd') == ['loo', 'trajnet']
    assert registry.protocols('sdd_all') == ['loo', 'videos']
    assert registry.protocols('nba') == ['loo', 'games']
    assert set(registry.PROTOCOL_DESCRIPTIONS) == {
        p for name in registry.DATASETS for p in registry.protocols(name)}
    assert registry.protocol_folds('sdd', 'trajnet') == [None]
    assert registry.protocol_folds('nba', 'loo') == list(
        registry.dataset_class('nba').FOLDS)
    with pytest.raises(ValueError, match="'trajnet' is not a protocol of "
                       'eth_ucy; choose from loo, all'):
        registry.check_protocol('eth_ucy', 'trajnet')
    with pytest.raises(ValueError, match='fixed splits, no fold'):
        registry.check_protocol('sdd', 'trajnet', 'coupa')
    with pytest.raises(ValueError, match="single domain 'nba'"):
        NBAArrays.test_split('nba', 'nowhere')


def test_test_split_builds_nothing_else(tmp_path):
    root = str(tmp_path / 'syn')
    test = registry.protocol_test_split('synthetic', root, 'loo', 'plaza',
                                        frames_per_split=SMALL)
    assert test.split == 'test' and test.domains == ['plaza']
    assert [n.split('_')[0] for n in processed_files(root)] == ['test']
    # The same scenes as the test split of the whole fold.
    fold = registry.dataset_class('synthetic').leave_one_domain_out(
        'plaza', root, frames_per_split=SMALL)
    assert fold[2].processed_paths == test.processed_paths
    assert len(processed_files(root)) == 3


def test_evaluate_builds_only_the_test_splits(tmp_path):
    root = tmp_path / 'mine'
    root.mkdir()
    write_track_files(root)
    out = tmp_path / 'cv.json'
    cli.main(['evaluate', '--dataset', 'files', '--root', str(root), '--dt',
              '0.4', '--unit', 'm', '--baseline', 'cv', '--json', str(out)])
    names = processed_files(root)
    assert len(names) == 2 and all(n.startswith(('loo-plaza_test_',
                                                 'loo-station_test_'))
                                   for n in names), names
    result = json.loads(out.read_text())
    assert result['protocol']['split'] == 'loo'
    assert {f['protocol']['split'] for f in result['folds'].values()} == {
        'loo'}


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch):
    cache = tmp_path / 'cache'
    monkeypatch.setenv('METATRA_CACHE', str(cache))
    return cache


@pytest.mark.slow
def test_evaluate_sdd_trajnet(data_root, fresh_cache, tmp_path, capsys):
    out = tmp_path / 'trajnet.json'
    cli.main(['evaluate', '--dataset', 'sdd', '--root',
              osp.join(data_root, 'sdd'), '--protocol', 'trajnet',
              '--baseline', 'cv', '--json', str(out), '--csv',
              str(tmp_path / 'trajnet.csv')])
    result = json.loads(out.read_text())
    assert list(result['folds']) == ['trajnet']
    res = result['folds']['trajnet']
    # The TrajNet test split: 1,999 windows of 2,829 pedestrians, scored in
    # pixels as published for constant velocity.
    assert (res['num_windows'], res['num_agents']) == (1999, 2829)
    assert res['minADE'] == pytest.approx(19.741, abs=1e-3)
    assert res['minFDE'] == pytest.approx(40.049, abs=1e-3)
    assert result['protocol']['split'] == 'trajnet'
    assert result['protocol']['unit'] == 'px'
    err = capsys.readouterr().err
    assert 'trajnet        windows   1999  agents   2829' in err
    # Only the TrajNet test split was built.
    assert [n.split('_')[:3] for n in processed_files(fresh_cache)] == [
        ['trajnet', 'px', 'test']]
    assert (tmp_path / 'trajnet.csv').read_text().splitlines()[1].startswith(
        'trajnet,1999,2829,') and 'trajnet' in (
            tmp_path / 'trajnet.csv').read_text().splitlines()[1][-8:]


@pytest.mark.slow
def test_evaluate_nba_by_game_with_two_node_types(data_root, fresh_cache,
                                                  tmp_path, capsys):
    # A coarse protocol (2 + 1 steps of 4 s) keeps the test fast.
    root = osp.join(data_root, 'nba')
    coarse = ['--obs-len', '2', '--pred-len', '1', '--dt', '4']
    out = tmp_path / 'games.json'
    for reduction in ('agent', 'scene'):
        cli.main(['evaluate', '--dataset', 'nba', '--root', root,
                  '--protocol', 'games', '--baseline', 'cv', '--reduction',
                  reduction, '--json', str(out), '--overwrite'] + coarse)
        result = json.loads(out.read_text())
        res = result['folds']['games']
        assert result['protocol']['split'] == 'games'
        assert res['protocol']['node_types'] == ['player', 'ball']
        assert res['num_agents'] == 11 * res['num_windows'] > 0
        # With K = 1 every reduction is the same figure.
        if reduction == 'agent':
            agent = res['minADE']
        else:
            assert res['minADE'] == pytest.approx(agent)
    assert [n.split('_')[0] for n in processed_files(fresh_cache)] == [
        'test']
    # The same scenes as the split by game of the Python API.
    test = registry.dataset_class('nba')(root, 'test', obs_len=2, pred_len=1,
                                         dt=4.0)
    assert len(test) == res['num_windows']
    assert test.domains == ['CLE', 'GSW', 'NYK', 'OKC', 'SAS']


@pytest.mark.slow
def test_stats_per_split_of_trajnet(data_root, tmp_path, capsys):
    out = tmp_path / 'stats'
    cli.main(['stats', '--dataset', 'sdd', '--root',
              osp.join(data_root, 'sdd'), '--protocol', 'trajnet', '--out',
              str(out)])
    stats = json.loads((out / 'sdd_trajnet_stats.json').read_text())
    assert set(stats) == {'train', 'val', 'test'}
    assert stats['test']['num_agents'] > stats['val']['num_agents'] > 0
    assert (out / 'sdd_trajnet_stats.png').exists()
    assert not (out / 'sdd_stats.json').exists()
    table = capsys.readouterr().out.splitlines()
    assert table[0].startswith('split ')
    assert [row.split()[0] for row in table[2:]] == ['test', 'train', 'val']


TINY = {'model': {'hidden_channels': 8, 'latent_dim': 4, 'heads': 1,
                  'variety_k': 0},
        'train': {'epochs': 1, 'batch_size': 16}}
#: Two TrajNet train scenes and one test scene keep training fast.
SCENES = ['gates_4', 'nexus_4', 'quad_1']


@pytest.mark.slow
def test_train_and_evaluate_on_trajnet(data_root, tmp_path, monkeypatch,
                                       capsys):
    root = osp.join(data_root, 'sdd')
    # The scenes option is not on the command line: add it to the dataset
    # options of every command.
    options = cli.checks.dataset_options
    monkeypatch.setattr(cli.commands, 'dataset_options',
                        lambda args: {**options(args), 'recordings': SCENES})
    config = tmp_path / 'tiny.json'
    config.write_text(json.dumps(TINY))
    run = tmp_path / 'run'
    cli.main(['train', '--dataset', 'sdd', '--root', root, '--protocol',
              'trajnet', '--config', str(config), '--out', str(run),
              '--threads', '1'])
    train = SDD(root, 'train', recordings=SCENES)
    err = capsys.readouterr().err
    assert (f'trajnet: train {len(train)} windows, {train.num_agents()} '
            f'agents (gates, nexus); val ') in err
    extra = load_checkpoint(str(run / 'best.pt'))['extra']
    # A standard protocol trains with fold None: the fixed splits.
    assert extra['fold'] is None and extra['dataset'] == 'sdd'
    assert extra['source_domains'] == ['gates', 'nexus']
    out = tmp_path / 'eval.json'
    cli.main(['evaluate', '--dataset', 'sdd', '--root', root, '--protocol',
              'trajnet', '--checkpoint', str(run / 'best.pt'), '--k', '2',
              '--json', str(out)])
    res = json.loads(out.read_text())['folds']['trajnet']
    test = SDD(root, 'test', recordings=SCENES)
    assert res['num_windows'] == len(test) == 2
    cli.main(['plot', '--dataset', 'sdd', '--root', root, '--protocol',
              'trajnet', '--baseline', 'cv', '--num', '1', '--out',
              str(tmp_path / 'png')])
    assert [p.name for p in (tmp_path / 'png').iterdir()] == [
        'trajnet_00000.png']
    assert 'trajnet: test 2 windows' in capsys.readouterr().err


def test_default_roots_are_never_the_current_folder(monkeypatch, tmp_path):
    from metatra_pyg.datasets import registry
    monkeypatch.setenv('METATRA_DATA', str(tmp_path / 'data'))
    assert registry.default_root('sdd_all') == str(tmp_path / 'data' / 'sdd')
    monkeypatch.delenv('METATRA_DATA')
    monkeypatch.setenv('METATRA_CACHE', str(tmp_path / 'cache'))
    assert registry.default_root('eth_ucy') == str(
        tmp_path / 'cache' / 'datasets' / 'eth_ucy')
