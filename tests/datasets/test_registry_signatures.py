r"""Every dataset class takes the one constructor contract of
:class:`~metatra_pyg.datasets.TrajectoryDataset` (docs/architecture.md):
:obj:`Cls(root, split, *, <shared options>, <its own options>)`, the shared
options declared once, keyword-only, in :obj:`TrajectoryDataset.__init__`,
a class's other defaults in :obj:`default_options` and the options its
protocol fixes in :obj:`fixed_options`."""
import inspect

import pytest

from metatra_pyg.data import NeighborRelation
from metatra_pyg.datasets import NBAArrays, TrajectoryDataset, registry

CLASSES = {name: registry.dataset_class(name) for name in registry.DATASETS}
CLASSES['nba_arrays'] = NBAArrays
SHARED = TrajectoryDataset.shared_options()
KEYWORD_ONLY = inspect.Parameter.KEYWORD_ONLY

#: The defaults of each class that are not the contract's, written out.
PROTOCOL = {'obs_len': 5, 'pred_len': 10}
DEFAULTS = {'eth_ucy': {}, 'synthetic': {}, 'nba_arrays': {},
            'sdd': {'min_agents': 1}, 'sdd_all': {'min_agents': 1},
            'nba': PROTOCOL, 'metrica': PROTOCOL, 'metrica_excerpt': PROTOCOL,
            'files': {'split': 'test', 'even_spacing': True}}

#: Processed file names (the cache keys) of constructor calls, as computed
#: before the contract was declared once (commit 084f731): caches stay
#: valid.
CACHE_KEYS = [
    ('eth_ucy', {}, 'train_c88168bbb0b5.pt'),
    ('eth_ucy', {'split': 'test', 'target': 'hotel'}, 'test_5494fc58ba94.pt'),
    ('eth_ucy', {'split': 'test', 'target': 'eth', 'eth_test_scale': 0.6},
     'test_00c2f1e0813f.pt'),
    ('eth_ucy', {'split': 'val', 'target': 'univ', 'even_spacing': True,
                 'min_agents': 1, 'obs_len': 4, 'pred_len': 6},
     'val_467224f7eb38.pt'),
    ('eth_ucy', {'relations': 'merged'}, 'train_a8f81d735c5d.pt'),
    ('eth_ucy', {'relations': [NeighborRelation(1.0, name='neighbor')]},
     'train_ef58ee1babce.pt'),
    ('synthetic', {}, 'train_595f6d380944.pt'),
    ('synthetic', {'split': 'test', 'target': 'plaza', 'seed': 3},
     'test_1341b856f41a.pt'),
    ('sdd', {}, 'trajnet_px_train_ede2f8cbcf9d.pt'),
    ('sdd', {'relations': []}, 'trajnet_px_train_ede2f8cbcf9d.pt'),
    ('sdd', {'split': 'test'}, 'trajnet_px_test_c41dc0bfec3a.pt'),
    ('sdd', {'unit': 'm', 'target': 'coupa'},
     'loo-coupa_m_train_aab98531f7db.pt'),
    ('sdd', {'recordings': ['coupa_0'], 'min_agents': 2},
     'trajnet_px_train_f41cfbc823a4.pt'),
    ('sdd_all', {}, 'videos_px_train_daf4ba771a8a.pt'),
    ('sdd_all', {'split': 'val', 'unit': 'm'}, 'videos_m_val_80189b2c8621.pt'),
    ('nba', {}, 'train_38de536c7f5c.pt'),
    ('nba', {'split': 'test', 'target': 'GSW'}, 'test_ed3b4c31b460.pt'),
    ('nba', {'dt': 0.2, 'obs_len': 10, 'pred_len': 20},
     'train_7bdbdcb3d536.pt'),
    ('metrica', {}, 'train_d7971e9690d2.pt'),
    ('metrica', {'split': 'test', 'target': 'Sample_Game_3'},
     'test_3d443b0c28e0.pt'),
    ('metrica_excerpt', {'split': 'test', 'target': 'kloppy_epts_excerpt',
                         'obs_len': 3, 'pred_len': 5, 'dt': 0.2},
     'test_c548bb9b6085.pt'),
    ('files', {}, 'files_test_e597e000e4df.pt'),
    ('files', {'split': 'train'}, 'files_train_c59d8f742508.pt'),
    ('files', {'target': 'plaza', 'even_spacing': False},
     'loo-plaza_test_1c4f83baa88a.pt'),
    ('files', {'files': ['plaza.csv'], 'dt': 0.2, 'source_dt': 0.1},
     'files_test_7af256096007.pt'),
    ('nba_arrays', {'split': 'test'}, 'test_6b9a99549019.pt'),
    ('nba_arrays', {'split': 'test', 'fmt': 'led'}, 'test_0c559d65ff79.pt'),
]


