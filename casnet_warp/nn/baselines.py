"""Baselines of the paper: Expert, HCP-E and HCP-I (Chen et al. 2018, hardware conditioned
policies). All are MLPs over a *flat* observation: the per-link features in actuator order
(``Robot.links`` order), zero-padded to the family's ``max_actuators``, then the limb features
zero-padded to ``max_limbs``, then the external observation. Because the width is fixed when the
network is built, these baselines cannot act for a robot with more actuators (or limbs) than that:
they raise a ValueError saying so (CASNET has no such limit).

- Expert (``arch="expert"``): one independent MLP per robot (selected by the robot id of each
  sample), each with its own log-std per actuator. Training all experts in one batch is the same
  as training each alone (no parameter is shared) apart from sharing hyperparameters.
- HCP-E (``arch="hcp_e"``): one MLP over [flat observation, actuator presence mask]: the explicit
  hardware vector is the per-link features (which include the hardware ones, e.g. link length)
  zero-padded to ``max_actuators`` plus the mask saying which actuators exist.
- HCP-I (``arch="hcp_i"``): one MLP over [state, learned robot embedding]. ``state_features``
  selects the link-feature columns that are state (e.g. joint position and velocity, leaving the
  link length out so the hardware is implicit); default: all columns.

  Test robots (zero-shot): a robot never trained has no learned embedding. We give it the
  embedding of its nearest training robot in DOV space (``HcpImplicit.add_robots(names,
  like=...)``; ``nearest_robot`` turns a DOV distance matrix into those choices). No test-time
  optimisation is done, so HCP-I stays zero-shot like CASNET; the alternative (optimise the
  embedding on the test robot with the policy frozen, as Chen et al. do for fine-tuning) needs
  environment interaction on the test robot.

Interface (same as CASNET): policy ``(obs, robot) -> (mean (B, A), log_std (B, A))``, value
``(obs, robot) -> (B,)``, Q ``(obs, actions (B, A), robot) -> (B,)``; ``robot`` (B,) long holds
indices into the network's ``robot_names`` and is required by Expert and HCP-I.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn as nn

from kinematics.cascade import CascadeObs

from .casnet import (
    ObsSpec,
    _gather_layout,
    apply_mlp,
    links_to_actions,
    mlp,
    obs_as,
    validate_obs,
)

ARCHS = ("expert", "hcp_e", "hcp_i")


def flat_observation(
    obs: CascadeObs,
    spec: ObsSpec,
    link_features: Sequence[int] | None = None,
    presence: bool = False,
) -> torch.Tensor:
    """Flatten a CascadeObs for an MLP: (B, A*F' [+ A] + L*F_limb + F_ext).

    Args:
        obs: the batch.
        spec: fixes A = ``max_actuators`` and L = ``max_limbs``.
        link_features: columns of the link features to keep (default all).
        presence: append the (B, A) actuator presence mask (explicit DOF).
    """
    validate_obs(obs, spec)
    B, L, K, F = obs.link.shape
    A = spec.max_actuators
    if B and int(obs.n_actuators().max()) > A:
        raise ValueError(
            f"a robot in the batch has {int(obs.n_actuators().max())} actuators, but this "
            f"zero-padded MLP baseline was built for at most {A} (it cannot grow; CASNET can)"
        )
    if L > spec.max_limbs:
        raise ValueError(
            f"the batch has {L} limb slots, but this MLP baseline was built for {spec.max_limbs}"
        )
    link = obs.link if link_features is None else obs.link[..., list(link_features)]
    per_act = links_to_actions(link, obs.n_links, A)  # (B, A, F'), reads real links only
    parts = [per_act.reshape(B, -1)]
    if presence:
        n = obs.n_actuators()
        parts.append((torch.arange(A, device=n.device)[None] < n[:, None]).to(link.dtype))
    if spec.limb_dim:
        limb_real = torch.arange(L, device=obs.n_limbs.device)[None] < obs.n_limbs[:, None]
        limb = torch.where(limb_real[..., None], obs.limb, obs.limb.new_zeros(()))
        if L < spec.max_limbs:
            limb = torch.cat([limb, limb.new_zeros(B, spec.max_limbs - L, spec.limb_dim)], 1)
        parts.append(limb.reshape(B, -1).to(link.dtype))
    parts.append(obs.external.to(link.dtype))
    return torch.cat(parts, dim=-1)


def _grouped_experts(nets: nn.ModuleList, x: torch.Tensor, robot: torch.Tensor) -> torch.Tensor:
    """Each sample through its robot's MLP, the robots present in the batch as one ensemble:
    samples grouped by robot into (R, M, D) (M = the largest group; short groups padded with
    zero rows that no output reads), one batched product per layer, outputs back in sample
    order (B, out). Robots absent from the batch get no gradient, as with one call each."""
    B = x.shape[0]
    present = torch.unique(robot)  # sorted
    R = int(present.numel())
    slot_of = torch.full((len(nets),), -1, dtype=torch.long, device=robot.device)
    slot_of[present] = torch.arange(R, device=robot.device)
    group = slot_of[robot]  # (B,) ensemble member of each sample
    counts = torch.bincount(group, minlength=R)
    M = int(counts.max())
    order = torch.argsort(group, stable=True)
    start = torch.cumsum(counts, 0) - counts
    rank = torch.arange(B, device=x.device) - start[group[order]]
    pos = torch.empty_like(order)
    pos[order] = group[order] * M + rank  # row of each sample in the (R * M) layout
    xg = x.new_zeros(R * M, x.shape[1]).index_copy(0, pos, x).view(R, M, -1)
    members = [nets[int(r)] for r in present.tolist()]
    out = apply_mlp(members, xg)
    return out.reshape(R * M, -1).index_select(0, pos)


def nearest_robot(distances: torch.Tensor, train_names: Sequence[str]) -> list[str]:
    """For each new robot (row of ``distances`` (n_new, n_train), e.g. DOV distances), the name
    of the nearest training robot."""
    if distances.dim() != 2 or distances.shape[1] != len(train_names):
        raise ValueError(
            f"distances must be (n_new, {len(train_names)}), got {tuple(distances.shape)}"
        )
    return [train_names[int(i)] for i in distances.argmin(dim=1)]


class FlatBackbone(nn.Module):
    """The MLP core shared by the baseline policy, value and Q networks.

    Args:
        spec: observation spec (``robot_names`` required for expert / hcp_i).
        arch: "expert", "hcp_e" or "hcp_i".
        out_dim: output width.
        extra_dim: width of an extra input appended to the flat observation (Q: actions).
        hidden, activation, out_gain: the MLP.
        embedding_dim: HCP-I embedding size.
        state_features: HCP-I state columns of the link features (default all).
    """

    #: Experts: run the present robots' MLPs as one batched ensemble (``_grouped_experts``);
    #: False: one call per robot, the path before (same function, other rounding).
    grouped = True

    def __init__(
        self,
        spec: ObsSpec,
        arch: str,
        out_dim: int,
        extra_dim: int = 0,
        hidden: Sequence[int] = (64, 64),
        activation: str = "tanh",
        out_gain: float = 1.0,
        embedding_dim: int = 16,
        state_features: Sequence[int] | None = None,
    ):
        super().__init__()
        if arch not in ARCHS:
            raise ValueError(f"unknown baseline {arch!r}; choose from {ARCHS}")
        if arch in ("expert", "hcp_i") and not spec.robot_names:
            raise ValueError(f"{arch} needs the robot names (ObsSpec.robot_names) to index robots")
        self.spec = spec
        self.arch = arch
        self.robot_names: list[str] = list(spec.robot_names)
        self.link_features = (
            None if arch != "hcp_i" or state_features is None else list(state_features)
        )
        nf = spec.link_dim if self.link_features is None else len(self.link_features)
        in_dim = spec.max_actuators * nf + spec.max_limbs * spec.limb_dim + spec.ext_dim + extra_dim
        if arch == "hcp_e":
            in_dim += spec.max_actuators
        if arch == "hcp_i":
            self.embedding = nn.Embedding(len(self.robot_names), embedding_dim)
            nn.init.normal_(self.embedding.weight, std=0.1)
            in_dim += embedding_dim
        if arch == "expert":
            self.nets = nn.ModuleList(
                [mlp(in_dim, hidden, out_dim, activation, out_gain) for _ in self.robot_names]
            )
        else:
            self.net = mlp(in_dim, hidden, out_dim, activation, out_gain)
        self.out_dim = out_dim

    def check_robot(self, robot: torch.Tensor | None, B: int) -> torch.Tensor:
        if robot is None:
            raise ValueError(f"the {self.arch} baseline needs the robot id of every sample")
        robot = torch.as_tensor(robot, dtype=torch.long)
        if robot.shape != (B,):
            raise ValueError(f"robot ids must be ({B},), got {tuple(robot.shape)}")
        if B and (int(robot.min()) < 0 or int(robot.max()) >= len(self.robot_names)):
            raise ValueError(
                f"robot id {int(robot.max())} unknown; this network knows {len(self.robot_names)} "
                f"robots {self.robot_names}"
            )
        return robot

    def forward(
        self, obs: CascadeObs, robot: torch.Tensor | None = None, extra: torch.Tensor | None = None
    ) -> torch.Tensor:
        obs = obs_as(obs, next(self.parameters()).dtype)
        x = flat_observation(obs, self.spec, self.link_features, presence=self.arch == "hcp_e")
        B = x.shape[0]
        if extra is not None:
            x = torch.cat([x, extra.to(x.dtype)], dim=-1)
        if self.arch == "hcp_e":
            return self.net(x)
        robot = self.check_robot(robot, B).to(x.device)
        if self.arch == "hcp_i":
            return self.net(torch.cat([x, self.embedding(robot)], dim=-1))
        if len(self.nets) == 1:  # one Expert: every id is 0 (checked)
            return self.nets[0](x)
        if self.grouped:
            return _grouped_experts(self.nets, x, robot)
        out = x.new_zeros(B, self.out_dim)
        for r in torch.unique(robot).tolist():
            idx = (robot == r).nonzero().squeeze(-1)
            out = out.index_copy(0, idx, self.nets[r](x.index_select(0, idx)))
        return out

    def add_robots(self, names: Sequence[str], like: Sequence[str]) -> None:
        """HCP-I only: register robots ``names``, each starting from the embedding of the
        training robot named in ``like`` (e.g. its nearest by DOV distance)."""
        if self.arch != "hcp_i":
            raise ValueError("add_robots applies to HCP-I (learned robot embeddings) only")
        if len(names) != len(like):
            raise ValueError(f"{len(names)} new robots but {len(like)} sources in `like`")
        rows = []
        for n, src in zip(names, like, strict=True):
            if n in self.robot_names:
                raise ValueError(f"robot {n!r} is already known")
            if src not in self.robot_names:
                raise ValueError(f"source robot {src!r} unknown; known: {self.robot_names}")
            rows.append(self.embedding.weight.data[self.robot_names.index(src)])
        old = self.embedding.weight.data
        emb = nn.Embedding(old.shape[0] + len(rows), old.shape[1]).to(old.device, old.dtype)
        emb.weight.data.copy_(torch.cat([old, torch.stack(rows)]) if rows else old)
        self.embedding = emb
        self.robot_names += list(names)


def _flat_config(
    hidden: Sequence[int],
    activation: str,
    embedding_dim: int,
    state_features: Sequence[int] | None,
    **head: float,
) -> dict:
    """A baseline network's saved constructor arguments (``head``: the policy's own, which
    stand between the activation and the embedding size)."""
    return dict(
        hidden=list(hidden),
        activation=activation,
        **head,
        embedding_dim=embedding_dim,
        state_features=None if state_features is None else list(state_features),
    )


def _zero_padding(values: torch.Tensor, obs: CascadeObs, num_actions: int) -> torch.Tensor:
    """(B, A) values with the entries past each robot's actuator count set to zero."""
    if _every_actuator_real(obs, num_actions):
        return values
    n = obs.n_actuators()
    mask = torch.arange(num_actions, device=n.device)[None] < n[:, None]
    return torch.where(mask, values, torch.zeros((), dtype=values.dtype, device=values.device))


