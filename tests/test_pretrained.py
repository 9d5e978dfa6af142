import json
import os
import os.path as osp

import pytest
import torch

from metatra_pyg.apps import pretrained
from metatra_pyg.engine.checkpoint import (checkpoint_protocol,
                                           load_checkpoint, load_model)
from metatra_pyg.datasets.eth_ucy import ETHUCY
from metatra_pyg.apps.pretrained import (UnknownModelError, available_models,
                                         checkpoint_path, fetch, intended_use,
                                         models_table, read_manifest,
                                         sha256_of)

ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))


@pytest.fixture(autouse=True)
def _no_user_manifests(monkeypatch):
    monkeypatch.delenv(pretrained.MANIFESTS_VARIABLE, raising=False)


#: What the package ships: benchmark -> (dataset, unit, model names).
SHIPPED = {
    'eth_ucy_dualtt_erm': ('eth_ucy', 'm',
                           [f'eth_ucy/{f}' for f in ETHUCY.FOLDS]),
    'eth_ucy_all_decoder_modes_30epochs': ('eth_ucy', 'm', ['eth_ucy/all']),
    'nba_games_decoder_modes_30epochs': ('nba', 'm', ['nba/games']),
    'sdd_trajnet_decoder_modes_30epochs': ('sdd', 'px', ['sdd/trajnet']),
}


def test_shipped_models_are_picked_on_source_data():
    # One model per ETH-UCY fold, all ETH-UCY scenes, the NBA split by game
    # and the SDD TrajNet split, each the seed with the best
    # source-validation score.
    models = available_models()
    assert list(models) == [n for _, _, names in SHIPPED.values()
                            for n in names]
    with open(osp.join(ROOT, 'benchmarks', 'artifacts.json')) as f:
        artifact_sha256 = {e['file']: e['sha256']
                           for e in json.load(f)['files']}
    total = 0
    for benchmark, (dataset, unit, names) in SHIPPED.items():
        with open(osp.join(ROOT, 'benchmarks', 'results',
                           f'{benchmark}.json')) as f:
            summary = json.load(f)
        for name in names:
            model = models[name]
            fold = name.split('/')[1]
            protocol = summary.get('split_protocol', 'loo')
            assert (model.dataset, model.fold, model.protocol) == (
                dataset, fold, protocol)
            assert model.info['unit'] == unit
            seed = min(summary['folds'][fold]['runs'],
                       key=lambda r: r['best_val_minADE'])['seed']
            source = osp.join(ROOT, 'benchmarks', 'checkpoints', benchmark,
                              f'{fold}_s{seed}.pt')
            assert model.info['source'] == osp.relpath(source, ROOT)
            # The source checkpoint is in the tree, or described (sha256)
            # by the artifacts manifest when its benchmark stays out of git.
            expected = (sha256_of(source) if osp.isfile(source) else
                        artifact_sha256[f'{benchmark}/{fold}_s{seed}.pt'])
            assert sha256_of(fetch(model)) == expected == model.sha256
            assert osp.getsize(model.file) == model.size
            total += model.size
            ckpt = load_checkpoint(model.file)
            assert ckpt['extra']['dataset'] == dataset
            assert ckpt['extra']['fold'] == (fold if protocol == 'loo'
                                             else None)
            assert {v.dtype for v in ckpt['state_dict'].values()
                    if v.is_floating_point()} == {torch.float16}
            assert 'optimizer' not in ckpt  # weights only
            assert checkpoint_protocol(model.file).dt == 0.4
            assert checkpoint_protocol(model.file).unit == unit
    assert total < 6e6  # a few MB in all


def test_the_shipped_files_are_package_data():
    tomllib = pytest.importorskip('tomllib')  # Python >= 3.11
    with open(osp.join(ROOT, 'pyproject.toml'), 'rb') as f:
        data = tomllib.load(f)
    assert {'weights/manifest.json', 'weights/*.pt'} <= set(
        data['tool']['setuptools']['package-data']['metatra_pyg'])


