r"""Scoring a predictor on the test splits of a dataset's folds, as
``metatra-pyg evaluate`` and the baseline benchmark do: only the test splits
are built, each fold's figures are printed, checkpoint warnings (seen
domains, another step or unit) are shown, and the results can be written
as CSV."""
import csv
import io
import math
import sys
from typing import Any, Dict, List, Optional, TextIO, Tuple

from metatra_pyg.datasets import registry
from metatra_pyg.analysis.evaluation import checkpoint_warnings, evaluate


def non_finite(value: Any, key: str = '') -> Optional[Tuple[str, Any]]:
    r"""The first :obj:`(key, value)` of a nested result (dicts, lists)
    whose number is not finite, the key as a dotted path; :obj:`None` if
    every number is finite."""
    if isinstance(value, float) and not math.isfinite(value):
        return key, value
    if isinstance(value, dict):
        for k, v in value.items():
            found = non_finite(v, f'{key}.{k}' if key else str(k))
            if found:
                return found
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            found = non_finite(v, f'{key}[{i}]')
            if found:
                return found
    return None


def evaluate_folds(dataset: str, root: str,
                   fold_names: List[Optional[str]], model, k: int,
                   options: Dict, reduction: str = 'agent', horizons_s=(),
                   batch_size: int = 256, seed: int = 0,
                   progress: bool = True, check_finite: bool = False,
                   protocol: str = registry.LEAVE_ONE_OUT,
                   device: Optional[str] = None,
                   trained: Optional[Dict] = None,
                   table: Optional[TextIO] = None) -> Dict:
    r"""Scores :obj:`model` on the test split of each fold of
    :obj:`protocol` (:obj:`fold_names` :obj:`[None]` for a standard
    protocol's fixed test split, reported under the protocol's name). Only
    the test splits are built (:func:`~metatra_pyg.datasets.registry.
    protocol_test_split`). The result names the protocol
    (:obj:`protocol["split"]`); the counts and figures of each fold are
    printed on :obj:`table` (default: stderr) as a table, a line per fold
    (and the average).

    With :obj:`check_finite`, a non-finite prediction raises
    :class:`FloatingPointError` naming the window and the agent, and a
    non-finite figure (e.g. of NaN ground truth) naming the fold and the
    figure, before anything is printed for that fold. With :obj:`trained`
    (a checkpoint's :obj:`extra`), a one-line warning on stderr says when
    a fold's test domains were in its training data or the step or unit
    differ from its training protocol
    (:func:`~metatra_pyg.analysis.evaluation.checkpoint_warnings`).
    :obj:`device` is where the model samples (see
    :func:`~metatra_pyg.analysis.evaluation.evaluate`).
    """
    table = table if table is not None else sys.stderr
    out = {'dataset': dataset, 'k': k, 'folds': {}}
    for fold in fold_names:
        name = registry.fold_label(fold, protocol)
        test = registry.protocol_test_split(dataset, root, protocol, fold,
                                            **options)
        if trained is not None and len(test):
            fixed = protocol != registry.LEAVE_ONE_OUT and \
                trained.get('fold') is None
            for warning in checkpoint_warnings(
                    trained, dataset, test.domains, float(test[0].dt),
                    test[0].unit, fixed_split=fixed):
                print(f'warning: {name}: {warning}', file=sys.stderr)
        res = evaluate(model, test, k=k, batch_size=batch_size,
                       reduction=reduction, horizons_s=horizons_s,
                       seed=seed, progress=progress, desc=name,
                       device=device, check_finite=check_finite)
        found = non_finite(res) if check_finite else None
        if found:
            raise FloatingPointError(
                f'fold {name!r}: {found[0]} is {found[1]} (non-finite '
                f'predictions or ground truth); nothing was written')
        res['protocol']['split'] = protocol
        out['folds'][name] = res
        out['protocol'] = res['protocol']
        print(f'{name:<14} windows {res["num_windows"]:>6}  agents '
              f'{res["num_agents"]:>6}  minADE{k} {res["minADE"]:.3f}  '
              f'minFDE{k} {res["minFDE"]:.3f}  ({res["seconds"]:.1f} s)',
              file=table, flush=True)
    if len(fold_names) > 1:
        vals = list(out['folds'].values())
        out['average'] = {m: sum(v[m] for v in vals) / len(vals)
                          for m in ('minADE', 'minFDE')}
        print(f'{"average":<14} windows '
              f'{sum(v["num_windows"] for v in vals):>6}  agents '
              f'{sum(v["num_agents"] for v in vals):>6}  '
              f'minADE{k} {out["average"]["minADE"]:.3f}  '
              f'minFDE{k} {out["average"]["minFDE"]:.3f}', file=table)
    return out


#: The columns of ``evaluate --csv``.
EVALUATE_CSV_COLUMNS = ('fold', 'windows', 'agents', 'minADE', 'minFDE',
                        'k', 'unit', 'reduction', 'protocol')


def evaluation_csv(result: Dict) -> str:
    r"""The CSV text of an :func:`evaluate_folds` result: a header and one
    row per fold (:data:`EVALUATE_CSV_COLUMNS`) and, with several folds, an
    :obj:`average` row (the mean minADE and minFDE over the folds, the
    total windows and agents)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator='\n')
    writer.writerow(EVALUATE_CSV_COLUMNS)
    rows = [(fold, res['num_windows'], res['num_agents'], res['minADE'],
             res['minFDE'], res['k'], res['protocol']['unit'],
             res['protocol']['reduction'],
             res['protocol'].get('split', registry.LEAVE_ONE_OUT))
            for fold, res in result['folds'].items()]
    if 'average' in result and rows:
        rows.append(('average', sum(r[1] for r in rows),
                     sum(r[2] for r in rows), result['average']['minADE'],
                     result['average']['minFDE'], *rows[0][5:]))
    for row in rows:
        writer.writerow([format(v, '.10g') if isinstance(v, float) else v
                         for v in row])
    return buffer.getvalue()
