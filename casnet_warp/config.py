"""The training configuration: one dataclass, every field documented, saved beside the run.

:class:`TrainConfig` says what to train (family, robots, algorithm, network), with which budget
and hyperparameters, where to write it and how to evaluate it at the end. Fields left at their
"resolve" defaults (``robots=None``, ``algo=""``, ``total_steps=None``) are filled in by
:meth:`TrainConfig.resolved` from the family and the paper, and the resolved config is what a
run directory's ``config.json`` holds (cleanrl's habit: the run says exactly how it was made).

Paper defaults (appendix, "Hyperparameters"), per family:

============  ==========  =============================================================
family        algorithm   budget (``total_steps`` default, env steps summed over worlds)
============  ==========  =============================================================
reacher       PPO         "Total episodes 2000", read as 2000 episodes per training robot:
                          2000 x 300 steps x n_robots (3 M for the 5 training reachers)
crawler       SAC         "Total num-steps 200000", steps of *every* training robot as the
                          authors' trainer counts them: 200,000 x n_robots (3.8 M for the
                          19 training crawlers; 200,000 SAC updates)
manipulator   DDPG+HER    "Total num-steps 625000" = the authors' 250 epochs x 50 cycles x
                          one 50-step episode of every training arm: 625,000 x n_robots
                          (150 M for the 240 training arms; 500,000 DDPG updates)
============  ==========  =============================================================

The off-policy learners' update clocks count in the same unit (``update_unit =
"all_robots"``, ``casnet_warp.algos.updates.UPDATE_UNITS``): SAC one gradient step per step of
all training robots, DDPG+HER 40 per episode of all training robots. With one world per robot
(the authors' setting and the studies') that is one vector step / vector episode; with W worlds
per robot a vector step is W ticks, so the budget and the updates do not depend on W.

The algorithm hyperparameters default to the algorithm's own config dataclass
(:class:`casnet_warp.algos.ppo.PPOConfig`, ``SACConfig``, ``DDPGHERConfig``), whose defaults are
the paper's tables plus documented choices for what the paper leaves open; ``hparams`` overrides
any of its fields by name. A budget stated in episodes of another family's length scales with
``task["max_steps"]``.

Validation collects every problem and raises one :class:`ConfigError` naming each field.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robots import registry

# torch, the tasks (casnet_warp.envs) and the feature sets (kinematics) are imported where a
# config is resolved: reading and validating a config, as the CLI does first, needs none of them.

__all__ = [
    "ALGORITHMS",
    "ALGOS",
    "AlgorithmEntry",
    "POLICIES",
    "BACKENDS",
    "MAX_EVAL_EPISODES",
    "MAX_SEED",
    "SPLITS",
    "METHOD_NAMES",
    "RANDOM_METHOD",
    "ZERO_METHOD",
    "TUNED_HPARAMS",
    "AUTHORS_PROTOCOL",
    "ConfigError",
    "TrainConfig",
    "algo_config_class",
    "algorithm_class",
    "default_algo",
    "paper_total_steps",
    "check_device",
]

PAPER_REACHER_EPISODES = 2000
#: Budget of the model-based algorithms as a fraction of PPO's paper budget on the same robots:
#: SHAC reaches PPO's final reacher return with far fewer env steps, APG with fewer
#: (``python benchmarks/model_based.py``, docs/model_based.md), so a tenth of PPO's budget
#: leaves both a wide margin.
DIFF_BUDGET_FRACTION = 0.1


@dataclass(frozen=True)
class AlgorithmEntry:
    """One learning algorithm: where its classes live and what the paper gives it.

    The classes are named by module and attribute and imported on first use
    (:meth:`algorithm_class`, :meth:`config_class`), so reading and validating a config does
    not import torch.

    Attributes:
        module: the module defining both classes, e.g. ``"casnet_warp.algos.ppo"``.
        algorithm: the algorithm class's name (``learn``, ``save``, ``load``, ``predict``).
        config: its hyperparameter dataclass's name.
        paper_steps: the paper's budget in steps of every training robot (the total is
            ``paper_steps x n_robots`` env steps summed over worlds), or None for a budget of
            ``budget_fraction`` x :data:`PAPER_REACHER_EPISODES` episodes per training robot.
        budget_fraction: see ``paper_steps``.
        differentiable: learns through the simulator's gradients (needs the ``warp`` backend).
        goal: needs goal-conditioned envs (hindsight relabelling).
        squash: how the algorithm turns the policy network's mean into its deterministic
            action (``"clip"`` to the control range or ``"tanh"``), for exported policies.
    """

    module: str
    algorithm: str
    config: str
    paper_steps: int | None = None
    budget_fraction: float = 1.0
    differentiable: bool = False
    goal: bool = False
    squash: str = "tanh"

    def algorithm_class(self) -> type:
        return getattr(importlib.import_module(self.module), self.algorithm)

    def config_class(self) -> type:
        return getattr(importlib.import_module(self.module), self.config)


#: Every learning algorithm by its ``TrainConfig.algo`` name.
ALGORITHMS: dict[str, AlgorithmEntry] = {
    "ppo": AlgorithmEntry("casnet_warp.algos.ppo", "PPO", "PPOConfig", squash="clip"),
    "sac": AlgorithmEntry("casnet_warp.algos.sac", "SAC", "SACConfig", paper_steps=200_000),
    "ddpg_her": AlgorithmEntry("casnet_warp.algos.ddpg_her", "DDPGHER", "DDPGHERConfig",
                               paper_steps=625_000, goal=True),
    "shac": AlgorithmEntry("casnet_warp.algos.shac", "SHAC", "SHACConfig",
                           budget_fraction=DIFF_BUDGET_FRACTION, differentiable=True),
    "apg": AlgorithmEntry("casnet_warp.algos.shac", "APG", "APGConfig",
                          budget_fraction=DIFF_BUDGET_FRACTION, differentiable=True),
}
ALGOS = tuple(ALGORITHMS)
#: Model-based algorithms: they differentiate through the simulator, so they need the
#: differentiable ``warp`` backend and the CPU.
DIFF_ALGOS = tuple(k for k, a in ALGORITHMS.items() if a.differentiable)
#: Families the differentiable backend steps (crawlers: the legged warp simulator, smooth
#: ground contact).
DIFF_FAMILIES = ("reacher", "manipulator", "crawler")
POLICIES = ("casnet", "expert", "hcp_e", "hcp_i")
#: The simulator backends (``casnet_warp.sim.make_simulator`` also takes ``"auto"``).
BACKENDS = ("warp", "mjwarp", "mujoco")
#: Largest training or evaluation seed: every seed derived from it (``seed + 1000003 *
#: iteration``, torch's 64-bit generator seeds) stays inside a 64-bit integer.
MAX_SEED = 2**32 - 1
#: Most evaluation episodes per robot (each episode's results are held in memory).
MAX_EVAL_EPISODES = 100_000
SPLITS = ("train", "test", "ood")
#: Method name of the random-policy baseline (``casnet_warp.evaluation.evaluate_random``).
RANDOM_METHOD = "Random"
#: Method name of the zero-action baseline (``casnet_warp.evaluation.evaluate_zero``).
ZERO_METHOD = "Zero action"
#: Display name of each method (the method column of results, tables and reports): the policy
#: architectures (``POLICIES``) and the two baselines without training (keys ``"random"``,
#: ``"zero"``, as the study jobs name them). The one table of method names.
METHOD_NAMES = {"casnet": "CASNET", "expert": "Expert", "hcp_e": "HCP-E", "hcp_i": "HCP-I",
                "random": RANDOM_METHOD, "zero": ZERO_METHOD}
#: The paper's algorithm per family (appendix hyperparameter tables).
PAPER_ALGO = {"reacher": "ppo", "crawler": "sac", "manipulator": "ddpg_her"}
#: Algorithms that need goal-conditioned envs (hindsight relabelling).
GOAL_ALGOS = tuple(k for k, a in ALGORITHMS.items() if a.goal)
GOAL_FAMILIES = ("manipulator",)
#: Hyperparameters tuned on this project's CPU machines, per family, for the family's paper
#: algorithm (:data:`PAPER_ALGO`); the paper's values stay the algorithms' defaults, and these
#: are ``TrainConfig.hparams`` for the runs that use them (the quickstart and the studies).
#: How they were found: docs/experiments.md, "Tuned settings".
TUNED_HPARAMS: dict[str, dict[str, Any]] = {
    # PPO on reachers: 16 minibatches, 4 epochs and lr 1e-3 learn several times faster within
    # minutes than the paper's 4 minibatches, 1 epoch, lr 3e-4 (sized for 2000 episodes per
    # robot); clip, gamma, lambda and the 300-step rollouts are the paper's.
    "reacher": {"n_epochs": 4, "n_minibatches": 16, "lr": 1e-3},
    # DDPG+HER on manipulators, tuned for a CPU budget (a deviation; the studies use the
    # authors' protocol since, docs/experiments.md "The authors' protocol"): with the paper's lr
    # 1e-4, action_l2 1 and 40 updates per vector episode on 2.6 k steps per arm no method
    # learned; 2.5 gradient steps per episode of one world (a 240-arm vector episode: 600
    # steps), target networks soft-updated every 40 steps, learning rates 1e-3, a weaker action
    # penalty and batch 128.
    "manipulator": {
        "lr_actor": 1e-3, "lr_critic": 1e-3, "action_l2": 0.05, "batch_size": 128,
        "updates_per_world_episode": 2.5, "target_update_every": 40,
    },
}
#: The authors' training protocol of the off-policy families, read from their public trainers
#: (docs/experiments.md, "The authors' protocol"); the studies train by it. ``hparams``: the
#: shared policies' (CASNET, HCP) settings beyond the algorithm's defaults, which are the
#: authors' already (SAC: lr 3e-4, batch 256, tau 0.05, gamma 0.99, fixed alpha 0.2, random
#: actions until 2,560 transitions, buffer 1.5 M, one update per step of all training robots;
#: DDPG+HER: lr 1e-4, batch 64, polyak 0.95 once per cycle, gamma 0.98, replay_k 4, noise 0.2,
#: random actions 30 %, action L2 1, target clipped to the return range, 40 updates per
#: episode of all training robots). ``expert``: what the authors' Expert trainer set
#: differently for its one-robot Experts; ``expert_per_robot``: Expert settings per robot, times
#: the robots of an Expert job (one replay holds all of a seed's Experts).
AUTHORS_PROTOCOL: dict[str, dict[str, dict[str, Any]]] = {
    # Expert_policies/main.py (one SAC per test crawler, 200,000 steps): tau 0.005, replay
    # 100,000, uniform random actions for its first 10,000 steps; batch 256 (experiments.budgets)
    "crawler": {"hparams": {}, "expert": {"tau": 0.005},
                "expert_per_robot": {"buffer_size": 100_000, "learning_starts": 10_000}},
    # Expert_policy/trainer.py: the CASNET trainer's settings on one arm, 250 x 50 cycles of one
    # episode each, 40 updates of batch 64 per cycle (experiments.budgets)
    "manipulator": {"hparams": {}, "expert": {}, "expert_per_robot": {}},
}
#: Keys that config.json holds beside the TrainConfig fields (the run-directory contract's
#: ``method``, ``train_robots``, ``test_robots``; provenance).
RUN_EXTRA_KEYS = ("method", "train_robots", "test_robots", "casnet_warp_version", "resolved")


class ConfigError(ValueError):
    """A configuration value is invalid; the message names every offending field."""


def default_algo(family: str) -> str:
    """The paper's learning algorithm for ``family`` (PPO where the paper names none)."""
    return PAPER_ALGO.get(family, "ppo")


