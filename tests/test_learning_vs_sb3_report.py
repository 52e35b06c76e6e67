"""The report arithmetic of ``benchmarks/learning_vs_sb3.py`` (the 90 % rule, the late-mean
robustness line and the final-distance gap, both unpaired: Welch's t) on hand-made run records,
with the values worked out by hand."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def lvs(load_benchmark):
    return load_benchmark("learning_vs_sb3")


def _write_arm(out: Path, impl: str, seed: int, success: float, dist: float) -> None:
    curve = [{"steps": 20_000, "return": 0.0, "success": 0.0, "final_distance": 1.0},
             {"steps": 40_000, "return": 10 * success, "success": success,
              "final_distance": dist}]
    rec = {"curve": curve, "wall_s": 100.0, "n_updates": 32_000, "steps": 40_000,
           "task": "arm", "impl": impl, "seed": seed, "budget": 40_000}
    (out / "runs" / f"arm-{impl}-s{seed}.json").write_text(json.dumps(rec))


def test_unpaired_rules_by_hand(lvs):
    """Seeds of the two implementations are independent samples: Welch's t, not a paired t."""
    from scipy import stats

    # ours (0.5, 0.6, 0.7) against 0.9 sb3 = (0.18, 0.18, 0.18): mean 0.42; SB3 has no spread,
    # so se^2 = 0.01 / 3 and Welch's df = 2: half-width t(2) sqrt(0.01 / 3)
    m, hw, verdict = lvs.unpaired_verdict([0.5, 0.6, 0.7], [0.2, 0.2, 0.2])
    assert m == pytest.approx(0.42) and hw == pytest.approx(0.24843, abs=1e-4)
    assert verdict == "ours >= 90 % of SB3"
    # with a floor (random's return R0 = -10): (ours + 10) - 0.9 (sb3 + 10), no spread at all
    m, hw, verdict = lvs.unpaired_verdict([0.0, 0.0], [20.0, 20.0], floor=-10.0)
    assert m == pytest.approx(10 - 27) and hw == 0.0 and verdict == "ours below 90 % of SB3"
    assert lvs.unpaired_verdict([1.0], [1.0, 2.0])[2] == "unresolved (fewer than 2 seeds a side)"
    # spread on both sides: var 0.01 and 0.03 over 3 seeds each; se^2 = 0.04 / 3,
    # df = se^4 / ((0.01/3)^2 / 2 + (0.03/3)^2 / 2) = 3.2
    m, hw = lvs.unpaired_gap([0.1, 0.2, 0.3], [0.5, 0.5, 0.8])
    assert m == pytest.approx(-0.4)
    assert hw == pytest.approx(stats.t.ppf(0.975, 3.2) * (0.04 / 3) ** 0.5, rel=1e-6)
    # reordering one side's seeds changes nothing (a paired t would change)
    assert lvs.unpaired_gap([0.3, 0.1, 0.2], [0.5, 0.5, 0.8]) == pytest.approx((m, hw))
    assert lvs.unpaired_gap([0.1], [0.5])[1] == float("inf")


def test_arm_report_lines(lvs, tmp_path):
    (tmp_path / "runs").mkdir()
    (tmp_path / "baselines").mkdir()
    (tmp_path / "baselines" / "arm.json").write_text(json.dumps(
        {"Zero action": {"return": 0.0, "success": 0.0, "final_distance": 1.29},
         "Random": {"return": 0.0, "success": 0.0, "final_distance": 1.42}}))
    for seed, (so, do, sr, dr) in enumerate([(0.5, 0.1, 0.2, 0.5), (0.6, 0.2, 0.2, 0.5),
                                             (0.7, 0.3, 0.2, 0.8)], start=1):
        _write_arm(tmp_path, "ours", seed, so, do)
        _write_arm(tmp_path, "sb3", seed, sr, dr)
    text = lvs.report(tmp_path)
    assert "## arm: Manipulator-v5-00, ddpg_her, budget 40,000 env steps" in text
    assert "| ours (Expert) | 3 | 0.6 ± 0.082 | 0.2 ± 0.082 |" in text
    assert "= 0.42 ± 0.248 (95 %): **ours >= 90 % of SB3**" in text
    # the late mean (evaluations at >= 80 % of the budget) is the final one here
    assert "last 20 % of the budget: 0.42 ± 0.248 (95 %)" in text
    assert ("Final distance, ours - SB3 (Welch, unpaired): -0.4 ± 0.355 m (95 %): "
            "**ours closer, resolved**; ours 0.2 m, SB3 0.6 m.") in text
    assert (tmp_path / "curves.png").read_bytes()[:4] == b"\x89PNG"


def test_sb3_action_penalty_is_in_sb3s_actor_loss(lvs):
    """With ``sb3_action_penalty`` the actor loss SB3's DDPG trains on (``train/actor_loss``,
    learning rate 0 so nothing moves) is -mean Q1(s, mu(s)) + l2 * mean(mu(s)^2) on the batch
    it samples, ours' formula; without it, -mean Q1 alone."""
    import gymnasium as gym
    import numpy as np
    import stable_baselines3 as sb3
    import torch

    def actor_loss(l2: float) -> tuple[float, float, float]:
        env = gym.make("Pendulum-v1")
        model = sb3.DDPG("MlpPolicy", env, learning_rate=0.0, learning_starts=200,
                         batch_size=32, policy_kwargs={"net_arch": [16, 16]}, seed=3,
                         device="cpu")
        model.learn(200)  # fills the buffer; no gradient step before learning_starts
        np.random.seed(7)
        batch = model.replay_buffer.sample(32)
        with torch.no_grad():
            a = model.actor(batch.observations)
            q = model.critic.q1_forward(batch.observations, a)
        if l2:
            lvs.sb3_action_penalty(model.critic, l2)
        np.random.seed(7)
        model.train(gradient_steps=1, batch_size=32)
        return (float(model.logger.name_to_value["train/actor_loss"]), float(-q.mean()),
                float((a * a).mean()))

    got, neg_q, a2 = actor_loss(0.0)
    assert got == pytest.approx(neg_q, rel=1e-5, abs=1e-6)
    got, neg_q, a2 = actor_loss(2.0)
    assert a2 > 1e-3 and got == pytest.approx(neg_q + 2.0 * a2, rel=1e-5, abs=1e-6)
