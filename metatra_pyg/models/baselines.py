r"""Constant-velocity baselines.

Both follow the predictor protocol of the library: ``sample(batch, k)``
returns, per node type, ``[K, N, T_pred, 2]`` positions relative to the scene
origin (the frame of ``batch[nt].y``).
"""
import math
from typing import Dict, Optional

import torch
from torch import Tensor
from torch_geometric.data import HeteroData


class ConstantVelocity(torch.nn.Module):
    r"""Extrapolates the last observed displacement (deterministic; every one
    of the K samples is the same trajectory).

    Args:
        pred_len (int): Steps to predict.
    """
    def __init__(self, pred_len: int) -> None:
        super().__init__()
        if isinstance(pred_len, bool) or not isinstance(
                pred_len, int) or pred_len < 1:
            raise ValueError(f'pred_len must be an integer >= 1 (got '
                             f'{pred_len!r})')
        self.pred_len = pred_len

    def extrapolate(self, x: Tensor, velocity: Tensor) -> Tensor:
        r"""Positions :obj:`[..., N, T_pred, 2]` from the last observed
        position of :obj:`x [N, T_obs, F]` moving by :obj:`velocity
        [..., N, 2]` per step."""
        steps = torch.arange(1, self.pred_len + 1, dtype=x.dtype,
                             device=x.device).view(-1, 1)
        return x[:, -1, None, :2] + velocity.unsqueeze(-2) * steps

    def sample(self, batch: HeteroData, k: int = 1,
               generator: Optional[torch.Generator] = None
               ) -> Dict[str, Tensor]:
        r"""Returns :obj:`{nt: [k, N, T_pred, 2]}`."""
        out = {}
        for nt in batch.node_types:
            x = batch[nt].x
            pred = self.extrapolate(x, x[:, -1, 2:4])
            out[nt] = pred.unsqueeze(0).expand(k, -1, -1, -1)
        return out

    def __repr__(self) -> str:
        return f'{self.__class__.__name__}(pred_len={self.pred_len})'


class CVMS(ConstantVelocity):
    r"""Constant velocity with sampled heading (CVM-S, Schoeller et al.,
    "What the Constant Velocity Model Can Teach Us About Pedestrian Motion
    Prediction", RA-L 2020): each sample rotates the last observed
    displacement by an angle drawn from :math:`\mathcal{N}(0, \sigma^2)`.

    Args:
        pred_len (int): Steps to predict.
        sigma_degrees (float): Standard deviation of the heading noise.
    """
    def __init__(self, pred_len: int, sigma_degrees: float = 25.0) -> None:
        super().__init__(pred_len)
        if not (isinstance(sigma_degrees, (int, float))
                and 0 <= sigma_degrees < float('inf')):
            raise ValueError(f'sigma_degrees must be a finite number >= 0 '
                             f'(got {sigma_degrees!r})')
        self.sigma_degrees = sigma_degrees

    def sample(self, batch: HeteroData, k: int = 20,
               generator: Optional[torch.Generator] = None
               ) -> Dict[str, Tensor]:
        out = {}
        for nt in batch.node_types:
            x = batch[nt].x
            vel = x[:, -1, 2:4]
            angle = torch.randn(k, x.size(0), generator=generator,
                                dtype=x.dtype) * math.radians(
                                    self.sigma_degrees)
            cos, sin = angle.cos(), angle.sin()
            rotated = torch.stack([cos * vel[:, 0] - sin * vel[:, 1],
                                   sin * vel[:, 0] + cos * vel[:, 1]], -1)
            out[nt] = self.extrapolate(x, rotated)
        return out

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}(pred_len={self.pred_len}, '
                f'sigma_degrees={self.sigma_degrees})')