def _entry(algo: str) -> AlgorithmEntry:
    try:
        return ALGORITHMS[algo]
    except KeyError:
        raise ConfigError(
            f"algo: unknown algorithm {algo!r}; choose from {', '.join(ALGOS)}") from None


def algo_config_class(algo: str) -> type:
    """The hyperparameter dataclass of ``algo`` (e.g. ``"ppo"`` -> ``PPOConfig``)."""
    return _entry(algo).config_class()


def algorithm_class(algo: str) -> type:
    """The algorithm class of ``algo`` (e.g. ``"ppo"`` -> ``PPO``)."""
    return _entry(algo).algorithm_class()


def paper_total_steps(algo: str, n_robots: int, episode_steps: int) -> int:
    """The paper's training budget in env steps summed over all worlds (module docstring):
    ``paper_steps`` steps of every one of the ``n_robots`` training robots for SAC and
    DDPG+HER, 2000 episodes per robot (times ``budget_fraction``) for the others."""
    entry = _entry(algo)
    if entry.paper_steps is not None:
        return entry.paper_steps * max(n_robots, 1)
    episodes = PAPER_REACHER_EPISODES * episode_steps * max(n_robots, 1)
    return max(1, int(episodes * entry.budget_fraction))


_DEVICE_RE = re.compile(r"^(cpu|cuda(:\d+)?)$")


