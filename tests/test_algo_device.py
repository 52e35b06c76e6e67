"""Device placement and the public inference API of the algorithms: every parameter, optimizer
state tensor, buffer, normaliser statistic and the sampling generator lives on the requested
device; checkpoints load onto another device; a CUDA device on a machine without one is a clear
error; ``predict`` widens for bigger robots; ``represent`` gives the actor's representation; the
Logger writes ``time/steps`` and appends on resume."""

from __future__ import annotations

import csv

import pytest
import torch
from support import FAM2
from support import SMALL_NETS as SMALL

from casnet_warp.algos.ddpg_her import DDPGHER, DDPGHERConfig
from casnet_warp.algos.logger import Logger
from casnet_warp.algos.ppo import PPO, PPOConfig
from casnet_warp.algos.sac import SAC, SACConfig
from casnet_warp.algos.utils import resolve_device
from casnet_warp.envs.toy import ChainReacher

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def make(name: str, device: str, arch: str = "casnet"):
    if name == "ppo":
        env = ChainReacher(FAM2, envs_per_robot=2, episode_steps=6)
        cfg = PPOConfig(n_steps=5, n_epochs=1, n_minibatches=2)
        kw = SMALL if arch == "casnet" else None
        return PPO(env, arch=arch, net_kwargs=kw, config=cfg, seed=0, device=device)
    if name == "sac":
        env = ChainReacher(FAM2, envs_per_robot=2, episode_steps=6)
        cfg = SACConfig(batch_size=8, learning_starts=8, steps_per_iteration=5,
                        learn_alpha=True, normalize_obs=True)
        return SAC(env, arch=arch, net_kwargs=SMALL, config=cfg, seed=0, device=device)
    env = ChainReacher(FAM2, envs_per_robot=2, episode_steps=5, sparse=True)
    cfg = DDPGHERConfig(episode_steps=5, updates_per_world_episode=0.5, batch_size=8)
    return DDPGHER(env, arch=arch, net_kwargs=SMALL, config=cfg, seed=0, device=device)


def state_tensors(algo) -> dict[str, torch.Tensor]:
    """Every tensor of the algorithm's state, by name."""
    out = {}
    for n, m in algo._modules().items():
        out.update({f"net/{n}/{k}": v for k, v in m.state_dict().items()})
    for n, opt in algo._optimizers().items():
        for pid, st in opt.state.items():
            for k, v in st.items():
                # Adam keeps its step counter on the CPU by design (not capturable)
                if torch.is_tensor(v) and k != "step":
                    out[f"optim/{n}/{id(pid)}/{k}"] = v
    out.update({f"extra/{k}": v for k, v in algo._extra_tensors().items()
                if not k.startswith("algo/")})
    buf = getattr(algo, "buffer", None)
    if buf is not None:
        out.update({f"buffer/{k}": v for k, v in buf.data.items()})
    out["env_robot"] = algo.env_robot
    for f in ("link", "n_links", "limb", "n_limbs", "external"):
        out[f"last_obs/{f}"] = getattr(algo._last_obs, f)
    return out


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("name", ["ppo", "sac", "ddpg"])
def test_state_lives_on_the_device(name, device, tmp_path):
    algo = make(name, device)
    algo.learn(20)
    dev = torch.device(device)
    t = state_tensors(algo)
    assert any(k.startswith("optim/") for k in t)  # the optimizers took steps
    if name != "ppo":
        assert any(k.startswith("buffer/") for k in t)
    wrong = {k: str(v.device) for k, v in t.items() if v.device.type != dev.type}
    assert not wrong
    assert algo.generator.device.type == dev.type
    # actions come back on the device of the observations given
    obs = algo.env.reset(seed=3)
    a = algo.predict(obs, deterministic=False)
    assert a.device == obs.link.device and a.shape == (4, 2)

    # saved as CPU tensors, loaded with a map onto the CPU: same weights, same actions
    algo.save(tmp_path / "ck")
    cls = type(algo)
    back = cls.load(tmp_path / "ck", device="cpu")
    for n, m in algo._modules().items():
        for k, v in m.state_dict().items():
            w = back._modules()[n].state_dict()[k]
            assert w.device.type == "cpu" and torch.equal(w, v.cpu()), (n, k)
    torch.testing.assert_close(back.predict(obs), algo.predict(obs).cpu())
    assert back.exact_resume == (dev.type == "cpu")


def test_cpu_resume_keeps_the_generator_stream(tmp_path):
    algo = make("sac", "cpu")
    algo.learn(20)
    algo.save(tmp_path / "ck")
    back = SAC.load(tmp_path / "ck", env=ChainReacher(FAM2, envs_per_robot=2, episode_steps=6))
    assert back.device == torch.device("cpu") and back.exact_resume
    assert torch.equal(back.generator.get_state(), algo.generator.get_state())


