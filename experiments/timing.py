"""Where the training time goes: a few iterations of one job's algorithm with timers around its
parts.

Parts (seconds, exclusive: a part called inside another counts for the outer one only):

- ``sim``: the physics backend's ``step`` (``FamilyVecEnv.sim.step``);
- ``observations``: building the cascade observations (``FamilyVecEnv.builder.build``);
- ``forward_act``: network forward passes without gradients (acting in the rollout, targets);
- ``forward_grad``: network forward passes that build a graph (the losses);
- ``backward``: ``torch.autograd.backward`` (``loss.backward()``);
- ``optimizer``: the optimisers' ``step``;
- ``other``: the rest of the iterations' wall time (rewards, resets, GAE, replay sampling,
  normaliser updates, logging).

The env and the algorithm are built as ``casnet_warp.api.train`` builds them, nothing is
written, and the warm-up iterations (random-action ``learning_starts`` of SAC, the first
iteration's one-off costs) are not timed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import ExitStack, contextmanager
from typing import Any

__all__ = ["profile_training", "PARTS"]

PARTS = ("sim", "observations", "forward_act", "forward_grad", "backward", "optimizer", "other")


class _Timers:
    def __init__(self) -> None:
        self.t = dict.fromkeys(PARTS, 0.0)
        self.active = False

    def wrap(self, fn: Callable, part: str | Callable[[], str]) -> Callable:
        def timed(*args: Any, **kwargs: Any) -> Any:
            if self.active:
                return fn(*args, **kwargs)
            self.active = True
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                name = part() if callable(part) else part
                self.t[name] += time.perf_counter() - t0
                self.active = False

        return timed


@contextmanager
def _patched(obj: Any, name: str, new: Any):
    had = name in vars(obj) if hasattr(obj, "__dict__") else False
    old = getattr(obj, name)
    setattr(obj, name, new)
    try:
        yield
    finally:
        if had:
            setattr(obj, name, old)
        else:
            try:
                delattr(obj, name)
            except AttributeError:
                setattr(obj, name, old)


def profile_training(config: dict, iterations: int = 3, warmup: int = 1) -> dict:
    """Time ``iterations`` training iterations of the run ``config`` (a TrainConfig dict).

    Returns a dict: ``seconds`` (part -> s), ``fractions`` (part -> share of the total),
    ``total_s``, ``steps`` (env steps in the timed iterations), ``steps_per_s``,
    ``iterations``, ``algo``, ``policy``, ``num_envs``.
    """
    import torch

    from casnet_warp.api import make_env
    from casnet_warp.config import TrainConfig, algorithm_class

    cfg = TrainConfig.from_dict({**config, "out": "unused"}).resolved()
    torch.set_num_threads(1)  # rollouts; updates: cfg.update_threads()
    env = make_env(cfg, cfg.robots, cfg.worlds_per_robot)
    try:
        algo_cls = algorithm_class(cfg.algo)
        algo = algo_cls(env, cfg.policy, cfg.net, cfg.algo_config(), cfg.seed, None)
        algo.update_threads = cfg.update_threads()
        starts = int(getattr(algo.config, "learning_starts", 0) or 0)
        done = 0
        while done < warmup or algo.num_steps <= starts:
            algo._iteration()
            done += 1
        timers = _Timers()
        with ExitStack() as stack:
            sim = env.sim
            stack.enter_context(_patched(sim, "step", timers.wrap(sim.step, "sim")))
            b = env.builder
            stack.enter_context(_patched(b, "build", timers.wrap(b.build, "observations")))
            for m in algo._modules().values():
                part = lambda: "forward_grad" if torch.is_grad_enabled() else "forward_act"  # noqa: E731
                stack.enter_context(_patched(m, "forward", timers.wrap(m.forward, part)))
            for opt in algo._optimizers().values():
                stack.enter_context(_patched(opt, "step", timers.wrap(opt.step, "optimizer")))
            stack.enter_context(_patched(torch.autograd, "backward",
                                         timers.wrap(torch.autograd.backward, "backward")))
            steps0 = algo.num_steps
            t0 = time.perf_counter()
            for _ in range(int(iterations)):
                algo._iteration()
                algo.iteration += 1
            total = time.perf_counter() - t0
            steps = algo.num_steps - steps0
    finally:
        env.close()
    sec = dict(timers.t)
    sec["other"] = max(0.0, total - sum(v for k, v in sec.items() if k != "other"))
    return {
        "algo": cfg.algo,
        "policy": cfg.policy,
        "num_envs": int(env.num_envs),
        "iterations": int(iterations),
        "steps": int(steps),
        "total_s": total,
        "steps_per_s": steps / max(total, 1e-9),
        "seconds": sec,
        "fractions": {k: v / max(total, 1e-9) for k, v in sec.items()},
    }
