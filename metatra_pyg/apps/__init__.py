r"""The application layer: run configs and :func:`train_fold`
(:mod:`~metatra_pyg.apps.experiment`), predictions on user tracks
(:mod:`~metatra_pyg.apps.predict`), pretrained models by name
(:mod:`~metatra_pyg.apps.pretrained`), scoring of folds
(:mod:`~metatra_pyg.apps.scoring`), the demo and the :obj:`torchrun` entry
point (:mod:`~metatra_pyg.apps.distributed`). Its modules are imported one
by one."""
