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

from dataclasses import replace

import torch.nn as nn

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


__all__ = [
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
