"""Networks: CASNET (``casnet``) and the paper's baselines (``expert``, ``hcp_e``, ``hcp_i``).

Every network consumes a ``kinematics.cascade.CascadeObs`` and shares one interface:

- policy ``(obs, robot=None, num_actions=None) -> (mean (B, A), log_std (B, A))``, mean zero at
  padded actuators; ``represent(obs, robot=None)`` returns the learned representations;
- value ``(obs, robot=None) -> (B,)``;
- Q ``(obs, actions (B, A), robot=None) -> (B,)``.

``robot`` (B,) long indexes ``ObsSpec.robot_names``; CASNET and HCP-E ignore it.
Build networks by name with ``make_policy`` / ``make_value`` / ``make_q`` so that checkpoints can
rebuild them from JSON (``network_config`` / ``build_network``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import torch
import torch.nn as nn

from kinematics.cascade import CascadeObs

from .baselines import ARCHS as BASELINE_ARCHS
from .baselines import MlpPolicy, MlpQ, MlpValue, flat_observation, nearest_robot
from .casnet import (
    CascadeEncoder,
    CasnetPolicy,
    CasnetQ,
    CasnetValue,
    ObsSpec,
    actions_to_links,
    actuator_layout,
    links_to_actions,
    policy_forward,
    q_forward,
    run_packed,
    validate_obs,
)

ARCHS = ("casnet",) + BASELINE_ARCHS
ROLES = ("policy", "value", "q")


#: role -> (CASNET class, baseline class taking the architecture name).
_CLASSES = {
    "policy": (CasnetPolicy, MlpPolicy),
    "value": (CasnetValue, MlpValue),
    "q": (CasnetQ, MlpQ),
}


def _make(role: str, arch: str, spec: ObsSpec, kwargs: dict) -> nn.Module:
    if arch not in ARCHS:
        raise ValueError(f"unknown network architecture {arch!r}; choose from {ARCHS}")
    casnet, baseline = _CLASSES[role]
    return casnet(spec, **kwargs) if arch == "casnet" else baseline(spec, arch, **kwargs)


def make_policy(arch: str, spec: ObsSpec, **kwargs) -> nn.Module:
    """Actor network by architecture name; kwargs go to the class (see its docstring)."""
    return _make("policy", arch, spec, kwargs)


def make_value(arch: str, spec: ObsSpec, **kwargs) -> nn.Module:
    """Value network by architecture name; kwargs go to the class."""
    return _make("value", arch, spec, kwargs)


def make_q(arch: str, spec: ObsSpec, **kwargs) -> nn.Module:
    """Q network by architecture name; kwargs go to the class."""
    return _make("q", arch, spec, kwargs)


def network_config(net: nn.Module, role: str) -> dict:
    """JSON-able description from which ``build_network`` rebuilds ``net`` (weights aside)."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}")
    spec = net.spec
    names = getattr(net, "robot_names", None)
    if names is None and hasattr(net, "backbone"):
        names = net.backbone.robot_names
    if names is not None:
        spec = replace(spec, robot_names=tuple(names))
    return {"role": role, "arch": net.arch, "spec": spec.to_dict(), "kwargs": dict(net.config)}


def build_network(cfg: dict) -> nn.Module:
    try:
        role, arch, spec, kwargs = cfg["role"], cfg["arch"], cfg["spec"], cfg["kwargs"]
    except KeyError as exc:
        raise ValueError(f"network config lacks {exc}") from None
    spec = ObsSpec.from_dict(spec)
    if role not in _CLASSES:
        raise ValueError(f"network config has unknown role {role!r}")
    return _make(role, arch, spec, kwargs)


def _stackable(nets: Sequence[nn.Module], cls: type) -> bool:
    """Whether ``nets`` can run as one CASNET ensemble pass: all of ``cls``, one shape."""
    first = nets[0]
    return len(nets) > 1 and all(
        type(n) is cls and n.config == first.config and n.spec == first.spec
        and next(n.parameters()).dtype == next(first.parameters()).dtype
        for n in nets
    )


def _member(x, e: int):
    return x if isinstance(x, CascadeObs) else x[e]


def q_values(
    qs: Sequence[nn.Module],
    obs: CascadeObs | Sequence[CascadeObs],
    actions: torch.Tensor | Sequence[torch.Tensor],
    robot: torch.Tensor | None = None,
) -> torch.Tensor:
    """The values (E, B) of ``E`` Q networks: CASNET critics of one shape in one stacked pass
    (``casnet.q_forward``), others one call each.

    Args:
        qs: the critics.
        obs: one CascadeObs for all or one per critic (the same robots).
        actions: (B, A) for all, or (E, B, A) / a sequence of E (B, A).
        robot: (B,) robot ids (the baselines that need them).
    """
    per_member = not torch.is_tensor(actions) or actions.dim() == 3
    if _stackable(qs, CasnetQ):
        a = torch.stack(list(actions)) if per_member else actions[None]
        return q_forward(qs, obs, a)
    return torch.stack([
        q(_member(obs, e), actions[e] if per_member else actions, robot) for e, q in enumerate(qs)
    ])


def policy_means(
    policies: Sequence[nn.Module],
    obs: CascadeObs | Sequence[CascadeObs],
    robot: torch.Tensor | None = None,
    num_actions: int | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """mean (E, B, A) and log_std (E, B, A) of ``E`` policies: CASNET policies of one shape in
    one stacked pass (``casnet.policy_forward``), others one call each (``obs`` as in
    :func:`q_values`)."""
    if _stackable(policies, CasnetPolicy):
        mean, log_std, _ = policy_forward(policies, obs, num_actions)
        return mean, log_std
    outs = [p(_member(obs, e), robot, num_actions) for e, p in enumerate(policies)]
    return torch.stack([m for m, _ in outs]), torch.stack([s for _, s in outs])


__all__ = [
    "q_values",
    "policy_means",
    "ARCHS",
    "ObsSpec",
    "validate_obs",
    "actuator_layout",
    "links_to_actions",
    "actions_to_links",
    "run_packed",
    "CascadeEncoder",
    "CasnetPolicy",
    "CasnetValue",
    "CasnetQ",
    "MlpPolicy",
    "MlpValue",
    "MlpQ",
    "flat_observation",
    "nearest_robot",
    "make_policy",
    "make_value",
    "make_q",
    "network_config",
    "build_network",
]
