r"""Complete predictors: baselines and learned models."""
from metatra_pyg.models.baselines import CVMS, ConstantVelocity

__all__ = ['ConstantVelocity', 'CVMS']
