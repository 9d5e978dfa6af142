r"""The engine layer: the ERM training loop and its budgets
(:mod:`~metatra_pyg.engine.train`), checkpoints
(:mod:`~metatra_pyg.engine.checkpoint`), the training log and the work
groups of parallel runs. Its modules are imported one by one."""
