"""Morphology identification: recordings from MuJoCo C (an independent simulator), fitted
through the Warp backend from a start 25 % off; the truth is the registry robot's values.

Tolerances are the acceptance criteria (link lengths within 2 %, damping within 10 %; gear
within 2 % too); the measured errors are far smaller (docs/model_based.md).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from casnet_warp.identify import (
    Trajectory,
    add_noise,
    capsule_links,
    evaluate_with_morphology,
    identify,
    load_trajectory,
    perturb_robot,
    record_trajectory,
    robot_params,
    save_trajectory,
    with_params,
)
from robots import registry

LENGTH_TOL, DAMPING_TOL, GEAR_TOL = 0.02, 0.10, 0.02


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def check_recovered(res, true):
    err = res.errors(true)
    assert err["length"].max() < LENGTH_TOL, err
    assert err["damping"].max() < DAMPING_TOL, err
    assert err["gear"].max() < GEAR_TOL, err
    start = {k: np.abs(v - robot_params(true)[k]) / robot_params(true)[k]
             for k, v in res.initial.items()}
    for k in ("length", "damping", "gear"):
        np.testing.assert_allclose(start[k], 0.25, rtol=1e-9)  # really started 25 % off


def test_identifies_held_out_reacher_from_one_second():
    true = registry.get("Reacher-v21")
    assert true.split == "test"
    traj = record_trajectory(true, seconds=1.0, seed=3)
    assert traj.duration == pytest.approx(1.0)
    res = identify(perturb_robot(true, 0.25, seed=1), traj, steps=14)
    check_recovered(res, true)
    assert res.loss_final < 1e-6 * res.loss_initial
    assert res.free_run_rmse_final < 1e-3 * res.free_run_rmse_initial


def test_identifies_held_out_manipulator_from_one_second():
    true = registry.get("Manipulator-v5-80")
    assert true.split == "test"
    traj = record_trajectory(true, seconds=1.0, seed=3)
    res = identify(perturb_robot(true, 0.25, seed=2), traj, steps=14)
    check_recovered(res, true)
    # friction loss is not identified: it stays the topology robot's
    assert [lk.joint.frictionloss for lk in res.robot.links] == \
        [lk.joint.frictionloss for lk in true.links]


def test_lengths_need_sites_and_topology_must_match():
    true = registry.get("Reacher-v10")
    traj = record_trajectory(true, seconds=0.2, sites=False)
    with pytest.raises(ValueError, match="not identifiable from joint data alone"):
        identify(true, traj)
    # damping and gear alone are fine without sites
    res = identify(perturb_robot(true, 0.25, params=("damping", "gear")), traj,
                   params=("damping", "gear"), steps=6)
    assert res.errors(true)["damping"].max() < 1e-6
    # on noisy data the errors are of the size of the reported standard errors
    noisy = add_noise(traj, seed=1)
    res = identify(perturb_robot(true, 0.25, params=("damping", "gear")), noisy,
                   params=("damping", "gear"), steps=10)
    for k, e in res.errors(true).items():
        assert np.all(np.isfinite(res.std_error[k])) and np.all(res.std_error[k] > 0), k
        assert np.all(e < 4 * res.std_error[k] + 1e-9), (k, e, res.std_error[k])
    with pytest.raises(ValueError, match="joints"):
        identify(registry.get("Reacher-v20"), traj, params=("damping",))
    with pytest.raises(ValueError, match="params"):
        identify(true, traj, params=("mass",))
    with pytest.raises(ValueError, match="method"):
        identify(true, traj, params=("damping",), method="newton")


def test_trajectory_round_trip_and_bad_files(tmp_path):
    true = registry.get("Reacher-v20")
    traj = record_trajectory(true, seconds=0.1, seed=5)
    p = save_trajectory(traj, tmp_path / "t.safetensors")
    back = load_trajectory(p)
    for k in ("qpos", "qvel", "ctrl", "site_xpos"):
        assert torch.equal(getattr(back, k), getattr(traj, k)), k
    for k in ("timestep", "frame_skip", "integrator", "gravity", "robot", "meta"):
        assert getattr(back, k) == getattr(traj, k), k
    nosite = Trajectory(traj.qpos, traj.qvel, traj.ctrl, None, traj.timestep, traj.frame_skip)
    assert load_trajectory(save_trajectory(nosite, tmp_path / "n.safetensors")).site_xpos is None
    with pytest.raises(FileNotFoundError):
        load_trajectory(tmp_path / "missing.safetensors")
    (tmp_path / "junk.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(ValueError, match="not a safetensors"):
        load_trajectory(tmp_path / "junk.safetensors")
    with pytest.raises(ValueError, match="T \\+ 1"):
        Trajectory(traj.qpos[:-1], traj.qvel, traj.ctrl, None, 0.01, 2)
    with pytest.raises(ValueError, match="finite"):
        Trajectory(traj.qpos * float("nan"), traj.qvel, traj.ctrl, None, 0.01, 2)


def test_cli_identify_smoke(tmp_path, capsys):
    from casnet_warp.cli import main
    from robots.io import load_robot, save_robot

    true = registry.get("Reacher-v10")
    traj_path = save_trajectory(record_trajectory(true, seconds=0.5, seed=1),
                                tmp_path / "rec.safetensors")
    topo = save_robot(perturb_robot(true, 0.25, seed=4), tmp_path / "guess.xml")
    out = tmp_path / "ident.xml"
    rc = main(["identify", str(traj_path), "--topology", str(topo), "-o", str(out),
               "--true", "Reacher-v10", "--steps", "20"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "max error" in text and "link0" in text
    got = load_robot(out)
    assert got.links[0].length == pytest.approx(true.links[0].length, rel=LENGTH_TOL)
    report = json.loads((tmp_path / "ident.fit.json").read_text())
    assert max(report["errors_rel"]["damping"]) < DAMPING_TOL
    assert main(["identify", str(tmp_path / "nope.safetensors"), "--topology",
                 "Reacher-v10"]) == 2
    assert "not found" in capsys.readouterr().err


def test_robot_files_get_capsule_masses_back(tmp_path):
    from robots.io import load_robot, save_robot

    true = registry.get("Manipulator-v5-81")
    back = load_robot(save_robot(true, tmp_path / "arm.xml"))
    assert all(lk.inertial is not None for lk in back.links)  # readers: explicit inertials
    caps, n = capsule_links(back)
    assert n == true.dof
    for a, b in zip(caps.links, true.links, strict=True):
        assert a.inertial is None and a.density == pytest.approx(b.density, rel=1e-9)
        longer = dataclasses.replace(a, length=2 * a.length).mass_properties()
        want = dataclasses.replace(b, length=2 * b.length).mass_properties()
        assert longer.mass == pytest.approx(want.mass, rel=1e-9)  # mass follows the length
    odd = dataclasses.replace(back.links[0], inertial=dataclasses.replace(
        back.links[0].inertial, mass=2 * back.links[0].inertial.mass))
    limb = dataclasses.replace(back.limbs[0], links=(odd,) + back.limbs[0].links[1:])
    assert capsule_links(back.replace(limbs=(limb,)))[1] == true.dof - 1


def test_evaluate_with_morphology_uses_candidate_features_only():
    true = registry.get("Reacher-v20")
    other = with_params(true, length=[0.2, 0.05])

    def act(obs):
        # a fixed policy that reads the link-length feature (paper set: qpos, qvel, length)
        lengths = obs.link[:, 0, :2, 2]
        return (torch.tanh(10 * (lengths - 0.1)) - 0.5 * obs.link[:, 0, :2, 1]).float()

    res = evaluate_with_morphology(None, true, {"true": true, "other": other}, worlds=4,
                                   seed=7, act=act, task={"max_steps": 20})
    # reference: the same episodes stepped by hand on the plain env
    from casnet_warp.envs import FamilyVecEnv

    env = FamilyVecEnv([true], 4, backend="warp", task={"max_steps": 20})
    obs = env.reset(seed=7)
    ret = torch.zeros(4, dtype=torch.float64)
    for _ in range(20):
        obs, r, *_ = env.step(act(obs))
        ret += r.double()
    assert res["true"]["return"] == pytest.approx(float(ret.mean()), rel=1e-12)
    assert res["other"]["return"] != pytest.approx(res["true"]["return"], rel=1e-3)
