import json

import pytest
import torch

from metatra_pyg.engine.checkpoint import load_checkpoint, load_model
from metatra_pyg.apps.experiment import (DEFAULT_CONFIG, build_model,
                                         hold_out_source, load_config,
                                         merge_config, read_config,
                                         source_speed_ratio, train_fold,
                                         update_config, with_budget)
from metatra_pyg.meta import PathGroup
from metatra_pyg.models import LSTMCVAE, MetaTra
from metatra_pyg.apps.predict import checkpoint_protocol


def test_merge_config_sections_and_backbones():
    config = merge_config({'train': {'epochs': 2}})
    assert config['train']['epochs'] == 2
    assert config['model'] == DEFAULT_CONFIG['model']
    lstm = merge_config({'backbone': 'LSTMCVAE', 'model': {'latent_dim': 4}})
    assert lstm['model'] == {'latent_dim': 4}  # MetaTra's keys are dropped
    with pytest.raises(KeyError, match='unknown config section'):
        merge_config({'optimizer': {}})
    with pytest.raises(TypeError):
        merge_config({'train': {'epoch': 2}})
    with pytest.raises(TypeError):
        merge_config({'mgtp': {'paths_': 2}})


def test_update_config_key_by_key_and_backbones():
    base = {'model': {'hidden_channels': 8, 'heads': 2},
            'augment': {'scale': [0.5, 2.0]}}
    out = update_config(base, {'model': {'heads': 4},
                               'augment': {'scale': None}})
    assert out == {'model': {'hidden_channels': 8, 'heads': 4},
                   'augment': {'scale': None}}
    assert base['model']['heads'] == 2  # a copy
    # The same backbone keeps the model keys, another one drops them.
    assert update_config(base, {'backbone': 'MetaTra'})['model'] == \
        base['model']
    lstm = update_config(base, {'backbone': 'LSTMCVAE'})
    assert lstm['backbone'] == 'LSTMCVAE' and lstm['model'] == {}


def test_read_config_resolves_extends(tmp_path):
    # A variant names only what differs from the file it extends (a path
    # relative to its own folder), through any number of files.
    (tmp_path / 'sub').mkdir()
    with open(tmp_path / 'recipe.json', 'w') as f:
        json.dump({'model': {'hidden_channels': 8, 'latent_dim': 4},
                   'train': {'epochs': 3, 'lr': 0.01}}, f)
    with open(tmp_path / 'sub' / 'px.json', 'w') as f:
        json.dump({'extends': '../recipe.json', 'model': {'scale': 25.0}}, f)
    with open(tmp_path / 'px_long.json', 'w') as f:
        json.dump({'extends': 'sub/px.json', 'train': {'epochs': 5}}, f)
    assert read_config(str(tmp_path / 'px_long.json')) == {
        'model': {'hidden_channels': 8, 'latent_dim': 4, 'scale': 25.0},
        'train': {'epochs': 5, 'lr': 0.01}}
    config = load_config(str(tmp_path / 'px_long.json'))
    assert config['model']['scale'] == 25.0
    assert config['model']['heads'] == DEFAULT_CONFIG['model']['heads']
    # Errors name the chain; a cycle is an error, not a recursion.
    with open(tmp_path / 'gone.json', 'w') as f:
        json.dump({'extends': 'nope.json'}, f)
    with pytest.raises(FileNotFoundError, match=r'gone.json: extends '
                       r'\S*nope.json: no such file'):
        read_config(str(tmp_path / 'gone.json'))
    with open(tmp_path / 'a.json', 'w') as f:
        json.dump({'extends': 'b.json'}, f)
    with open(tmp_path / 'b.json', 'w') as f:
        json.dump({'extends': 'a.json'}, f)
    with pytest.raises(ValueError, match=r'extends \S*a.json, which extends '
                       'it back'):
        read_config(str(tmp_path / 'a.json'))
    with open(tmp_path / 'num.json', 'w') as f:
        json.dump({'extends': 3}, f)
    with pytest.raises(ValueError, match='"extends" must be the path of a '
                       'run config file, not 3'):
        read_config(str(tmp_path / 'num.json'))


