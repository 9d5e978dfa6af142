r"""MGTP meta-learning: tasks, serial and parallel updates, MetaMix and the
multi-process parallel paths (Sec. 3.3 of the paper)."""
from metatra_pyg.meta.tasks import DomainTaskSampler, MetaTask, task_seed
from metatra_pyg.meta.metamix import (MIX_MODES, metamix_loss, mix_latents,
                                      pooled_posterior)
from metatra_pyg.meta.mgtp import (LatentModel, MetaLearnable, MetaOptimizer,
                                   MGTPConfig, PathGroup, adam_step,
                                   functional_loss, meta_gradient, run_path,
                                   serial_update, spt_step, train_mgtp)

__all__ = [
    'DomainTaskSampler', 'MetaTask', 'task_seed', 'MIX_MODES',
    'metamix_loss', 'mix_latents', 'pooled_posterior', 'LatentModel',
    'MetaLearnable', 'MetaOptimizer', 'MGTPConfig', 'PathGroup', 'adam_step',
    'functional_loss', 'meta_gradient', 'run_path', 'serial_update',
    'spt_step', 'train_mgtp'
]