def test_names_and_paths_resolve(tmp_path):
    zara1 = available_models()['eth_ucy/zara1']
    assert checkpoint_path('eth_ucy/zara1') == zara1.file
    assert load_model(checkpoint_path('eth_ucy/zara1')).config[
        'input_frame'] == 'heading'
    path = tmp_path / 'best.pt'
    path.write_bytes(b'')
    assert checkpoint_path(str(path)) == str(path)  # files are files
    for missing in ('runs/x/best.pt', 'nope.pt', str(tmp_path / 'a' / 'b')):
        assert checkpoint_path(missing) == missing  # load_checkpoint's say
    with pytest.raises(UnknownModelError, match="'eth_ucy/zara9' is "
                       "neither a checkpoint file nor a known model name "
                       r"\(metatra-pyg models lists them: eth_ucy/eth, "):
        checkpoint_path('eth_ucy/zara9')


def tiny_checkpoint(path):
    from metatra_pyg.engine.checkpoint import model_entry, save_checkpoint
    from metatra_pyg.models.lstm_cvae import LSTMCVAE
    model = LSTMCVAE(['pedestrian'], obs_len=4, pred_len=3,
                     hidden_channels=4, latent_dim=2)
    save_checkpoint({'model': model_entry(model),
                     'state_dict': model.state_dict()}, str(path))
    return str(path)


def write_manifest(path, *entries):
    path.write_text(json.dumps({'models': list(entries)}))
    return str(path)


def hosted(tmp_path, sha256=None, name='mine/tiny'):
    source = tiny_checkpoint(tmp_path / 'hosted.pt')
    return source, {'name': name, 'dataset': 'synthetic', 'fold': 'plaza',
                    'protocol': 'loo', 'url': f'file://{source}',
                    'sha256': sha256 or sha256_of(source)}


def test_a_hosted_model_is_fetched_once_and_verified(tmp_path, monkeypatch):
    source, entry = hosted(tmp_path)
    manifest = write_manifest(tmp_path / 'models.json', entry)
    monkeypatch.setenv(pretrained.MANIFESTS_VARIABLE, manifest)
    models = available_models()
    assert list(models)[-1] == 'mine/tiny'
    path = checkpoint_path('mine/tiny')
    assert path.startswith(pretrained.model_cache_dir())
    assert sha256_of(path) == entry['sha256']
    assert load_model(path).config['hidden_channels'] == 4
    os.remove(source)  # the cached copy serves from now on
    assert checkpoint_path('mine/tiny') == path
    with open(path, 'ab') as f:  # a damaged cache is fetched again ...
        f.write(b'x')
    with pytest.raises(ValueError, match='download of file://.* failed'):
        checkpoint_path('mine/tiny')  # ... from a source that is gone
    assert 'mine/tiny' in models_table(list(models.values()))


def test_a_wrong_checksum_is_refused_and_not_kept(tmp_path, monkeypatch):
    _, entry = hosted(tmp_path, sha256='0' * 64)
    monkeypatch.setenv(pretrained.MANIFESTS_VARIABLE,
                       write_manifest(tmp_path / 'models.json', entry))
    with pytest.raises(ValueError, match=r'model mine/tiny \(.*models.json\)'
                       r': the download of file://.*hosted.pt has sha256 '
                       r'[0-9a-f]{64}, not 0{64}; refusing it') as e:
        checkpoint_path('mine/tiny')
    assert '\n' not in str(e.value)
    folder = osp.join(pretrained.model_cache_dir(), '0' * 64)
    assert not osp.isdir(folder) or not os.listdir(folder)