def check_device(device: str) -> str:
    """Validate a torch device string and that it exists here; returns it.

    Raises ConfigError for anything but ``"cpu"``, ``"cuda"``, ``"cuda:N"``, and for a CUDA
    device on a machine where torch sees none (or fewer than N + 1)."""
    if not isinstance(device, str) or not _DEVICE_RE.match(device):
        raise ConfigError(f"device: {device!r} is not a device; use 'cpu', 'cuda' or 'cuda:N'")
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ConfigError(
                f"device: {device!r} was asked for, but torch sees no CUDA device on this "
                "machine (torch.cuda.is_available() is False); use --device cpu"
            )
        idx = int(device.split(":")[1]) if ":" in device else 0
        if idx >= torch.cuda.device_count():
            raise ConfigError(
                f"device: {device!r} does not exist; this machine has "
                f"{torch.cuda.device_count()} CUDA device(s)"
            )
    return device


def _json_value(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_json_value(x) for x in v]
    if isinstance(v, list):
        return [_json_value(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _json_value(x) for k, x in v.items()}
    return v


@dataclass
class TrainConfig:
    """Everything one training run needs (the CLI's ``casnet-warp train`` flags map onto it)."""

    family: str = "reacher"
    """Robot family: ``"reacher"``, ``"crawler"`` or ``"manipulator"``."""
    robots: tuple[str, ...] | None = None
    """Registered robot names to train on; None: the family's training split (the paper's
    starred robots, e.g. Reacher-v10, v20, v30, v40, v50)."""
    algo: str = ""
    """Learning algorithm ``"ppo"``, ``"sac"`` or ``"ddpg_her"``; "": the paper's choice for
    the family (reacher PPO, crawler SAC, manipulator DDPG+HER)."""
    policy: str = "casnet"
    """Network architecture: ``"casnet"``, ``"expert"``, ``"hcp_e"`` or ``"hcp_i"``."""
    seed: int = 1
    """Seed of everything random (networks, sampling, env goals); the paper used 1, 2 and 3."""
    total_steps: int | None = None
    """Training budget in environment steps summed over all worlds; None: the paper's budget
    (module docstring). A resumed run trains until this absolute count."""
    time_limit_s: float | None = None
    """Stop learning after this many seconds of wall time even if ``total_steps`` is not
    reached (the quickstart's minutes budget); None: no limit. A run stopped this way is
    still complete: it is checkpointed and evaluated."""
    worlds_per_robot: int = 16
    """Parallel worlds (environments) per training robot; num_envs = worlds x robots."""
    device: str = "cpu"
    """Torch device for networks and observations: ``"cpu"``, ``"cuda"`` or ``"cuda:N"``."""
    threads: int | None = None
    """Torch CPU threads of the learner's update phase (PPO's minibatch updates; the whole
    iteration of the off-policy and model-based learners). None (default): the environment
    variable ``CASNET_WARP_THREADS`` if set, else 1. Rollouts and evaluation always run torch
    on one thread: the networks see a few hundred rows per step and the physics takes the
    other core. Why 1 and not every core (docs/throughput.md): on the idle 2-core machine two
    update threads made PPO-CASNET's update 1.48x and its end-to-end rate 1.15x one thread's,
    but wherever another job shares the cores OpenMP's threads wait for each other whenever
    the OS deschedules one: two threads were 3.6-6x slower than one for PPO-CASNET updates and
    5x slower for SAC-CASNET gradient steps (load average 5-8). Pass ``threads=2``
    (``--threads 2``) on a machine the run has to itself. The experiment pool runs each job
    with 1."""
    out: str = "runs/casnet"
    """Run directory (``runs/<name>``): config.json, progress.csv, TensorBoard events,
    checkpoint/, eval.json, representations.safetensors."""
    name: str = ""
    """Run name shown in reports; "": the run directory's name."""
    backend: str | None = None
    """Physics backend ``"warp"``, ``"mjwarp"`` or ``"mujoco"``; None: the family's default
    (Warp kernels for reachers and manipulators, MuJoCo C for crawlers)."""
    features: str = "paper"
    """Observation feature set (``kinematics.features.FEATURE_SETS``): ``"paper"`` (the paper's
    per-link state) or ``"rich"`` (adds forward-kinematics positions and the fingertip)."""
    task: dict = field(default_factory=dict)
    """Overrides of the family's task (``casnet_warp.envs.tasks``), e.g. ``{"max_steps": 100}``."""
    hparams: dict = field(default_factory=dict)
    """Overrides of the algorithm's hyperparameters by field name (e.g. ``{"n_steps": 128}``
    for PPO); resolved to the full set, paper values for the rest."""
    net: dict = field(default_factory=dict)
    """Network keyword arguments per role, e.g. ``{"policy": {"encoder_hidden": 32}}``
    (roles: ``policy``, ``value``, ``q``)."""
    checkpoint_every: int = 10
    """Write a checkpoint every this many algorithm iterations (and always at the end); 0:
    only at the end."""
    log_formats: tuple[str, ...] = ("csv", "tensorboard")
    """Training log outputs: ``"csv"`` (progress.csv) and/or ``"tensorboard"``."""
    eval_splits: tuple[str, ...] = ("train", "test")
    """Splits of the family evaluated when training ends (``"train"``, ``"test"``, ``"ood"``);
    the training robots are always included. Empty: no final evaluation."""
    eval_episodes: int = 10
    """Evaluation episodes per robot (one world per episode, deterministic actions)."""
    eval_seed: int = 12345
    """Seed of the evaluation episodes (goals), the same for every method compared."""
    save_representations: bool = True
    """Save the policy's robot-level representations over evaluation states
    (representations.safetensors, for the report's t-SNE/PCA) when the network has them."""

    # -- conversion ------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-able dict of every field (tuples as lists)."""
        return {f.name: _json_value(getattr(self, f.name)) for f in dataclasses.fields(self)}

    def to_json(self, indent: int | None = 1) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_dict(cls, d: dict, *, ignore: tuple[str, ...] = ()) -> TrainConfig:
        """Build from a dict (the inverse of :meth:`to_dict`), validating names and types.

        Args:
            d: field name -> value; lists are accepted for tuple fields.
            ignore: extra keys to drop silently (e.g. the run directory's ``method``).
        Raises:
            ConfigError: unknown fields (with close names) or values of the wrong type.
        """
        if not isinstance(d, dict):
            raise ConfigError(f"a config must be a JSON object, got {type(d).__name__}")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        errors = []
        for k in d:
            if k not in fields and k not in ignore:
                close = difflib.get_close_matches(str(k), list(fields), n=3, cutoff=0.6)
                hint = f" (did you mean {', '.join(close)}?)" if close else ""
                errors.append(f"unknown field {k!r}{hint}")
        kwargs = {}
        for name in fields:
            if name not in d:
                continue
            v = d[name]
            err = _type_error(name, v)
            if err:
                errors.append(err)
                continue
            if name in _TUPLE_FIELDS and isinstance(v, list):
                v = tuple(v)
            kwargs[name] = v
        if errors:
            raise ConfigError("invalid config: " + "; ".join(errors))
        return cls(**kwargs)

    @classmethod
    def from_json(cls, text: str, *, ignore: tuple[str, ...] = ()) -> TrainConfig:
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"config is not valid JSON: {exc}") from None
        except RecursionError:
            raise ConfigError("config is not valid JSON: nested too deeply") from None
        return cls.from_dict(d, ignore=ignore)

    def save(self, path: str | os.PathLike) -> Path:
        from casnet_warp.safeio import atomic_write

        return atomic_write(Path(path), (self.to_json() + "\n").encode(), "config")

    @classmethod
    def load(cls, path: str | os.PathLike) -> TrainConfig:
        """Read a config file, or a run directory's config.json (its extra keys ignored)."""
        p = Path(path)
        if p.is_dir():
            p = p / "config.json"
        if not p.is_file():
            raise FileNotFoundError(f"no config file at {p}")
        return cls.from_json(p.read_text(), ignore=RUN_EXTRA_KEYS)

    def replace(self, **changes) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    # -- meaning ---------------------------------------------------------------------------------
    @property
    def method(self) -> str:
        """Display name of the policy (CASNET, Expert, HCP-E, HCP-I)."""
        return METHOD_NAMES.get(self.policy, self.policy)

    @property
    def run_name(self) -> str:
        return self.name or Path(self.out).name or "run"

    def validate(self) -> TrainConfig:
        """Check every field; raise one ConfigError listing all problems. Returns self."""
        errors = self._problems()
        if errors:
            raise ConfigError("invalid config: " + "; ".join(errors))
        return self

    def _problems(self) -> list[str]:
        errors: list[str] = []
        for name in dataclasses.fields(self):
            err = _type_error(name.name, getattr(self, name.name))
            if err:
                errors.append(err)
        if errors:
            return errors
        fams = registry.families()
        if self.family not in fams:
            errors.append(f"family: unknown family {self.family!r}; choose from {', '.join(fams)}")
            return errors
        if self.robots is not None:
            if not self.robots:
                errors.append("robots: the list is empty (leave it unset for the training split)")
            fam = registry.family(self.family)
            for r in self.robots:
                if r not in fam:
                    close = difflib.get_close_matches(r, fam.names(), n=3, cutoff=0.5)
                    hint = f" (close: {', '.join(close)})" if close else ""
                    errors.append(f"robots: no robot {r!r} in family {self.family!r}{hint}")
            dup = sorted({r for r in self.robots if self.robots.count(r) > 1})
            if dup:
                errors.append(f"robots: listed twice: {dup}")
        if self.algo and self.algo not in ALGOS:
            errors.append(f"algo: unknown algorithm {self.algo!r}; choose from {', '.join(ALGOS)}")
        algo = self.algo or default_algo(self.family)
        if algo in GOAL_ALGOS and self.family not in GOAL_FAMILIES:
            errors.append(
                f"algo: {algo!r} needs a goal-conditioned family ({', '.join(GOAL_FAMILIES)}); "
                f"family {self.family!r} has no goals to relabel"
            )
        if algo in DIFF_ALGOS:
            if self.family not in DIFF_FAMILIES:
                errors.append(
                    f"algo: {algo!r} trains through the differentiable warp backend, which "
                    f"steps the {' and '.join(DIFF_FAMILIES)} families; family "
                    f"{self.family!r} is not among them (use --algo sac or ppo)"
                )
            if self.backend not in (None, "warp"):
                errors.append(
                    f"backend: {algo!r} needs the differentiable 'warp' backend, got "
                    f"{self.backend!r} (mjwarp and mujoco have no gradients)"
                )
            if _DEVICE_RE.match(self.device) and self.device != "cpu":
                errors.append(
                    f"device: {algo!r} runs on the CPU only (the Warp rollout tensors live "
                    f"there), got {self.device!r}"
                )
        if self.policy not in POLICIES:
            errors.append(
                f"policy: unknown architecture {self.policy!r}; choose from {', '.join(POLICIES)}"
            )
        if not 0 <= self.seed <= MAX_SEED:
            errors.append(f"seed: must be >= 0 and <= {MAX_SEED}, got {self.seed}")
        if self.total_steps is not None and self.total_steps < 1:
            errors.append(f"total_steps: must be >= 1, got {self.total_steps}")
        if self.time_limit_s is not None and not (self.time_limit_s > 0):
            errors.append(f"time_limit_s: must be > 0, got {self.time_limit_s}")
        if self.worlds_per_robot < 1:
            errors.append(f"worlds_per_robot: must be >= 1, got {self.worlds_per_robot}")
        if self.threads is not None and self.threads < 1:
            errors.append(f"threads: must be >= 1, got {self.threads}")
        if not _DEVICE_RE.match(self.device):
            errors.append(f"device: {self.device!r} is not a device; use 'cpu', 'cuda' or 'cuda:N'")
        if not self.out.strip():
            errors.append("out: the run directory must not be empty")
        if self.backend is not None and self.backend not in BACKENDS:
            errors.append(f"backend: unknown backend {self.backend!r}; choose from "
                          f"{', '.join(BACKENDS)} (or leave unset)")
        from kinematics.features import FEATURE_SETS

        known_feats = FEATURE_SETS.get(self.family, {})
        if self.features not in known_feats:
            errors.append(f"features: no feature set {self.features!r} for family "
                          f"{self.family!r}; choose from {', '.join(known_feats)}")
        errors += _task_problems(self.family, self.task)
        if algo in ALGOS:
            errors += _hparam_problems(algo, self.hparams)
        bad_roles = sorted(set(self.net) - {"policy", "value", "q"})
        if bad_roles:
            errors.append(f"net: unknown roles {bad_roles}; use 'policy', 'value', 'q'")
        for role, kw in self.net.items():
            if not isinstance(kw, dict):
                errors.append(f"net.{role}: must be a dict of keyword arguments")
        if self.checkpoint_every < 0:
            errors.append(f"checkpoint_every: must be >= 0, got {self.checkpoint_every}")
        bad_fmt = sorted(set(self.log_formats) - {"csv", "tensorboard"})
        if bad_fmt:
            errors.append(f"log_formats: unknown {bad_fmt}; use 'csv', 'tensorboard'")
        bad_split = sorted(set(self.eval_splits) - set(SPLITS))
        if bad_split:
            errors.append(f"eval_splits: unknown {bad_split}; use {', '.join(SPLITS)}")
        if not 1 <= self.eval_episodes <= MAX_EVAL_EPISODES:
            errors.append(f"eval_episodes: must be >= 1 and <= {MAX_EVAL_EPISODES}, got "
                          f"{self.eval_episodes}")
        if not 0 <= self.eval_seed <= MAX_SEED:
            errors.append(f"eval_seed: must be >= 0 and <= {MAX_SEED}, got {self.eval_seed}")
        return errors

    def resolved(self) -> TrainConfig:
        """Validate, then fill every "resolve" default: robots (training split), algo (the
        paper's), total_steps (the paper's budget), hparams (all fields of the algorithm's
        config, paper values where not overridden), name (the run directory's)."""
        self.validate()
        from casnet_warp.envs.tasks import make_task
        robots = tuple(self.robots) if self.robots else tuple(registry.names(self.family, "train"))
        algo = self.algo or default_algo(self.family)
        # model-based runs differentiate through the simulator: warp for every family
        backend = self.backend or ("warp" if algo in DIFF_ALGOS else None)
        cls = algo_config_class(algo)
        hp = dataclasses.asdict(cls(**_hparam_values(cls, self.hparams)))
        task = make_task(self.family, **self.task)
        total = self.total_steps
        if total is None:
            total = paper_total_steps(algo, len(robots), task.max_steps)
        return dataclasses.replace(
            self,
            robots=robots,
            algo=algo,
            backend=backend,
            total_steps=int(total),
            hparams=_json_value(hp),
            name=self.run_name,
            log_formats=tuple(self.log_formats),
            eval_splits=tuple(self.eval_splits),
        )

    def update_threads(self) -> int:
        """Torch threads of the update phase (``threads``, or its default for the algorithm)."""
        if self.threads is not None:
            return int(self.threads)
        env = os.environ.get(THREADS_ENV, "").strip()
        if env:
            try:
                n = int(env)
            except ValueError:
                n = 0
            if n < 1:
                raise ConfigError(f"{THREADS_ENV}={env!r}: expected a whole number >= 1")
            return n
        return 1

    def algo_config(self) -> Any:
        """The algorithm's hyperparameter dataclass instance (paper defaults + ``hparams``)."""
        algo = self.algo or default_algo(self.family)
        cls = algo_config_class(algo)
        return cls(**_hparam_values(cls, self.hparams))

    def training_identity(self) -> dict:
        """Fields that must agree between a run and its resumption (everything that changes
        what is learned; not the budget, device, output or evaluation settings)."""
        d = self.resolved().to_dict()
        keep = ("family", "robots", "algo", "policy", "seed", "worlds_per_robot", "backend",
                "features", "task", "hparams", "net")
        return {k: d[k] for k in keep}


