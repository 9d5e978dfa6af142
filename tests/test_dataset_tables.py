r"""The statistics tables of the dataset classes' docstrings are those
:mod:`benchmarks.dataset_tables` computes from the staged data, and every
dataset class has one or a stated reason not to."""
import pytest

from benchmarks import dataset_tables
from metatra_pyg.datasets import NBAArrays, registry

CLASSES = {registry.dataset_class(n).__name__: registry.dataset_class(n)
           for n in registry.DATASETS}
CLASSES['NBAArrays'] = NBAArrays


def test_every_dataset_class_has_a_table_or_a_reason():
    for name, cls in CLASSES.items():
        assert (name in dataset_tables.TABLES) != (
            name in dataset_tables.NO_TABLE), name
        has_table = dataset_tables.docstring_table(cls) is not None
        assert has_table == (name in dataset_tables.TABLES), name


@pytest.mark.slow  # processes 20 splits (about 90 s with an empty cache)
@pytest.mark.parametrize('name', sorted(dataset_tables.TABLES))
def test_docstring_table_is_current(name, data_root, monkeypatch):
    monkeypatch.setenv('METATRA_DATA', data_root)
    assert dataset_tables.docstring_table(CLASSES[name]) == \
        dataset_tables.table(name)