def _every_actuator_real(obs: CascadeObs, num_actions: int) -> bool:
    """Whether every sample has ``num_actions`` actuators (no padding; cached on the CPU)."""
    if obs.n_links.device.type != "cpu" or obs.batch_size == 0:
        return False
    return _gather_layout(obs.n_links, obs.link.shape[2], num_actions)[1]


class MlpPolicy(nn.Module):
    """Baseline actor: mean (B, A) masked to real actuators, log-std per actuator index
    (per robot and index for Expert), broadcast to (B, A)."""

    def __init__(
        self,
        spec: ObsSpec,
        arch: str,
        hidden: Sequence[int] = (64, 64),
        activation: str = "tanh",
        log_std_init: float = 0.0,
        mean_gain: float = 0.01,
        embedding_dim: int = 16,
        state_features: Sequence[int] | None = None,
    ):
        super().__init__()
        self.arch = arch
        self.spec = spec
        self.config = _flat_config(
            hidden, activation, embedding_dim, state_features,
            log_std_init=log_std_init, mean_gain=mean_gain,
        )
        self.backbone = FlatBackbone(
            spec,
            arch,
            spec.max_actuators,
            0,
            hidden,
            activation,
            mean_gain,
            embedding_dim,
            state_features,
        )
        rows = len(spec.robot_names) if arch == "expert" else 1
        self.log_std = nn.Parameter(torch.full((rows, spec.max_actuators), float(log_std_init)))

    @property
    def robot_names(self) -> list[str]:
        return self.backbone.robot_names

    def add_robots(self, names: Sequence[str], like: Sequence[str]) -> None:
        self.backbone.add_robots(names, like)

    def represent(
        self, obs: CascadeObs, robot: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """For analysis: the flat input and, for HCP-I, the robot embedding."""
        out = {
            "flat": flat_observation(
                obs, self.spec, self.backbone.link_features, presence=self.arch == "hcp_e"
            )
        }
        if self.arch == "hcp_i":
            r = self.backbone.check_robot(robot, obs.batch_size)
            out["robot"] = self.backbone.embedding(r)
        return out

    def forward(
        self,
        obs: CascadeObs,
        robot: torch.Tensor | None = None,
        num_actions: int | None = None,
        return_repr: bool = False,
    ):
        A = self.spec.max_actuators
        if num_actions is not None and int(num_actions) != A:
            raise ValueError(f"this {self.arch} baseline outputs {A} actions, not {num_actions}")
        mean = _zero_padding(self.backbone(obs, robot), obs, A)
        if self.arch == "expert":
            log_std = self.log_std[self.backbone.check_robot(robot, obs.batch_size)]
        else:
            log_std = self.log_std.expand(obs.batch_size, A)
        if return_repr:
            return mean, log_std, self.represent(obs, robot)
        return mean, log_std


class _FlatCritic(nn.Module):
    """Shared constructor of the baseline critics: a ``FlatBackbone`` with one output, fed
    the padded actions too when ``takes_actions``."""

    default_activation = "tanh"
    takes_actions = False

    def __init__(
        self,
        spec: ObsSpec,
        arch: str,
        hidden: Sequence[int] = (64, 64),
        activation: str | None = None,
        embedding_dim: int = 16,
        state_features: Sequence[int] | None = None,
    ):
        super().__init__()
        activation = self.default_activation if activation is None else activation
        self.arch = arch
        self.spec = spec
        self.config = _flat_config(hidden, activation, embedding_dim, state_features)
        extra_dim = spec.max_actuators if self.takes_actions else 0
        self.backbone = FlatBackbone(
            spec, arch, 1, extra_dim, hidden, activation, 1.0, embedding_dim, state_features
        )


class MlpValue(_FlatCritic):
    """Baseline state value (B,) (activation ``tanh`` unless given)."""

    default_activation = "tanh"

    def forward(self, obs: CascadeObs, robot: torch.Tensor | None = None) -> torch.Tensor:
        return self.backbone(obs, robot).squeeze(-1)


class MlpQ(_FlatCritic):
    """Baseline action value (B,) over [flat observation, padded actions (zeros at padding)]
    (activation ``relu`` unless given)."""

    default_activation = "relu"
    takes_actions = True

    def forward(
        self, obs: CascadeObs, actions: torch.Tensor, robot: torch.Tensor | None = None
    ) -> torch.Tensor:
        A = self.spec.max_actuators
        if actions.shape != (obs.batch_size, A):
            raise ValueError(f"actions must be {(obs.batch_size, A)}, got {tuple(actions.shape)}")
        return self.backbone(obs, robot, extra=_zero_padding(actions, obs, A)).squeeze(-1)
