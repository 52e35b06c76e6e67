"""Action distributions over padded, variable-size action vectors.

Every robot in a batch has its own number of actuators ``n_act[b]``; actions are padded to a
common width ``A`` and a boolean ``mask`` (B, A) says which entries are real. Log-probabilities
and entropies are sums over the real actuators only, so a padded entry never changes a loss
or a gradient, whatever value it holds.

Two families:

- diagonal Gaussian (PPO): ``gaussian_log_prob``, ``gaussian_entropy``, ``gaussian_sample``;
  the env clips the sampled action to the control range, the log-prob is that of the
  unclipped sample (as in SB3 / cleanrl).
- tanh-squashed Gaussian (SAC): ``a = tanh(u)``, ``u ~ N(mean, std)``, with the change of
  variables ``log p(a) = log N(u) - sum log(1 - tanh(u)^2)`` computed in the stable form
  ``log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))`` (no epsilon fudge).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

LOG_2PI = math.log(2.0 * math.pi)
LOG_2 = math.log(2.0)


def action_mask(n_act: torch.Tensor, width: int) -> torch.Tensor:
    """(B, width) bool mask, True for the first ``n_act[b]`` entries of row ``b``.

    Raises ValueError if a robot has more actuators than ``width``."""
    if n_act.numel() and int(n_act.max()) > width:
        raise ValueError(
            f"a robot has {int(n_act.max())} actuators but the action width is {width}"
        )
    return torch.arange(width, device=n_act.device)[None, :] < n_act[:, None]


def masked_sum(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Sum of ``x`` (B, A) over the real entries of ``mask`` (B, A) -> (B,).

    Uses ``where`` rather than multiplication so that non-finite padding cannot leak in."""
    return torch.where(mask, x, torch.zeros((), dtype=x.dtype, device=x.device)).sum(-1)


def gaussian_log_prob(
    mean: torch.Tensor, log_std: torch.Tensor, actions: torch.Tensor, mask: torch.Tensor
) -> torch.Tensor:
    """log N(actions | mean, exp(log_std)) summed over real actuators.

    Args:
        mean, log_std, actions: (B, A) (log_std may broadcast).
        mask: (B, A) bool.
    Returns:
        (B,)
    """
    log_std = log_std.expand_as(mean)
    z = (actions - mean) * torch.exp(-log_std)
    lp = -0.5 * z * z - log_std - 0.5 * LOG_2PI
    return masked_sum(lp, mask)


def gaussian_entropy(log_std: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Entropy of the diagonal Gaussian summed over real actuators: (B,)."""
    ent = (0.5 + 0.5 * LOG_2PI + log_std).expand(mask.shape)
    return masked_sum(ent, mask)


def _draw(
    mean: torch.Tensor, log_std: torch.Tensor, generator: torch.Generator | None
) -> torch.Tensor:
    """``mean + exp(log_std) * noise`` with standard normal noise (B, A), padding included."""
    noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
    return mean + torch.exp(log_std.expand_as(mean)) * noise


def gaussian_sample(
    mean: torch.Tensor,
    log_std: torch.Tensor,
    mask: torch.Tensor,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """A sample (B, A) with padded entries exactly zero."""
    a = _draw(mean, log_std, generator)
    return torch.where(mask, a, torch.zeros((), dtype=a.dtype, device=a.device))


def log1m_tanh_sq(u: torch.Tensor) -> torch.Tensor:
    """log(1 - tanh(u)^2), stable for large |u|."""
    return 2.0 * (LOG_2 - u - F.softplus(-2.0 * u))


def tanh_gaussian_log_prob_from_pre(
    mean: torch.Tensor, log_std: torch.Tensor, u: torch.Tensor, mask: torch.Tensor
) -> torch.Tensor:
    """log-density of ``a = tanh(u)`` for the pre-squash sample ``u`` (B, A) -> (B,)."""
    log_std = log_std.expand_as(mean)
    z = (u - mean) * torch.exp(-log_std)
    lp = -0.5 * z * z - log_std - 0.5 * LOG_2PI - log1m_tanh_sq(u)
    return masked_sum(lp, mask)


def tanh_gaussian_rsample(
    mean: torch.Tensor,
    log_std: torch.Tensor,
    mask: torch.Tensor,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Reparameterised sample of the tanh-squashed Gaussian.

    Returns:
        action: (B, A) in (-1, 1), padded entries exactly zero.
        log_prob: (B,) summed over real actuators, with the tanh correction.
    """
    u = _draw(mean, log_std, generator)
    lp = tanh_gaussian_log_prob_from_pre(mean, log_std, u, mask)
    a = torch.where(mask, torch.tanh(u), torch.zeros((), dtype=u.dtype, device=u.device))
    return a, lp


def tanh_gaussian_log_prob(
    mean: torch.Tensor,
    log_std: torch.Tensor,
    actions: torch.Tensor,
    mask: torch.Tensor,
    eps: float = 1e-6,
) -> torch.Tensor:
    """log-density of given squashed actions (B, A) in (-1, 1) -> (B,).

    Inverts the squash with ``atanh``; actions are clamped to ``1 - eps`` in magnitude first."""
    a = torch.where(mask, actions, torch.zeros((), dtype=actions.dtype, device=actions.device))
    u = torch.atanh(a.clamp(-1.0 + eps, 1.0 - eps))
    return tanh_gaussian_log_prob_from_pre(mean, log_std, u, mask)
