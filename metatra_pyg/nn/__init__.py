r"""Layers: temporal mining, relation attention, Dual-TT, CVAE, decoders."""
from metatra_pyg.nn.temporal_mining import (TemporalEncoderLayer,
                                            TemporalMining,
                                            sinusoidal_encoding)
from metatra_pyg.nn.relation_attention import RelationAttention
from metatra_pyg.nn.dual_tt import DualTT
from metatra_pyg.nn.losses import (best_of_k, best_of_k_loss, cvae_loss,
                                   displacement_errors, gaussian_kl,
                                   trajectory_error)
from metatra_pyg.nn.cvae import CVAE, LatentStats, reparameterize
from metatra_pyg.nn.residual_decoder import (DecodedTrajectory,
                                             ResidualDecoder, ResidualStage)
from metatra_pyg.nn.mode_decoder import (ModeDecoder, ModeOutput, best_mode,
                                         mode_loss, ranked_modes)
from metatra_pyg.nn.flow_decoder import FlowDecoder, flow_loss

__all__ = [
    'sinusoidal_encoding', 'TemporalEncoderLayer', 'TemporalMining',
    'RelationAttention', 'DualTT', 'CVAE', 'LatentStats', 'cvae_loss',
    'gaussian_kl', 'reparameterize', 'trajectory_error',
    'displacement_errors', 'best_of_k', 'best_of_k_loss', 'DecodedTrajectory',
    'ResidualDecoder', 'ResidualStage', 'ModeDecoder', 'ModeOutput',
    'best_mode', 'mode_loss', 'ranked_modes', 'FlowDecoder', 'flow_loss'
]