_TUPLE_FIELDS = ("robots", "log_formats", "eval_splits")

_FIELD_TYPES: dict[str, tuple] = {
    "family": (str,),
    "robots": (tuple, list, type(None)),
    "algo": (str,),
    "policy": (str,),
    "seed": (int,),
    "total_steps": (int, type(None)),
    "time_limit_s": (int, float, type(None)),
    "worlds_per_robot": (int,),
    "device": (str,),
    "threads": (int, type(None)),
    "out": (str,),
    "name": (str,),
    "backend": (str, type(None)),
    "features": (str,),
    "task": (dict,),
    "hparams": (dict,),
    "net": (dict,),
    "checkpoint_every": (int,),
    "log_formats": (tuple, list),
    "eval_splits": (tuple, list),
    "eval_episodes": (int,),
    "eval_seed": (int,),
    "save_representations": (bool,),
}


THREADS_ENV = "CASNET_WARP_THREADS"
"""Environment variable: the update threads of runs whose config leaves ``threads`` unset."""


def available_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _type_error(name: str, v: Any) -> str | None:
    want = _FIELD_TYPES.get(name)
    if want is None:
        return None
    # bool is an int subclass; a bool where a count is wanted is a mistake.
    if isinstance(v, bool) and bool not in want:
        return f"{name}: expected {_type_names(want)}, got a boolean ({v})"
    if not isinstance(v, want):
        return f"{name}: expected {_type_names(want)}, got {type(v).__name__} ({v!r})"
    if isinstance(v, float) and not math.isfinite(v):
        return f"{name}: must be finite, got {v}"
    if name in _TUPLE_FIELDS and v is not None and not all(isinstance(x, str) for x in v):
        return f"{name}: expected a list of strings, got {v!r}"
    return None


