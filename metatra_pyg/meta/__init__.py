r"""MGTP meta-learning: tasks, serial and parallel updates, MetaMix and the
multi-process parallel paths (Sec. 3.3 of the paper)."""
from metatra_pyg.meta.tasks import (DOMAIN_GROUP_PRESETS, TASK_SAMPLING,
                                    DomainTaskSampler, MetaTask,
                                    resolve_domain_groups, task_seed)
from metatra_pyg.meta.metamix import (MIX_MODES, metamix_loss, mix_latents,
                                      pooled_posterior, variety_loss)
from metatra_pyg.meta.feature_mix import (feature_metamix_loss, mix_features,
                                          pooled_features)
from metatra_pyg.meta.protocols import (FeatureMixModel, LatentModel,
                                        MetaLearnable, metamix_space,
                                        require_metamix_space)
from metatra_pyg.meta.config import (MGTPConfig, learning_rates,
                                     outer_step_limit, scenes_drawn)
from metatra_pyg.meta.gradient import (adam_step, functional_loss,
                                       lookahead_step, meta_gradient,
                                       run_path, serial_update)
from metatra_pyg.meta.optimizer import MetaOptimizer
from metatra_pyg.meta.mgtp import spt_step, train_mgtp
from metatra_pyg.engine.work_groups import PathGroup

__all__ = [
    'DOMAIN_GROUP_PRESETS', 'TASK_SAMPLING', 'DomainTaskSampler', 'MetaTask',
    'resolve_domain_groups', 'task_seed', 'MIX_MODES', 'metamix_loss',
    'mix_latents', 'pooled_posterior', 'variety_loss', 'feature_metamix_loss',
    'mix_features', 'pooled_features', 'FeatureMixModel', 'LatentModel',
    'MetaLearnable', 'metamix_space', 'require_metamix_space',
    'MetaOptimizer', 'MGTPConfig', 'PathGroup', 'adam_step',
    'functional_loss', 'learning_rates', 'lookahead_step', 'meta_gradient',
    'outer_step_limit', 'run_path',
    'scenes_drawn', 'serial_update', 'spt_step', 'train_mgtp'
]
