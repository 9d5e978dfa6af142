r"""Complete predictors: baselines and learned models."""
from metatra_pyg.models.baselines import CVMS, ConstantVelocity
from metatra_pyg.models.prediction import Prediction
from metatra_pyg.models.metatra import MetaTra
from metatra_pyg.models.lstm_cvae import LSTMCVAE

__all__ = ['ConstantVelocity', 'CVMS', 'Prediction', 'MetaTra', 'LSTMCVAE']
