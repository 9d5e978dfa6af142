import csv
import io

from metatra_pyg.models.baselines import ConstantVelocity
from metatra_pyg.apps.scoring import (EVALUATE_CSV_COLUMNS, evaluate_folds,
                                      evaluation_csv, non_finite)


def test_non_finite_names_the_first_bad_number():
    assert non_finite({'a': 1.0, 'b': [2.0, {'c': 3.0}]}) is None
    key, value = non_finite({'a': 1.0, 'b': [2.0, {'c': float('nan')}]})
    assert key == 'b[1].c' and value != value
    assert non_finite({'x': float('inf')}) == ('x', float('inf'))


def test_evaluate_folds_and_its_csv(crowds_root, crowds_kwargs, capsys):
    # Two folds scored on their test splits alone, printed per fold and on
    # average, and written as one CSV row per fold plus the average.
    result = evaluate_folds('synthetic', crowds_root, ['plaza', 'corridor'],
                            ConstantVelocity(crowds_kwargs['pred_len']), 1,
                            crowds_kwargs, progress=False)
    assert set(result['folds']) == {'plaza', 'corridor'}
    err = capsys.readouterr().err
    assert 'plaza' in err and 'average' in err
    mean = sum(r['minADE'] for r in result['folds'].values()) / 2
    assert abs(result['average']['minADE'] - mean) < 1e-12
    rows = list(csv.DictReader(io.StringIO(evaluation_csv(result))))
    assert [r['fold'] for r in rows] == ['plaza', 'corridor', 'average']
    assert tuple(rows[0]) == EVALUATE_CSV_COLUMNS
    assert int(rows[2]['windows']) == sum(
        r['num_windows'] for r in result['folds'].values())
    assert rows[0]['protocol'] == 'loo'
