r"""The training losses of the latent models, one home each: the KL
divergence of diagonal Gaussians (:func:`gaussian_kl`), the trajectory
error (:func:`trajectory_error`), the CVAE objective (:func:`cvae_loss`)
and the best-of-K ("variety") error of Social-GAN
(:func:`displacement_errors`, :func:`best_of_k`, :func:`best_of_k_loss`),
which MetaTra's ERM loss and MetaMix's meta-test loss share."""
import torch
from torch import Tensor


def gaussian_kl(mu_q: Tensor, logvar_q: Tensor, mu_p: Tensor,
                logvar_p: Tensor) -> Tensor:
    r"""The closed-form :math:`KL(\mathcal{N}(\mu_q, \sigma_q^2) \,\|\,
    \mathcal{N}(\mu_p, \sigma_p^2))` of diagonal Gaussians,

    .. math::
        \frac{1}{2} \sum_{j=1}^{d} \left( \log\sigma_{p,j}^2 -
        \log\sigma_{q,j}^2 + \frac{\sigma_{q,j}^2 + (\mu_{q,j} -
        \mu_{p,j})^2}{\sigma_{p,j}^2} - 1 \right).

    Args:
        mu_q (Tensor): Means of :math:`q`, shape :obj:`[*, d]`.
        logvar_q (Tensor): Log-variances of :math:`q`, shape :obj:`[*, d]`.
        mu_p (Tensor): Means of :math:`p`, shape :obj:`[*, d]`.
        logvar_p (Tensor): Log-variances of :math:`p`, shape :obj:`[*, d]`.

    Returns:
        Tensor: The divergence per distribution, shape :obj:`[*]`.
    """
    ratio = (torch.exp(logvar_q) + (mu_q - mu_p)**2) * torch.exp(-logvar_p)
    return 0.5 * (logvar_p - logvar_q + ratio - 1.0).sum(dim=-1)


def trajectory_error(pred: Tensor, target: Tensor) -> Tensor:
    r"""The mean L2 distance per step, averaged over steps, agents and
    samples.

    Args:
        pred (Tensor): Predicted positions, shape :obj:`[K, N, T, 2]` or
            :obj:`[N, T, 2]`.
        target (Tensor): True positions, shape :obj:`[N, T, 2]` (shared by
            all :obj:`K` samples).

    Returns:
        Tensor: A scalar. Its gradient at an exactly zero error is the zero
        subgradient; its second derivative is undefined there.
    """
    if target.dim() != 3 or pred.shape[-3:] != target.shape:
        raise ValueError(f'predictions of shape {list(pred.shape)} do not '
                         f'match targets of shape {list(target.shape)}')
    if target.size(0) == 0:
        raise ValueError('cannot average an error over zero agents')
    return torch.linalg.vector_norm(pred - target, dim=-1).mean()


def cvae_loss(future_pred: Tensor, future: Tensor, past_pred: Tensor,
              past: Tensor, kl: Tensor, zeta: float = 1.0,
              eta: float = 1.0) -> Tensor:
    r"""The Dual-TT objective
    :math:`L = \|\hat{Y} - Y\| + \zeta \cdot KL(q(Z|X,Y) \,\|\, p(Z|X)) +
    \eta \cdot \|\hat{X} - X\|`.

    Both norms are :func:`trajectory_error` (mean L2 per step, averaged over
    agents and samples); the KL term is averaged over agents.

    Args:
        future_pred (Tensor): :math:`\hat{Y}`, shape :obj:`[K, N, T_pred, 2]`
            or :obj:`[N, T_pred, 2]`.
        future (Tensor): :math:`Y`, shape :obj:`[N, T_pred, 2]`.
        past_pred (Tensor): :math:`\hat{X}`, shape :obj:`[K, N, T_obs, 2]` or
            :obj:`[N, T_obs, 2]`.
        past (Tensor): :math:`X`, shape :obj:`[N, T_obs, 2]`.
        kl (Tensor): Divergence per agent, shape :obj:`[N]`
            (:meth:`LatentStats.kl`).
        zeta (float, optional): KL weight :math:`\zeta`. (default: :obj:`1.0`)
        eta (float, optional): Reconstruction weight :math:`\eta`.
            (default: :obj:`1.0`)

    Returns:
        Tensor: A scalar.
    """
    if kl.shape != future.shape[:1]:
        raise ValueError(f'kl must have shape [{future.size(0)}] (one value '
                         f'per agent, got {list(kl.shape)})')
    return (trajectory_error(future_pred, future) + zeta * kl.mean() +
            eta * trajectory_error(past_pred, past))


def displacement_errors(future: Tensor, target: Tensor) -> Tensor:
    r"""The mean L2 distance per step of every agent's future.

    Args:
        future (Tensor): Futures :obj:`[*, N, T, 2]` (e.g. :obj:`K` samples
            first).
        target (Tensor): True futures :obj:`[N, T, 2]`.

    Returns:
        Tensor: The errors, shape :obj:`[*, N]`.
    """
    return (future - target).norm(dim=-1).mean(-1)


def best_of_k(future: Tensor, target: Tensor) -> Tensor:
    r"""The index of every agent's best of :obj:`K` futures
    :obj:`[K, N, T, 2]` (least :func:`displacement_errors`), shape
    :obj:`[N]`."""
    return displacement_errors(future, target).argmin(0)


def best_of_k_loss(future: Tensor, target: Tensor) -> Tensor:
    r"""The best-of-:obj:`K` ("variety") loss: the mean over agents of the
    smallest :func:`displacement_errors` among :obj:`K` futures
    :obj:`[K, N, T, 2]`; a scalar."""
    return displacement_errors(future, target).min(0).values.mean()
