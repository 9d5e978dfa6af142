r"""The benchmarks of the project (see ``benchmarks/README.md``), run from
the repository root as modules, e.g. ``python -m benchmarks.ablation``.
They write JSON + markdown to ``benchmarks/results/`` and the selected
checkpoints to ``benchmarks/checkpoints/``; ``python -m
benchmarks.reproduce`` re-scores the committed checkpoints."""
