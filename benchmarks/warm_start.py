r"""Does MGTP help once the model is trained? Continuing the ablation's ERM
runs for a second, equal budget with ERM, ML or ML+SPT+MM (Dual-TT, ETH-UCY
leave-one-scene-out).

Every arm (``benchmarks/configs/warm_start.json``) starts each (fold, seed)
from the committed checkpoint of ``benchmarks/ablation.py``'s ``erm`` arm
(selected on source validation after its budget), trains for another
budget of training CPU seconds on one thread (fresh optimizer state) and is
scored like the ablation (source-validation selection, K=20, per-agent
minimum, meters, 8 observed + 12 predicted steps at 0.4 s). Every arm thus
costs two budgets in all; the second half is what differs.

Each arm is an :mod:`eth_ucy` benchmark named ``warm_start_<arm>``; the
comparison goes to ``benchmarks/results/warm_start.{json,md}``. Run the
ablation first.

    python -m benchmarks.warm_start --jobs 2
"""
from benchmarks.ablation import run_benchmark


def label(arm: str) -> str:
    return {'erm': 'ERM then ERM', 'ml': 'ERM then ML',
            'ml_spt_mm': 'ERM then ML+SPT+MM'}[arm]


if __name__ == '__main__':
    run_benchmark(__doc__, 'warm_start', 'MGTP after ERM at equal training '
                  'CPU time, ETH-UCY leave-one-scene-out', label)