def test_build_model(crowds):
    train = crowds[0]
    small = {'hidden_channels': 8, 'latent_dim': 4, 'heads': 2}
    model = build_model(merge_config({'model': small}), train)
    assert isinstance(model, MetaTra) and model.obs_len == train.obs_len
    lstm = build_model(merge_config({'backbone': 'LSTMCVAE', 'model': {
        'hidden_channels': 8, 'latent_dim': 4}}), train)
    assert isinstance(lstm, LSTMCVAE)
    with pytest.raises(ValueError, match='unknown backbone'):
        build_model({**merge_config(), 'backbone': 'GRU'}, train)


@pytest.mark.parametrize('method', ['erm', 'mgtp'])
def test_train_fold_both_methods(method, crowds, crowds_root,
                                 crowds_kwargs, tmp_path):
    config = merge_config({
        'model': {'hidden_channels': 8, 'latent_dim': 4, 'heads': 2},
        'train': {'epochs': 1, 'batch_size': 16, 'val_k': 2},
        'mgtp': {'outer_steps': 1, 'paths': 2, 'serial_steps': 1,
                 'batch_size': 4, 'val_k': 2},
    })
    out = str(tmp_path / method)
    history = train_fold('synthetic', crowds_root, 'plaza', out, config,
                         method=method, threads=1, options=crowds_kwargs,
                         progress=False)
    assert history['best_val_minADE'] > 0
    ckpt = load_checkpoint(out + '/best.pt')
    assert ckpt['extra']['method'] == method
    assert 'plaza' not in ckpt['extra']['source_domains']
    assert json.loads(ckpt['extra']['config']) == config
    assert isinstance(load_model(out + '/best.pt'), MetaTra)
    protocol = checkpoint_protocol(out + '/best.pt')
    assert protocol.dt == 0.4 and protocol.unit == 'm'
    assert protocol.schema.to_dict() == crowds[0].schema.to_dict()
    with pytest.raises(ValueError, match='method'):
        train_fold('synthetic', crowds_root, 'plaza', out, config, 'sgd')


def test_train_fold_broadcasts_the_initial_weights_to_its_paths(
        crowds_root, crowds_kwargs, tmp_path):
    broadcast = []

    class Paths(PathGroup):
        def broadcast(self, model):
            broadcast.append(type(model).__name__)

    config = merge_config({
        'model': {'hidden_channels': 8, 'latent_dim': 4, 'heads': 2},
        'mgtp': {'outer_steps': 1, 'paths': 1, 'serial_steps': 1,
                 'batch_size': 4, 'val_k': 2},
    })
    train_fold('synthetic', crowds_root, 'plaza', str(tmp_path / 'm'),
               config, 'mgtp', threads=1, options=crowds_kwargs,
               progress=False, paths=Paths(1))
    assert broadcast == ['MetaTra']  # once, before training


def test_with_budget_sets_the_methods_section():
    config = merge_config()
    assert with_budget(config, 'erm', 60)['train']['max_seconds'] == 60.0
    assert with_budget(config, 'mgtp', 60)['mgtp']['max_seconds'] == 60.0
    assert config['train']['max_seconds'] == 0.0  # a copy
    with pytest.raises(ValueError, match='method'):
        with_budget(config, 'sgd', 60)