def _type_names(types: tuple) -> str:
    names = {tuple: "a list", list: "a list", type(None): "null", int: "an integer",
             float: "a number", str: "a string", dict: "an object", bool: "true/false"}
    return " or ".join(dict.fromkeys(names.get(t, t.__name__) for t in types))


def _hparam_values(cls: type, overrides: dict) -> dict:
    """Overrides converted to the dataclass's field types (lists -> tuples)."""
    out = {}
    defaults = {f.name: f.default for f in dataclasses.fields(cls)}
    for k, v in overrides.items():
        if isinstance(v, list) and (isinstance(defaults.get(k), tuple) or defaults.get(k) is None):
            v = tuple(v)
        out[k] = v
    return out


# Ranges of the algorithms' hyperparameters by field name (the same name means the same thing
# in every algorithm): (low, low inclusive, high, high inclusive); None: unbounded. A value
# outside fails at once with this message, not minutes later as a ZeroDivisionError or NaNs.
_POS_INT = (1, True, None, False)
_NONNEG = (0, True, None, False)
_POS = (0, False, None, False)
_UNIT = (0, True, 1, True)
_HPARAM_RANGES: dict[str, tuple] = {
    **dict.fromkeys(
        ("n_steps", "n_epochs", "n_minibatches", "buffer_size", "batch_size", "train_freq",
         "gradient_steps", "steps_per_iteration", "episode_steps", "updates_per_episode",
         "target_update_every", "buffer_episodes",
         "episodes_per_iteration", "critic_iterations", "critic_minibatches"), _POS_INT),
    **dict.fromkeys(("learning_starts", "replay_k", "horizon", "vf_coef", "ent_coef", "alpha",
                     "noise_eps", "action_l2", "updates_per_step", "updates_per_episode",
                     "updates_per_env_step", "updates_per_world_episode"), _NONNEG),
    **dict.fromkeys(("lr", "lr_actor", "lr_critic", "actor_lr", "critic_lr", "clip_range",
                     "clip_range_vf", "max_grad_norm", "adam_eps", "obs_clip", "target_kl",
                     "target_clip", "reward_scale"), _POS),
    "gamma": (0, False, 1, True),
    "tau": (0, False, 1, True),
    "polyak": (0, True, 1, False),
    **dict.fromkeys(("gae_lambda", "td_lambda", "random_eps", "target_critic_alpha"), _UNIT),
}


