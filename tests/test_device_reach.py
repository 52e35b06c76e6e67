"""``casnet-warp train --device D`` hands ``D`` to every component of a run, checked on the CPU:
the vector env (observations, kinematics), the algorithm (networks, optimisers, replay, the
sampling generator) and the replay buffer are each *given* the device (spies on their
constructors record the argument, so a component left on its default is caught even where the
default is the same device), and the tensors they hold live there. The simulator is given
``runs.PHYSICS_DEVICE`` explicitly (the CPU, see ``casnet_warp.runs.make_env``). A device name
that is not a device, or a CUDA device on a machine without one, is refused before anything is
built, with a message naming it."""

from __future__ import annotations

import functools

import pytest
import torch
from support import cli_run

from casnet_warp import runs
from casnet_warp.algos import buffers
from casnet_warp.algos.base import Algorithm
from casnet_warp.algos.sac import SAC
from casnet_warp.envs import vector

NOT_GIVEN = "<not given>"
SAC_TINY = ["--family", "reacher", "--algo", "sac", "--policy", "casnet", "--backend", "warp",
            "--robots", "Reacher-v20", "--worlds", "2", "--steps", "40", "--task", "max_steps=10",
            "--set", "learning_starts=16", "--set", "batch_size=8",
            "--set", "steps_per_iteration=5", "--eval-splits", "none", "--no-progress"]


def _spy(monkeypatch, owner, name, record, key, pos=None):
    """Wrap ``owner.name`` so every call records its ``device`` argument under ``key``."""
    orig = getattr(owner, name)

    @functools.wraps(orig)  # keeps the signature that runs.device_kwargs inspects
    def wrapper(*args, **kwargs):
        dev = kwargs.get("device", NOT_GIVEN)
        if dev is NOT_GIVEN and pos is not None and len(args) > pos:
            dev = args[pos]
        record.setdefault(key, []).append(str(dev))
        return orig(*args, **kwargs)

    monkeypatch.setattr(owner, name, wrapper)


@pytest.fixture
def spied(monkeypatch):
    got: dict[str, list[str]] = {}
    held = {}
    _spy(monkeypatch, vector, "make_simulator", got, "simulator")
    _spy(monkeypatch, vector.FamilyVecEnv, "__init__", got, "env")
    # ReplayBuffer(self, capacity, action_dim, device)
    _spy(monkeypatch, buffers.ReplayBuffer, "__init__", got, "replay", pos=3)
    # Algorithm(self, env, arch, net_kwargs, config, seed, logger, device)
    _spy(monkeypatch, Algorithm, "__init__", got, "algorithm", pos=7)
    learn = SAC.learn

    def keep(self, *args, **kwargs):
        held["algo"] = self
        return learn(self, *args, **kwargs)

    monkeypatch.setattr(SAC, "learn", keep)
    return got, held


def test_device_reaches_every_component(spied, capsys, tmp_path):
    got, held = spied
    rc, _, err = cli_run(capsys, "train", "--out", str(tmp_path / "r"), "--device", "cpu",
                         *SAC_TINY)
    assert rc == 0, err
    assert got["env"] == ["cpu"]
    assert got["algorithm"] == ["cpu"]
    assert got["replay"] == ["cpu"]
    assert got["simulator"] == [runs.PHYSICS_DEVICE] == ["cpu"]

    algo = held["algo"]
    assert algo.n_updates > 0  # the replay was sampled and the networks stepped
    dev = torch.device("cpu")
    env = algo.env
    assert env.device == dev and env.sim.wp_device == "cpu" and env.sim.qpos.device == dev
    obs = algo._last_obs
    assert {t.device for t in (obs.link, obs.n_links, obs.limb, obs.n_limbs, obs.external)} \
        == {dev}
    assert algo.buffer.device == dev and algo.buffer.data
    assert {v.device for v in algo.buffer.data.values()} == {dev}
    for name, mod in algo._modules().items():
        assert {p.device for p in mod.state_dict().values()} == {dev}, name
    for name, opt in algo._optimizers().items():
        assert opt.state or name == "alpha", name  # alpha is fixed unless learn_alpha
        for st in opt.state.values():
            assert {v.device for k, v in st.items() if torch.is_tensor(v) and k != "step"} \
                == {dev}, name
    assert algo.generator.device == dev


@pytest.mark.parametrize("device, needle", [
    ("gpu", "'gpu' is not a device; use 'cpu', 'cuda' or 'cuda:N'"),
    ("cuda:x", "'cuda:x' is not a device"),
])
def test_a_bad_device_name_is_refused_before_anything_is_built(spied, device, needle, capsys,
                                                                tmp_path):
    got, _ = spied
    rc, _, err = cli_run(capsys, "train", "--out", str(tmp_path / "r"), "--device", device,
                         *SAC_TINY)
    assert rc == 2 and needle in err and "Traceback" not in err
    assert got == {}  # no env, simulator, replay or network was built


@pytest.mark.skipif(torch.cuda.is_available(), reason="a machine without CUDA")
def test_cuda_without_cuda_is_refused_before_anything_is_built(spied, capsys, tmp_path):
    got, _ = spied
    rc, _, err = cli_run(capsys, "train", "--out", str(tmp_path / "r"), "--device", "cuda",
                         *SAC_TINY)
    assert rc == 2 and "'cuda'" in err and "no CUDA device" in err and "Traceback" not in err
    assert got == {}