@pytest.mark.slow
def test_train_fold_starts_from_a_checkpoint_of_the_same_fold(
        crowds, crowds_root, crowds_kwargs, tmp_path):
    config = merge_config({
        'model': {'hidden_channels': 8, 'latent_dim': 4, 'heads': 2},
        'train': {'epochs': 1, 'batch_size': 16, 'val_k': 2},
        'mgtp': {'outer_steps': 1, 'paths': 1, 'serial_steps': 1,
                 'batch_size': 4, 'val_k': 2, 'outer_lr': 0.0},
    })
    kwargs = dict(threads=1, options=crowds_kwargs, progress=False)
    erm = str(tmp_path / 'erm')
    train_fold('synthetic', crowds_root, 'plaza', erm, config, **kwargs)
    start = load_checkpoint(erm + '/last.pt')['state_dict']
    # kappa = 0: MGTP keeps the initial weights, so they must be the ERM's.
    out = str(tmp_path / 'mgtp')
    train_fold('synthetic', crowds_root, 'plaza', out, config, 'mgtp',
               init=erm + '/last.pt', **kwargs)
    ckpt = load_checkpoint(out + '/last.pt')
    assert ckpt['extra']['init'] == erm + '/last.pt'
    for name, value in start.items():
        assert torch.equal(ckpt['state_dict'][name], value), name
    with pytest.raises(ValueError, match='trained for fold'):
        train_fold('synthetic', crowds_root, 'corridor', str(tmp_path / 'x'),
                   config, 'mgtp', init=erm + '/last.pt', **kwargs)
    other = merge_config({**config, 'model': {'hidden_channels': 16}})
    with pytest.raises(ValueError, match='another config'):
        train_fold('synthetic', crowds_root, 'plaza', str(tmp_path / 'y'),
                   other, 'mgtp', init=erm + '/last.pt', **kwargs)


def test_hold_out_source_splits_by_domain(crowds):
    train, val, _ = crowds
    held = train.domains[0]
    rest, check = hold_out_source(train, val, held)
    assert held not in rest.domains
    assert sorted(rest.domains + [held]) == train.domains
    assert check.domains == [held]
    assert len(rest) + sum(d == held for d in train.domain_of_scene) == \
        len(train)
    with pytest.raises(ValueError, match='not a source domain'):
        hold_out_source(train, val, 'plaza')


def test_train_fold_with_a_validation_domain(crowds, crowds_root,
                                             crowds_kwargs, tmp_path):
    config = merge_config({
        'model': {'hidden_channels': 8, 'latent_dim': 4, 'heads': 2,
                  'input_frame': 'heading', 'edge_features': True},
        'train': {'epochs': 1, 'batch_size': 16, 'val_k': 2},
        'augment': {'rotate': True, 'flip': True, 'scale': [0.8, 1.5]}})
    held = crowds[0].domains[0]
    out = str(tmp_path / 'losdo')
    train_fold('synthetic', crowds_root, 'plaza', out, config, threads=1,
               options=crowds_kwargs, progress=False,
               validation_domain=held)
    extra = load_checkpoint(out + '/best.pt')['extra']
    assert extra['validation_domain'] == held
    assert held not in extra['source_domains']
    assert load_model(out + '/best.pt').input_frame == 'heading'


def test_source_speed_ratio_is_fastest_over_slowest_source_domain(crowds):
    train = crowds[0]
    speeds = []
    for index in train.domain_indices().values():
        steps = torch.cat([
            (s['pedestrian'].x[:, 1:, :2] - s['pedestrian'].x[:, :-1, :2])
            .norm(dim=-1).flatten() for s in train.index_select(index)])
        speeds.append(steps.mean().item())
    ratio = source_speed_ratio(train)
    assert ratio == pytest.approx(max(speeds) / min(speeds), rel=1e-5)
    assert ratio > 1.0


def test_train_fold_with_the_source_speed_range(crowds, crowds_root,
                                                crowds_kwargs, tmp_path):
    config = merge_config({
        'model': {'hidden_channels': 8, 'latent_dim': 4, 'heads': 2,
                  'input_frame': 'heading', 'edge_features': True,
                  'decoder': 'modes', 'heading': 'last_moving'},
        'train': {'epochs': 1, 'batch_size': 16},
        'augment': {'rotate': True, 'scale': 'source_speeds'}})
    train_fold('synthetic', crowds_root, 'plaza', str(tmp_path), config,
               options=crowds_kwargs, progress=False)
    extra = load_checkpoint(str(tmp_path / 'best.pt'))['extra']
    assert extra['speed_ratio'] == pytest.approx(
        source_speed_ratio(crowds[0]))
    assert load_model(str(tmp_path / 'best.pt')).decoder_type == 'modes'