def _range_problem(name: str, v: Any) -> str | None:
    rng = _HPARAM_RANGES.get(name)
    if rng is None or isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    lo, lo_in, hi, hi_in = rng
    ok = (lo is None or (v >= lo if lo_in else v > lo)) and (
        hi is None or (v <= hi if hi_in else v < hi))
    if ok:
        return None
    if hi is None:
        want = f"{'>=' if lo_in else '>'} {lo}"
    else:
        want = f"in {'[' if lo_in else '('}{lo}, {hi}{']' if hi_in else ')'}"
    return f"hparams.{name}: must be {want}, got {v!r}"


def _hparam_problems(algo: str, hparams: dict) -> list[str]:
    cls = algo_config_class(algo)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    errors = []
    for k, v in hparams.items():
        if k not in fields:
            close = difflib.get_close_matches(str(k), list(fields), n=3, cutoff=0.5)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            errors.append(
                f"hparams: {algo} has no hyperparameter {k!r}{hint}; known: {', '.join(fields)}"
            )
            continue
        default = fields[k].default
        if v is None:
            continue
        if default is dataclasses.MISSING or default is None:
            if k in _HPARAM_RANGES and (isinstance(v, bool) or not isinstance(v, (int, float))
                                        or not math.isfinite(v)):
                errors.append(f"hparams.{k}: expected a number or null, got {v!r}")
            elif _range_problem(k, v):
                errors.append(_range_problem(k, v))
            continue
        if isinstance(default, bool):
            ok = isinstance(v, bool)
        elif isinstance(default, int):
            ok = isinstance(v, int) and not isinstance(v, bool)
        elif isinstance(default, float):
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        elif isinstance(default, str):
            # a str default may stand for a computed tuple (DDPG's target_clip="reward_range")
            ok = isinstance(v, str) or ("tuple" in str(fields[k].type)
                                        and isinstance(v, (list, tuple)))
        elif isinstance(default, tuple):
            ok = isinstance(v, (list, tuple))
        else:
            ok = True
        if not ok:
            errors.append(
                f"hparams.{k}: expected {type(default).__name__} like the default "
                f"{default!r}, got {v!r}"
            )
            continue
        err = _range_problem(k, v)
        if err:
            errors.append(err)
        choices = getattr(cls, "CHOICES", {}).get(k)
        if choices is not None and v not in choices:
            errors.append(f"hparams.{k}: must be one of {', '.join(map(repr, choices))}, got "
                          f"{v!r}")
    return errors


def _task_problems(family: str, task: dict) -> list[str]:
    from casnet_warp.envs.tasks import make_task

    try:
        make_task(family, **task)
    except TypeError as exc:
        return [f"task: {exc}"]
    except (ValueError, KeyError) as exc:
        return [f"task: {exc}"]
    return []
