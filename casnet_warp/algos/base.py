"""The ``Algorithm`` base class that PPO, SAC, DDPG+HER and SHAC/APG build on: env and robot
bookkeeping, the ``learn`` loop, ``predict`` / ``represent``, ``save`` / ``load``, and the pieces
every learner has the same way (observation normaliser, episode tracker, replay buffer state,
the per-robot loss reduction, the MLP baselines' default widths).

Envs follow :mod:`casnet_warp.envs.protocol` (same-step autoreset); the parts live beside this
module: :mod:`.normalize`, :mod:`.episodes`, :mod:`.buffers`, :mod:`.logger`,
:mod:`.checkpoint`, :mod:`.utils`, :mod:`.updates`.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import torch
import torch.nn as nn

from casnet_warp.envs.protocol import VecEnvLike, check_env, check_step, robot_ids
from casnet_warp.nn import ObsSpec, build_network, network_config
from kinematics.cascade import CascadeObs

from .buffers import CircularStorage
from .checkpoint import (
    CheckpointError,
    config_from_json,
    config_to_json,
    load_checkpoint,
    load_module,
    load_optimizer,
    module_tensors,
    optimizer_tensors,
    restore_rng,
    rng_json,
    rng_tensors,
    save_checkpoint,
)
from .episodes import EpisodeTracker
from .logger import Logger
from .normalize import CascadeNormalizer, IdentityNormalizer, make_normalizer
from .obs import OBS_FIELDS, obs_from_tensors, obs_tensors
from .updates import Reduce, per_robot_mean
from .utils import resolve_device, seed_everything, to_device, update_threads

__all__ = ["MAX_SIM_ERROR_FRACTION", "MIN_SIM_ERRORS", "Algorithm", "SimulationBlowUpError"]

#: ``learn`` stops with :class:`SimulationBlowUpError` once more than this fraction of the
#: episodes ended so far blew up (and at least :data:`MIN_SIM_ERRORS` did): a learner must not
#: go on training on, or learn to cause, simulations that diverge.
MAX_SIM_ERROR_FRACTION = 0.01
MIN_SIM_ERRORS = 10


class SimulationBlowUpError(ValueError):
    """Too many of a training run's episodes ended with the simulation blowing up.

    Attributes:
        counts: robot name -> blown-up episodes.
    """

    def __init__(self, counts: dict[str, int], episodes: int, step: int):
        self.counts = dict(counts)
        total = sum(self.counts.values())
        who = ", ".join(f"{n}: {c}" for n, c in sorted(self.counts.items(),
                                                       key=lambda kv: (-kv[1], kv[0])))
        super().__init__(
            f"training stopped at step {step}: the simulation blew up (non-finite or runaway "
            f"state) in {total} of the {episodes} episodes ended so far ({who}); more than "
            f"{MAX_SIM_ERROR_FRACTION:.0%} is refused. The robot file probably gives its joints "
            "too little armature or damping for the timestep (docs/robots.md); the run "
            "directory keeps its last checkpoint"
        )


class Algorithm:
    """Common machinery: env/robot bookkeeping, the ``learn`` loop, ``save``/``load``.

    Subclasses set ``algo_name``, ``Config`` and ``actor_name`` (the attribute holding the
    policy network) and implement ``_build(net_cfgs)`` (networks, optimizers, ``buffer``),
    ``_iteration() -> metrics``, ``_predict``, and list their state in ``_modules`` and
    ``_optimizers``; state of their own beyond that goes to ``_extra_tensors`` /
    ``_load_extra`` (extending the base's, which save the normaliser and episode statistics).

    Shared by every learner, set up here before ``_build`` from the fields every ``Config``
    has (``normalize_obs``, ``obs_clip``, ``per_robot_loss``):

    - ``normalizer``: a :class:`~.normalize.CascadeNormalizer` when the config's
      ``normalize_obs`` (clipping at ``obs_clip``), else an identity; saved under ``norm/``.
    - ``tracker``: an :class:`~.episodes.EpisodeTracker` of the env's worlds (``None`` for
      learners with ``track_episodes = False``); saved under ``episodes/``, started afresh by
      ``_on_env_reset`` when a resume had to reset the env.
    - ``buffer``: ``None`` until ``_build`` sets a replay buffer; its held rows are saved as the
      checkpoint's ``buffer`` part.
    - ``_reduce(robot)``: the losses' reduction, :func:`~.updates.per_robot_mean` over the
      batch's robots when the config's ``per_robot_loss``, else the plain mean.
    - ``mlp_net``: role -> default network kwargs of the MLP baselines (every arch but
      CASNET), below the user's ``net_kwargs``.

    ``learn(total_steps)`` runs until ``num_steps`` (environment transitions collected, summed
    over envs) reaches ``total_steps``: the count is absolute, so a resumed run given the same
    ``total_steps`` stops where the uninterrupted one would. Checkpoints are written every
    ``checkpoint_every`` iterations before the callback runs; ``callback(step, metrics)`` may
    return False to stop. Training episodes whose simulation blows up are counted per robot
    (``sim_errors``); past :data:`MAX_SIM_ERROR_FRACTION` of the episodes ended ``learn`` raises
    :class:`SimulationBlowUpError` naming the robots (before checkpointing that iteration).

    Device: networks, optimizer state, buffers, normaliser, episode statistics and the
    sampling generator live on ``device``. Observations from the env are moved there; actions
    go back to the env's device (``env.device``, else the CPU) before ``env.step``. Networks
    are initialised on the CPU (from the seeded global generator) and then moved, so the
    initial weights do not depend on the device. Checkpoints hold CPU tensors; ``load`` maps
    them to the device it is given.
    """

    algo_name = ""
    Config: type = object
    goal_env = False
    #: True when ``_iteration`` applies ``update_threads`` to its update phase itself (PPO:
    #: rollout on one thread, minibatch updates on ``update_threads``).
    split_threads = False
    actor_name = "policy"
    #: Keep per-world episode statistics (``tracker``) for the logger and checkpoints.
    track_episodes = True
    #: Role -> default kwargs of the MLP baselines' networks (None: the architectures' own).
    mlp_net: dict[str, dict] | None = None

    def __init__(
        self,
        env: VecEnvLike | None,
        arch: str = "casnet",
        net_kwargs: dict | None = None,
        config: Any = None,
        seed: int = 0,
        logger: Logger | None = None,
        device: str | torch.device = "cpu",
        _spec: ObsSpec | None = None,
        _net_cfgs: dict | None = None,
    ):
        self.device = resolve_device(device)
        self.config = config if config is not None else self.Config()
        if not isinstance(self.config, self.Config):
            raise TypeError(f"config must be a {self.Config.__name__}")
        self.arch = arch
        self.net_kwargs = dict(net_kwargs or {})
        self.seed = int(seed)
        self.logger = logger
        self.env = env
        self.generator = seed_everything(self.seed, self.device)
        self.num_steps = 0
        self.iteration = 0
        self.exact_resume = True
        #: torch threads of the update phase (``update_threads``); None: leave torch's count
        #: as it is. Learners whose iteration is one phase (``split_threads = False``) run the
        #: whole iteration with it.
        self.update_threads: int | None = None
        #: robot name -> training episodes whose simulation blew up (this process).
        self.sim_errors: dict[str, int] = {}
        self.episodes_ended = 0
        if env is not None:
            check_env(env, goal=self.goal_env)
            names, env_robot = robot_ids(env.robot_names)
            self.env_robot = env_robot.to(self.device)
            obs = env.reset(seed=self.seed)
            spec = ObsSpec.from_obs(obs, env.max_actuators, names)
            self._last_obs = obs.to(self.device)
        else:
            if _spec is None:
                raise ValueError("an algorithm needs an env (or a checkpoint's spec)")
            spec = _spec
            self.env_robot = torch.zeros(0, dtype=torch.long, device=self.device)
            self._last_obs = None
        self.spec = spec
        cfg = self.config
        self.normalizer: CascadeNormalizer | IdentityNormalizer = make_normalizer(
            spec, cfg.normalize_obs, cfg.obs_clip, self.device
        )
        self.tracker: EpisodeTracker | None = (
            self._new_tracker() if self.track_episodes else None
        )
        self.buffer: CircularStorage | None = None
        self._build(_net_cfgs)
        self._after_build()

    # -- hooks ---------------------------------------------------------------------------------
    def _build(self, net_cfgs: dict | None) -> None:
        raise NotImplementedError

    def _after_build(self) -> None:
        pass

    def _iteration(self) -> dict[str, float]:
        raise NotImplementedError

    def _modules(self) -> dict[str, nn.Module]:
        raise NotImplementedError

    def _net_roles(self) -> dict[str, str]:
        """Role ("policy"/"value"/"q") of each entry of ``_modules`` (for rebuilding)."""
        raise NotImplementedError

    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {}

    def _extra_tensors(self) -> dict[str, torch.Tensor]:
        """Checkpoint tensors beyond networks, optimizers and RNG: the normaliser's and the
        episode statistics (subclasses add theirs to these)."""
        out = dict(self.normalizer.state())
        if self.tracker is not None:
            out.update(self.tracker.state())
        return out

    def _load_extra(self, tensors: dict[str, torch.Tensor]) -> None:
        self.normalizer.load(tensors)
        tr = self.tracker
        # episode statistics only resume on an env of the same worlds (not for predict-only)
        if tr is not None and "episodes/ret" in tensors and (
            tensors["episodes/ret"].shape == tr.ret.shape
        ):
            tr.load(tensors)

    def _buffer_tensors(self) -> dict[str, torch.Tensor] | None:
        if self.buffer is None or not self.buffer.size:
            return None
        return self.buffer.state()

    def _load_buffer(self, tensors: dict[str, torch.Tensor]) -> None:
        if self.buffer is not None:
            self.buffer.load(tensors)

    def _new_tracker(self) -> EpisodeTracker:
        return EpisodeTracker(len(self.env_robot), self.env_robot, self.spec.robot_names)

    def _on_env_reset(self) -> None:
        """Called after ``load`` had to reset the env: per-world running state starts afresh."""
        if self.tracker is not None:
            self.tracker = self._new_tracker()

    def _reduce(self, robot: torch.Tensor) -> Reduce:
        """The losses' reduction over a batch whose rows belong to ``robot`` (N,): every robot
        weighs the same (``per_robot_loss``, the paper's objective normalisation) or every
        row does."""
        if self.config.per_robot_loss:
            return partial(per_robot_mean, robot=robot, n_robots=max(self.spec.n_robots, 1))
        return torch.mean

    def _predict(
        self, obs: CascadeObs, deterministic: bool, robot: torch.Tensor | None, width: int
    ) -> torch.Tensor:
        """Actions (B, width) for raw observations already on ``self.device``."""
        raise NotImplementedError

    # -- public inference ----------------------------------------------------------------------
    @torch.no_grad()
    def predict(
        self,
        obs: CascadeObs,
        deterministic: bool = True,
        robot: torch.Tensor | None = None,
        num_actions: int | None = None,
    ) -> torch.Tensor:
        """Actions (B, A) in [-1, 1] for raw observations, on the device of ``obs``.

        ``A = num_actions`` if given, else the training width widened to the largest robot of
        ``obs``: CASNET acts for robots with more actuators than it was trained on (one decoder
        step per link); an MLP baseline cannot grow and raises ValueError for such a robot
        (its actions beyond its width, if ``num_actions`` asks for them, are zero). ``robot``
        ids (B,) for per-robot networks (default: the training env's, when ``obs`` has its
        batch size)."""
        out_device = obs.link.device
        obs = obs.to(self.device)
        n_max = int(obs.n_actuators().max()) if obs.batch_size else 0
        width = int(num_actions) if num_actions is not None else max(self.spec.max_actuators, n_max)
        if n_max > width:
            raise ValueError(
                f"num_actions={width} is fewer than the {n_max} actuators of a robot in obs"
            )
        net_width = max(width, self.spec.max_actuators)
        if self.arch != "casnet":
            if n_max > self.spec.max_actuators:
                raise ValueError(
                    f"the {self.arch} policy was built for at most {self.spec.max_actuators} "
                    f"actuators and cannot act for a robot with {n_max} (a zero-padded MLP "
                    "cannot grow; CASNET can)"
                )
            net_width = self.spec.max_actuators
        a = self._predict(obs, deterministic, self._robot_arg(robot, obs.batch_size), net_width)
        if a.shape[1] < width:
            a = torch.cat([a, a.new_zeros(a.shape[0], width - a.shape[1])], dim=1)
        return a[:, :width].to(out_device)

    @torch.no_grad()
    def represent(
        self, obs: CascadeObs, robot: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """The actor's representation of raw observations (normalised as for acting), on the
        device of ``obs``: for CASNET ``robot`` (B, H_robot), the robot-level representation,
        ``link_hidden`` (B, L, K, H1), the per-link hidden states, ``limb_code`` (B, L, H1),
        ``summary`` and ``meta`` (and ``limb_hidden`` (B, L, H2) for depth 2). HCP-I gives
        its learned per-robot embedding as ``robot`` (B, E) (and its flat input ``flat``).
        Raises ValueError for the Expert and HCP-E baselines, which learn no robot
        representation."""
        if self.arch not in ("casnet", "hcp_i"):
            raise ValueError(
                f"represent needs a CASNET (or HCP-I) policy; this {self.algo_name} uses the "
                f"{self.arch!r} MLP baseline, which learns no robot or per-link representation"
            )
        out_device = obs.link.device
        obs = obs.to(self.device)
        actor = getattr(self, self.actor_name)
        rep = actor.represent(
            self.normalizer.normalize(obs), self._robot_arg(robot, obs.batch_size)
        )
        return {k: v.to(out_device) for k, v in rep.items()}

    # -- helpers -------------------------------------------------------------------------------
    def _make(self, role: str, net_cfgs: dict | None, name: str, **defaults) -> nn.Module:
        from casnet_warp.nn import make_policy, make_q, make_value

        if net_cfgs is not None:
            if name not in net_cfgs:
                raise CheckpointError(f"checkpoint has no network {name!r}")
            return build_network(net_cfgs[name])
        if self.mlp_net is not None and self.arch != "casnet":
            defaults = {**self.mlp_net.get(role, {}), **defaults}
        kwargs = {**defaults, **self.net_kwargs.get(role, {})}
        maker = {"policy": make_policy, "value": make_value, "q": make_q}[role]
        # built on the CPU (seeded global generator), then moved: same weights on any device
        return maker(self.arch, self.spec, **kwargs).to(self.device)

    def _require_env(self) -> VecEnvLike:
        if self.env is None:
            raise ValueError("this algorithm was loaded without an env: pass one to train")
        return self.env

    def _env_device(self) -> torch.device:
        d = getattr(self.env, "device", None)
        return torch.device(d) if d is not None else torch.device("cpu")

    def _to_env(self, x: Any) -> Any:
        return to_device(x, self._env_device())

    def _from_env(self, x: Any) -> Any:
        return to_device(x, self.device)

    def _reset_env(self, seed: int | None = None) -> CascadeObs:
        return self._require_env().reset(seed=seed).to(self.device)

    def _step_env(self, actions: torch.Tensor):
        """``env.step`` with actions moved to the env's device; everything it returns (obs,
        reward, flags, tensors and observations in info) moved to ``self.device``."""
        env = self._require_env()
        out = check_step(env, env.step(self._to_env(actions)), env.num_envs)
        obs, rew, term, trunc, info = out
        self._count_sim_errors(env, term, trunc, info)
        return obs.to(self.device), *self._from_env((rew, term, trunc)), self._from_env(info)

    def _count_sim_errors(self, env, term, trunc, info: dict) -> None:
        self.episodes_ended += int((torch.as_tensor(term) | torch.as_tensor(trunc)).sum())
        bad = info.get("sim_error")
        if bad is None or not bool(torch.as_tensor(bad).any()):
            return
        for w in torch.as_tensor(bad).nonzero().flatten().tolist():
            name = env.robot_names[w]
            self.sim_errors[name] = self.sim_errors.get(name, 0) + 1

    def _check_sim_errors(self) -> None:
        n = sum(self.sim_errors.values())
        if n >= MIN_SIM_ERRORS and n > MAX_SIM_ERROR_FRACTION * self.episodes_ended:
            raise SimulationBlowUpError(self.sim_errors, self.episodes_ended, self.num_steps)

    def _robot_arg(self, robot: torch.Tensor | None, B: int) -> torch.Tensor | None:
        if robot is not None:
            return torch.as_tensor(robot, dtype=torch.long).to(self.device)
        if self.env is not None and B == self.env.num_envs:
            return self.env_robot
        return None

    # -- learn ---------------------------------------------------------------------------------
    def learn(
        self,
        total_steps: int,
        callback: Callable[[int, dict], bool | None] | None = None,
        checkpoint_dir: str | os.PathLike | None = None,
        checkpoint_every: int = 0,
    ):
        self._require_env()
        while self.num_steps < total_steps:
            if self.split_threads:
                metrics = self._iteration()
            else:
                with update_threads(self.update_threads):
                    metrics = self._iteration()
            self._check_sim_errors()
            self.iteration += 1
            metrics["time/num_steps"] = float(self.num_steps)
            metrics["time/iteration"] = float(self.iteration)
            if self.logger is not None:
                self.logger.record_dict(metrics)
                self.logger.dump(self.num_steps)
            if (
                checkpoint_dir is not None
                and checkpoint_every
                and self.iteration % checkpoint_every == 0
            ):
                self.save(checkpoint_dir)
            if callback is not None and callback(self.num_steps, metrics) is False:
                break
        return self

    # -- save / load ---------------------------------------------------------------------------
    def save(self, directory: str | os.PathLike, include_buffer: bool = True) -> Path:
        """Write weights, optimizer state, RNG states, normaliser, env state (if the env can
        give it), buffers (optional) and the JSON config to ``directory``."""
        tensors: dict[str, torch.Tensor] = {}
        optim_meta = {}
        for name, m in self._modules().items():
            tensors.update(module_tensors(m, f"net/{name}/"))
        for name, opt in self._optimizers().items():
            t, meta = optimizer_tensors(opt, f"optim/{name}/")
            tensors.update(t)
            optim_meta[name] = meta
        tensors.update(rng_tensors(self.generator))
        rng_meta = {**rng_json(), "generator_device": self.generator.device.type}
        tensors.update(self._extra_tensors())
        env_state = False
        if self.env is not None and hasattr(self.env, "get_state"):
            for k, v in self.env.get_state().items():
                tensors[f"env/{k}"] = v
            env_state = True
        if self._last_obs is not None:
            for f, t in obs_tensors(self._last_obs).items():
                tensors[f"last_obs/{f}"] = t
        roles = self._net_roles()
        meta = {
            "algo": self.algo_name,
            "arch": self.arch,
            "net_kwargs": self.net_kwargs,
            "config": config_to_json(self.config),
            "seed": self.seed,
            "spec": self.spec.to_dict(),
            "networks": {
                n: network_config(m, roles[n]) for n, m in self._modules().items() if n in roles
            },
            "optimizers": optim_meta,
            "rng": rng_meta,
            "counters": {"num_steps": self.num_steps, "iteration": self.iteration},
            "env_state": env_state,
            "env_robot_names": list(self.env.robot_names) if self.env is not None else [],
            "last_obs_depth": self._last_obs.depth if self._last_obs is not None else None,
        }
        extra = {}
        if include_buffer:
            buf = self._buffer_tensors()
            if buf is not None:
                extra["buffer"] = buf
        return save_checkpoint(directory, meta, tensors, extra)

    @classmethod
    def load(
        cls,
        directory: str | os.PathLike,
        env: VecEnvLike | None = None,
        logger: Logger | None = None,
        device: str | torch.device = "cpu",
    ):
        """Rebuild an algorithm from ``directory`` on ``device`` and resume it on ``env`` (or,
        without an env, for ``predict`` only). A checkpoint written on one device loads on any
        other; across device kinds (CPU <-> CUDA) the sampling generator cannot carry its state
        over and is reseeded, so the resume is then not bit-exact (``exact_resume`` False).
        Raises CheckpointError if the checkpoint is corrupted, was written by another
        algorithm, or does not fit ``env``; ValueError for a device that does not exist."""
        dev = resolve_device(device)
        try:
            return cls._load(directory, env, logger, dev)
        except (CheckpointError, SimulationBlowUpError):
            raise
        except (TypeError, KeyError, IndexError, AttributeError, RuntimeError,
                OverflowError, ValueError) as exc:
            # A manifest that passed the checks above may still hold values of the wrong
            # kind deep inside (optimizer groups, RNG states, network configs): a checkpoint
            # error naming it, not a traceback from torch or random.
            raise CheckpointError(
                f"checkpoint {directory} cannot be loaded (malformed manifest or tensors): "
                f"{type(exc).__name__}: {exc}"
            ) from None

    @classmethod
    def _load(cls, directory, env, logger, dev):
        manifest, parts = load_checkpoint(directory, ("model", "buffer"))
        if manifest.get("algo") != cls.algo_name:
            raise CheckpointError(
                f"checkpoint {directory} was written by {manifest.get('algo')!r}, "
                f"not {cls.algo_name!r}"
            )
        try:
            cfg = config_from_json(cls.Config, manifest["config"])
            saved_spec = ObsSpec.from_dict(manifest["spec"])
            net_cfgs = manifest["networks"]
            arch, seed = manifest["arch"], manifest["seed"]
            if not isinstance(arch, str) or not isinstance(seed, int) or isinstance(seed, bool):
                raise TypeError(f"arch {arch!r} must be a string and seed {seed!r} an integer")
        except KeyError as exc:
            raise CheckpointError(
                f"checkpoint {directory} has a malformed manifest: it lacks {exc}"
            ) from None
        except (TypeError, ValueError, AttributeError) as exc:
            raise CheckpointError(
                f"checkpoint {directory} has a malformed manifest: {exc}"
            ) from None
        if env is not None:
            check_env(env, goal=cls.goal_env)
            if list(env.robot_names) != manifest.get("env_robot_names"):
                raise CheckpointError(
                    f"checkpoint {directory} was trained on robots "
                    f"{manifest.get('env_robot_names')}"
                    f", the env holds {list(env.robot_names)}"
                )
        algo = cls(
            env,
            arch,
            manifest.get("net_kwargs"),
            cfg,
            seed,
            logger,
            device=dev,
            _spec=saved_spec,
            _net_cfgs=net_cfgs,
        )
        if env is not None and algo.spec != saved_spec:
            diff = {
                k: (getattr(saved_spec, k), getattr(algo.spec, k))
                for k in saved_spec.to_dict()
                if getattr(saved_spec, k) != getattr(algo.spec, k)
            }
            raise CheckpointError(
                f"checkpoint {directory} does not fit this env; (checkpoint, env) differ in {diff}"
            )
        algo.spec = saved_spec
        t = parts["model"]
        for name, m in algo._modules().items():
            load_module(m, t, f"net/{name}/", name)
        for name, opt in algo._optimizers().items():
            if name not in manifest.get("optimizers", {}):
                raise CheckpointError(f"checkpoint has no state for optimizer {name!r}")
            load_optimizer(opt, t, manifest["optimizers"][name], f"optim/{name}/", name)
        try:
            same_rng = restore_rng(algo.generator, t, manifest.get("rng", {}))
            algo._load_extra(t)
        except KeyError as exc:
            raise CheckpointError(f"checkpoint {directory} lacks {exc}") from None
        if not same_rng:
            it = int(manifest["counters"]["iteration"])
            algo.generator.manual_seed(algo.seed + 1 + 1000003 * (it + 1))
            algo.exact_resume = False
        if "buffer" in parts:
            algo._load_buffer(parts["buffer"])
        algo.num_steps = int(manifest["counters"]["num_steps"])
        algo.iteration = int(manifest["counters"]["iteration"])
        if env is not None:
            env_t = {k[4:]: v for k, v in t.items() if k.startswith("env/")}
            if manifest.get("env_state") and hasattr(env, "set_state") and "last_obs/link" in t:
                env.set_state(env_t)
                algo._last_obs = obs_from_tensors(
                    {f: t[f"last_obs/{f}"] for f in OBS_FIELDS}, manifest["last_obs_depth"]
                ).to(algo.device)
            else:
                # the env cannot be put back where it was: start fresh episodes
                algo._last_obs = algo._reset_env(seed=algo.seed + 1000003 * (algo.iteration + 1))
                algo.exact_resume = False
                algo._on_env_reset()
        return algo