def test_cuda_without_cuda_is_a_clear_error():
    if torch.cuda.is_available():
        with pytest.raises(ValueError, match="does not exist"):
            make("ppo", f"cuda:{torch.cuda.device_count()}")
    else:
        with pytest.raises(ValueError, match="'cuda'.*CUDA is not available"):
            make("ppo", "cuda")
        with pytest.raises(ValueError, match="CUDA is not available"):
            resolve_device(torch.device("cuda:0"))
    with pytest.raises(ValueError, match="not a torch device"):
        resolve_device("gpu")


def test_predict_widens_for_bigger_robots_and_baselines_refuse():
    algo = make("ppo", "cpu")
    big = ChainReacher({"chain4": [0.2] * 4}, envs_per_robot=2)
    obs = big.reset(seed=0)
    a = algo.predict(obs, robot=torch.zeros(2, dtype=torch.long))
    assert a.shape == (2, 4)
    # the same actions as the CASNET network computes for width 4 on normalised observations
    mean, _ = algo.policy(algo.normalizer.normalize(obs), None, 4)
    torch.testing.assert_close(a, mean.clamp(-1, 1))
    # a width above the robots' pads; below them is refused
    assert algo.predict(obs, num_actions=6).shape == (2, 6)
    with pytest.raises(ValueError, match="fewer than the 4 actuators"):
        algo.predict(obs, num_actions=3)

    mlp = make("ppo", "cpu", arch="expert")
    with pytest.raises(ValueError, match="at most 2 actuators"):
        mlp.predict(obs, robot=torch.zeros(2, dtype=torch.long))
    small = ChainReacher({"chain1": [0.9]}, envs_per_robot=2).reset(seed=0)
    wide = mlp.predict(small, robot=torch.zeros(2, dtype=torch.long), num_actions=4)
    assert wide.shape == (2, 4) and bool((wide[:, 2:] == 0).all())
    torch.testing.assert_close(
        wide[:, :2], mlp.predict(small, robot=torch.zeros(2, dtype=torch.long))
    )


@pytest.mark.parametrize("name", ["ppo", "sac", "ddpg"])
def test_represent(name):
    algo = make(name, "cpu")
    obs = algo.env.reset(seed=1)
    rep = algo.represent(obs)
    B, L, K, _ = obs.link.shape
    actor = algo.policy if name == "ppo" else algo.actor
    ref = actor.encoder(algo.normalizer.normalize(obs))
    assert rep["robot"].shape == (B, 16) and rep["link_hidden"].shape == (B, L, K, 16)
    torch.testing.assert_close(rep["robot"], ref["robot"])
    torch.testing.assert_close(rep["link_hidden"], ref["link_hidden"])
    # padded links hold exact zeros (chain1 has one link, chain2 two)
    assert bool((rep["link_hidden"][0, 0, 1:] == 0).all())
    assert bool((rep["link_hidden"][2, 0, :2] != 0).any())


def test_represent_refuses_mlp_without_representation():
    with pytest.raises(ValueError, match="'expert' MLP baseline"):
        make("ppo", "cpu", arch="expert").represent(ChainReacher(FAM2, 2).reset(seed=0))
    hcp_i = make("ppo", "cpu", arch="hcp_i")
    obs = hcp_i.env.reset(seed=0)
    rep = hcp_i.represent(obs)
    torch.testing.assert_close(rep["robot"], hcp_i.policy.backbone.embedding(hcp_i.env_robot))


def test_logger_time_steps_and_resume_appends(tmp_path):
    log = Logger(tmp_path, formats=("csv",))
    for step in (10, 20, 30):
        log.record("train/x", step / 10)
        log.dump(step)
    log.close()
    rows = list(csv.DictReader(open(tmp_path / "progress.csv")))
    assert [float(r["time/steps"]) for r in rows] == [10, 20, 30]
    elapsed = float(rows[1]["time/elapsed_s"])

    # resumed from a checkpoint at step 20: the row of step 30 goes, new rows are appended
    log = Logger(tmp_path, formats=("csv",), resume_step=20)
    log.record("train/x", 9.0)
    log.record("train/new", 1.0)
    log.dump(30)
    log.close()
    rows = list(csv.DictReader(open(tmp_path / "progress.csv")))
    assert [float(r["step"]) for r in rows] == [10, 20, 30]
    assert [r["train/x"] for r in rows] == ["1.0", "2.0", "9.0"]
    assert rows[0]["train/new"] == "" and rows[2]["train/new"] == "1.0"
    assert float(rows[2]["time/elapsed_s"]) >= elapsed

    # a logger that does not resume starts a new file
    log = Logger(tmp_path, formats=("csv",))
    log.record("train/x", 5.0)
    log.dump(1)
    log.close()
    rows = list(csv.DictReader(open(tmp_path / "progress.csv")))
    assert len(rows) == 1 and rows[0]["time/steps"] == "1.0"