@pytest.fixture
def unprocessed(monkeypatch, tmp_path):
    r"""Constructs a dataset under :obj:`tmp_path` without reading or
    processing anything (its options, file names and config only)."""
    monkeypatch.setattr(TrajectoryDataset, 'fetch_raw', lambda self: None)
    monkeypatch.setattr(TrajectoryDataset, 'prepare', lambda self: None)
    monkeypatch.setattr(TrajectoryDataset, '_use', lambda self, *args: None)
    for name in ('plaza.csv', 'hall.txt'):  # for TrackFiles
        (tmp_path / name).write_text('frame,agent,x,y\n0,1,0.0,0.0\n')

    def construct(name, **options):
        return CLASSES[name](str(tmp_path), **options)
    return construct


def test_the_contract():
    assert list(SHARED) == ['target', 'obs_len', 'pred_len', 'relations',
                            'transform', 'pre_transform', 'pre_filter',
                            'force_reload', 'min_agents', 'even_spacing',
                            'processed_dir']
    assert all(p.kind is KEYWORD_ONLY for p in SHARED.values())
    assert {n: SHARED[n].default for n in ('obs_len', 'pred_len',
                                           'min_agents', 'even_spacing')} \
        == {'obs_len': 8, 'pred_len': 12, 'min_agents': 2,
            'even_spacing': False}


@pytest.mark.parametrize('name', sorted(CLASSES))
def test_signature_is_the_contract_with_the_class_defaults(name):
    cls = CLASSES[name]
    params = inspect.signature(cls).parameters
    assert list(params)[:2] == ['root', 'split']
    assert params['root'].default is None
    assert params['split'].default == DEFAULTS[name].get('split', 'train')
    assert all(p.kind is KEYWORD_ONLY for p in list(params.values())[2:])
    expected = {n: p.replace(default=DEFAULTS[name].get(n, p.default))
                for n, p in SHARED.items() if n not in cls.fixed_options}
    assert {n: p for n, p in params.items() if n in SHARED} == expected


@pytest.mark.parametrize('name', sorted(CLASSES))
def test_init_does_not_repeat_the_shared_options(name):
    own = inspect.signature(CLASSES[name].__init__).parameters
    assert own['options'].kind is inspect.Parameter.VAR_KEYWORD
    assert not set(own) & set(SHARED), name


@pytest.mark.parametrize('name', sorted(CLASSES))
def test_the_defaults_land(name, unprocessed):
    params = inspect.signature(CLASSES[name]).parameters
    ds = unprocessed(name)
    for option in ('split', 'target', 'obs_len', 'pred_len', 'min_agents',
                   'even_spacing'):
        if option in params:
            assert getattr(ds, option) == params[option].default, option


@pytest.mark.parametrize('name', sorted(CLASSES))
def test_an_unknown_option_is_refused_in_one_line(name):
    cls = CLASSES[name]
    with pytest.raises(TypeError, match=rf"^{cls.__name__}\(\) got an "
                       r"unexpected keyword argument 'window'$"):
        cls('nowhere', window=3)


def test_a_fixed_option_is_refused_in_one_line():
    # NBAArrays' steps are the arrays' own.
    assert NBAArrays.fixed_options == ('obs_len', 'pred_len')
    for option in NBAArrays.fixed_options:
        with pytest.raises(ValueError, match=rf'^NBAArrays takes no '
                           rf'{option}: the dataset fixes it \(got 5\)$'):
            NBAArrays('nowhere', **{option: 5})


def test_defaults_name_shared_options():
    with pytest.raises(TypeError, match=r"\['min_agent'\] are not shared"):
        type('Typo', (TrajectoryDataset, ), {'default_options':
                                             {'min_agent': 1}})


def test_defaults_need_a_constructor_that_resolves_them():
    # The base constructor alone would keep min_agents=2.
    for data in ({'default_options': {'min_agents': 1}},
                 {'fixed_options': ('obs_len', )}):
        with pytest.raises(TypeError, match=r'^NoInit: default_options and '
                           r'fixed_options need an __init__'):
            type('NoInit', (TrajectoryDataset, ), data)
    type('Plain', (TrajectoryDataset, ), {})  # nothing to resolve: fine


@pytest.mark.parametrize('name,options,file_name', CACHE_KEYS)
def test_cache_keys_are_those_of_before(name, options, file_name,
                                        unprocessed):
    assert unprocessed(name, **options).processed_file_names == [file_name]
