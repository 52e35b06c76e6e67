"""Environments: the family vector env (CASNET training), a gymnasium env per robot, tasks,
and a Stable-Baselines3 adapter; the env protocol the learners train on (``protocol``:
``VecEnvLike``), the differentiable Warp tasks SHAC trains through (``diffenv``) and a tiny
pure-torch chain reacher for learning tests (``toy``).

Importing this package registers ``"casnet_warp/<robot name>"`` with gymnasium for every robot
of :mod:`robots.registry` (e.g. ``"casnet_warp/Reacher-v21"``, ``"casnet_warp/Hexapod-v26"``,
``"casnet_warp/Manipulator-v5-00"``); an env is only built when it is made. gymnasium reads
``-v21`` as a version number and warns that ``Reacher-v10`` is "out of date" (v62 exists):
here the suffix is the paper's robot number, not a version, and :func:`make` silences that one
warning.

    >>> import casnet_warp.envs as envs
    >>> env = envs.make("casnet_warp/Reacher-v21")                      # gymnasium.Env
    >>> vec = envs.FamilyVecEnv(["Reacher-v10", "Reacher-v20"], 64)   # CASNET training
"""

from __future__ import annotations

import warnings

import gymnasium

from casnet_warp.envs.protocol import GoalVecEnvLike, VecEnvLike
from casnet_warp.envs.single import CasnetEnv
from casnet_warp.envs.tasks import (
    CrawlerTask,
    ManipulatorTask,
    ReacherTask,
    Task,
    make_task,
)
from casnet_warp.envs.vector import FamilyVecEnv

__all__ = [
    "CasnetEnv",
    "FamilyVecEnv",
    "VecEnvLike",
    "GoalVecEnvLike",
    "Task",
    "ReacherTask",
    "CrawlerTask",
    "ManipulatorTask",
    "make_task",
    "make",
    "env_id",
    "register_envs",
    "NAMESPACE",
]

NAMESPACE = "casnet_warp"
ENTRY_POINT = "casnet_warp.envs.single:CasnetEnv"


def env_id(robot_name: str) -> str:
    """The gymnasium id of a registered robot, ``"casnet_warp/<name>"``."""
    return f"{NAMESPACE}/{robot_name}"


def register_envs() -> list[str]:
    """Register every robot of the registry with gymnasium (idempotent); returns the ids."""
    from robots import registry

    ids = []
    for name in registry.names():
        eid = env_id(name)
        if eid not in gymnasium.registry:
            # No TimeLimit: the env truncates at its task's max_steps itself, exactly as the
            # vector env does.
            gymnasium.register(id=eid, entry_point=ENTRY_POINT, kwargs={"robot": name})
        ids.append(eid)
    return ids


def make(id_or_name: str, **kwargs) -> gymnasium.Env:
    """``gymnasium.make`` for a casnet_warp id or a bare robot name, without gymnasium's
    version warning (the ``-vNN`` suffix is a robot number)."""
    eid = id_or_name if "/" in id_or_name else env_id(id_or_name)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*is out of date.*")
        return gymnasium.make(eid, **kwargs)


register_envs()