def test_a_changed_shipped_file_is_refused(tmp_path):
    path = tiny_checkpoint(tmp_path / 'local.pt')
    manifest = write_manifest(tmp_path / 'm.json', {
        'name': 'mine/local', 'dataset': 'synthetic', 'fold': 'plaza',
        'protocol': 'loo', 'file': 'local.pt', 'sha256': 'a' * 64})
    [model] = read_manifest(manifest)
    assert model.file == path  # relative to the manifest
    with pytest.raises(ValueError, match='local.pt has sha256 .*, not a{64}; '
                       'refusing it'):
        fetch(model)


GOOD = {'name': 'mine/x', 'dataset': 'd', 'fold': 'f', 'protocol': 'loo',
        'file': 'x.pt', 'sha256': 'b' * 64}


@pytest.mark.parametrize('text, match', [
    ('{"models": [', r'm.json:1:\d+: not valid JSON'),
    ('[1]', 'a model manifest is a JSON object with a list "models"'),
    ('{"models": [3]}', 'model 1 is not a JSON object'),
    (json.dumps({'models': [{k: v for k, v in GOOD.items()
                             if k != 'fold'}]}),
     r'model 1 \(mine/x\): needs "fold"'),
    (json.dumps({'models': [{**GOOD, 'url': 'file:///x.pt'}]}),
     'needs exactly one of "file" and "url"'),
    (json.dumps({'models': [{**GOOD, 'sha256': 'B' * 64}]}),
     '"sha256" must be 64 lowercase hex digits'),
    (json.dumps({'models': [{**GOOD, 'name': 'x'}]}),
     "name 'x' must look like \"dataset/model\""),
    (json.dumps({'models': [{**GOOD, 'size': -1}]}),
     '"size" must be a number of bytes'),
    (json.dumps({'models': [GOOD, GOOD]}),
     "the model name 'mine/x' is also declared in"),
])
def test_bad_manifests_are_one_line_errors(tmp_path, text, match):
    path = tmp_path / 'm.json'
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as e:
        read_manifest(str(path))
    assert str(e.value).startswith(str(path)) and '\n' not in str(e.value)


def test_a_user_manifest_cannot_redefine_a_shipped_name(tmp_path,
                                                        monkeypatch):
    manifest = write_manifest(tmp_path / 'm.json',
                              {**GOOD, 'name': 'eth_ucy/zara1'})
    monkeypatch.setenv(pretrained.MANIFESTS_VARIABLE, manifest)
    with pytest.raises(ValueError, match="'eth_ucy/zara1' is also declared "
                       "in .*weights/manifest.json"):
        available_models()
    with pytest.raises(ValueError, match='no such model manifest'):
        available_models([str(tmp_path / 'nope.json')])


def test_predict_with_a_model_name(tmp_path):
    from metatra_pyg.apps.predict import predict_tracks
    rows = [f'{10 * f},{a},{0.4 * f + a:.2f},{0.1 * a * f:.2f}'
            for f in range(8) for a in range(3)]
    path = tmp_path / 'tracks.csv'
    path.write_text('frame,agent,x,y\n' + '\n'.join(rows) + '\n')
    result = predict_tracks('eth_ucy/zara1', str(path), k=3, device='cpu')
    assert result.prediction.samples['pedestrian'].shape == (3, 3, 12, 2)


def test_the_models_table_says_what_each_model_is_for():
    def entry(dataset, fold, protocol):
        return pretrained.PretrainedModel(f'{dataset}/{fold}', dataset, fold,
                                          protocol, '0' * 64, 'm.json',
                                          file='m.pt')
    assert intended_use(entry('eth_ucy', 'zara1', 'loo')) == \
        'unseen zara1 (never trained on it)'
    assert intended_use(entry('eth_ucy', 'all', 'all')) == \
        'your own pedestrian data (all ETH-UCY scenes)'
    assert intended_use(entry('nba', 'games', 'games')) == \
        'nba (games split, in-domain)'
    table = models_table([entry('eth_ucy', 'all', 'all')]).splitlines()
    assert table[0].split()[-1] == 'use'
    assert table[1].endswith('your own pedestrian data (all ETH-UCY scenes)')
