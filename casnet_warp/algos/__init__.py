"""Learning algorithms on a family vector env (:mod:`casnet_warp.envs.protocol`).

One module per algorithm; the machinery they share is split by concept, as Stable-Baselines3
splits its ``common/``:

- ``ppo``, ``sac``, ``ddpg_her``, ``shac`` (SHAC and APG): config dataclass, pure loss
  functions, the ``Algorithm`` subclass;
- ``base``: ``Algorithm`` (env bookkeeping, ``learn`` loop, ``predict``, save / load, and the
  hooks every learner shares: normaliser, episode tracker, loss reduction);
- ``buffers``, ``her``: replay storage of transitions (SAC) and of episodes with hindsight
  relabelling (DDPG+HER); ``gae``: advantage estimation (PPO);
- ``normalize``: running observation normalisation; ``episodes``: per-world episode returns,
  summarised per robot; ``logger``: namespaced scalars to CSV / TensorBoard;
- ``checkpoint``: the checkpoint format (safetensors + verified JSON manifest) and the state
  it saves;
- ``obs``: CascadeObs batch helpers; ``updates``: per-robot loss reduction, Polyak averaging,
  update-to-data schedules; ``utils``: devices, seeding, torch threads.

The environments the learners are tested on live in :mod:`casnet_warp.envs` (``toy``: the
pure-torch chain reacher; ``diffenv``: the differentiable Warp tasks SHAC trains on).
"""
