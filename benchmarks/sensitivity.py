r"""Sensitivity of MGTP (ML+SPT+MM, Dual-TT) to the number of parallel
paths C and serial steps J, at equal compute, on the ETH-UCY hotel fold.

Arms (``benchmarks/configs/sensitivity.json``): (C, J) in (1, 4), (2, 4),
(4, 1), (4, 2), (4, 4), and (4, 4) with the first-order update, the rest as
in ``benchmarks/ablation.py`` (the
same budget of training CPU seconds on one thread, source-validation model
selection, K=20 per-agent minimum in meters, 8 observed + 12 predicted steps
at 0.4 s). These arms were not used to choose any setting of the ablation.

Each arm is an :mod:`eth_ucy` benchmark named ``sensitivity_<arm>``; the
comparison goes to ``benchmarks/results/sensitivity.{json,md}``.

    python -m benchmarks.sensitivity --jobs 2
"""
from benchmarks.ablation import run_benchmark


def label(arm: str) -> str:
    c, j, *rest = arm[1:].replace('_j', '_', 1).split('_', 2)
    return f'C={c}, J={j}' + (', first order' if rest else '')


if __name__ == '__main__':
    run_benchmark(__doc__, 'sensitivity', 'Sensitivity of MGTP to C and J at '
                  'equal training CPU time, ETH-UCY hotel fold', label)
