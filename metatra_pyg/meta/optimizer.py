r"""The optimizer state MGTP carries from one outer step to the next
(:class:`MetaOptimizer`)."""
from typing import Any, Dict, Optional

import torch
from torch import Tensor

from metatra_pyg.meta.config import MGTPConfig


class MetaOptimizer:
    r"""The optimizer state MGTP carries from one outer step to the next:
    the outer optimizer of the pseudo-gradient (SGD for
    :obj:`outer_optimizer="plain"`, Adam for :obj:`"adam"`, learning rate
    :math:`\kappa`) and, with :obj:`serial_optimizer="adam"`, the serial
    Adam moments that every path starts from.

    Args:
        model (torch.nn.Module): The model holding :math:`\theta`.
        config (MGTPConfig): Options.
    """
    def __init__(self, model: torch.nn.Module, config: MGTPConfig) -> None:
        cls = (torch.optim.Adam if config.outer_optimizer == 'adam'
               else torch.optim.SGD)
        self.outer = cls(model.parameters(), lr=config.outer_lr)
        self.moments: Optional[Dict[str, Tensor]] = None
        if config.serial_optimizer == 'adam':
            self.moments = {f'{kind}.{n}': torch.zeros_like(p)
                            for n, p in model.named_parameters()
                            for kind in ('exp_avg', 'exp_avg_sq')}
        self.adam_steps = 0

    def step(self, model: torch.nn.Module, mean: Dict[str, Tensor],
             serial_steps: int, outer_lr: Optional[float] = None) -> None:
        r"""Moves :math:`\theta` towards the mean path end point
        :obj:`mean` (keyed like :meth:`named_parameters`) and adopts the
        mean moments (the :obj:`"exp_avg*"` entries of :obj:`mean`);
        :obj:`outer_lr`, if given, replaces the outer learning rate
        first."""
        if outer_lr is not None:
            for group in self.outer.param_groups:
                group['lr'] = outer_lr
        self.outer.zero_grad()
        with torch.no_grad():
            for name, p in model.named_parameters():
                p.grad = p - mean[name]  # the pseudo-gradient
        self.outer.step()
        if self.moments is not None:
            self.moments = {k: mean[k] for k in self.moments}
            self.adam_steps += serial_steps

    def state_dict(self) -> Dict[str, Any]:
        return {'outer': self.outer.state_dict(), 'moments': self.moments,
                'adam_steps': self.adam_steps}

    def load_state_dict(self, state: Dict[str, Any]) -> None:
        self.outer.load_state_dict(state['outer'])
        self.moments, self.adam_steps = state['moments'], state['adam_steps']
