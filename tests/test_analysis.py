"""Analysis functions against known answers: synthetic data, hand-derived values, the paper's
own tables, and second implementations (numpy SVD, scipy's Spearman, plain loops)."""

from __future__ import annotations

import dataclasses
import io
import json

import numpy as np
import pytest
from matplotlib.image import imread
from scipy import stats

from analysis import plots
from analysis.representations import (
    cluster_quality,
    embed,
    embed_pca,
    embed_tsne,
    knn_chance_level,
    knn_label_agreement,
    silhouette_by_group,
)
from analysis.tables import Stat, cumulative, mean_std, results_table
from analysis.transfer import (
    analyze_transfer,
    compare_transfer,
    gap_trend,
    linear_trend,
    normalized_score,
    retraining_loss,
    spearman_bootstrap,
    sweep_summary,
)
from casnet_warp.rundir import (
    RobotResult,
    RunDirError,
    load_run,
    read_eval_json,
    read_progress_csv,
    read_representations,
    write_eval_json,
    write_representations,
)


def gaussian_clusters(n_per: int = 20, n_groups: int = 4, dim: int = 16, sep: float = 20.0,
                      seed: int = 0) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    rng = np.random.default_rng(seed)
    centers = rng.normal(0.0, 1.0, size=(n_groups, dim))
    centers *= sep / np.linalg.norm(centers, axis=1, keepdims=True)
    x = np.concatenate([c + rng.normal(0.0, 1.0, size=(n_per, dim)) for c in centers])
    labels = np.repeat([f"G{i}" for i in range(n_groups)], n_per)
    return x, labels


# --------------------------------------------------------------------------------------------
# Representations


def test_separated_clusters_score_high() -> None:
    x, labels = gaussian_clusters()
    q = cluster_quality(x, labels, k=5)
    assert q.silhouette > 0.7
    assert q.knn_agreement == pytest.approx(1.0)
    assert q.n_groups == 4 and q.n_points == 80 and q.k == 5
    # Four equal groups of 20: (20 - 1) / (80 - 1).
    assert q.knn_chance == pytest.approx(19 / 79)


def test_random_labels_score_near_zero_and_chance() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=(300, 8))
    labels = rng.integers(0, 3, size=300)
    assert abs(silhouette_by_group(x, labels)) < 0.05
    assert knn_label_agreement(x, labels, k=5) == pytest.approx(knn_chance_level(labels), abs=0.05)


def test_silhouette_hand_derived() -> None:
    x = np.array([[0.0], [1.0], [10.0], [11.0]])
    # Point 0: a = 1, b = (10 + 11) / 2; point 1: a = 1, b = (9 + 10) / 2; the others mirror them.
    expected = (2 * (1 - 1 / 10.5) + 2 * (1 - 1 / 9.5)) / 4
    assert silhouette_by_group(x, ["a", "a", "b", "b"]) == pytest.approx(expected, rel=1e-12)


def test_knn_agreement_hand_derived() -> None:
    x = np.array([[0.0], [1.0], [2.5], [10.0], [11.0]])
    labels = ["a", "a", "b", "b", "b"]
    # k=1: 0->1 yes, 1->0 yes, 2.5->1 no, 10->11 yes, 11->10 yes.
    assert knn_label_agreement(x, labels, k=1) == pytest.approx(4 / 5)
    # k=2: {1, 2.5} 1/2, {0, 2.5} 1/2, {1, 0} 0/2, {11, 2.5} 2/2, {10, 2.5} 2/2.
    assert knn_label_agreement(x, labels, k=2) == pytest.approx((0.5 + 0.5 + 0 + 1 + 1) / 5)


def test_knn_agreement_excludes_self_among_duplicates() -> None:
    x = np.array([[0.0], [0.0], [5.0], [5.0]])
    # Each point's only true neighbour is its twin, which carries the other label.
    assert knn_label_agreement(x, ["a", "b", "a", "b"], k=1) == 0.0


def test_knn_chance_level_matches_shuffled_labels() -> None:
    rng = np.random.default_rng(7)
    x = rng.normal(size=(60, 5))
    labels = np.repeat(["a", "b", "c"], [10, 20, 30])
    shuffled = [knn_label_agreement(x, rng.permutation(labels), k=4) for _ in range(300)]
    assert np.mean(shuffled) == pytest.approx(knn_chance_level(labels), abs=0.01)


def test_tsne_is_seeded_and_keeps_clusters() -> None:
    x, labels = gaussian_clusters(n_per=15, n_groups=3)
    a = embed_tsne(x, labels, seed=1)
    b = embed_tsne(x, labels, seed=1)
    assert a.coords.shape == (45, 2)
    np.testing.assert_array_equal(a.coords, b.coords)
    assert a.params["perplexity"] < 45
    assert silhouette_by_group(a.coords, labels) > 0.7
    assert list(a.labels) == list(labels)
    small = embed_tsne(x[:8], labels[:8], seed=0)  # perplexity defaults below N
    assert small.coords.shape == (8, 2) and np.all(np.isfinite(small.coords))


def test_pca_matches_numpy_svd() -> None:
    rng = np.random.default_rng(2)
    x = rng.normal(size=(50, 6)) @ rng.normal(size=(6, 6)) + 3.0
    emb = embed_pca(x, n_components=2)
    xc = x - x.mean(axis=0)
    _, s, vt = np.linalg.svd(xc, full_matrices=False)
    ref = xc @ vt[:2].T
    for j in range(2):  # components are defined up to sign
        sign = np.sign(ref[:, j] @ emb.coords[:, j])
        np.testing.assert_allclose(emb.coords[:, j], sign * ref[:, j], atol=1e-9)
    np.testing.assert_allclose(emb.explained_variance_ratio, s[:2] ** 2 / np.sum(s**2), rtol=1e-9)
    line = np.outer(np.linspace(-1, 1, 20), [1.0, 2.0, -1.0])
    assert embed_pca(line).explained_variance_ratio[0] == pytest.approx(1.0)
    assert embed(x, method="pca").method == "pca"


@pytest.mark.parametrize(
    ("x", "labels", "match"),
    [
        (np.ones((5,)), list("aabbb"), "2-D"),
        (np.array([[0.0], [np.nan], [1.0], [2.0]]), list("aabb"), "NaN"),
        (np.zeros((4, 2)), list("aab"), "3 entries"),
        (np.random.default_rng(0).normal(size=(4, 2)), list("aaaa"), "at least 2"),
    ],
)
def test_representation_input_errors(x, labels, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        cluster_quality(x, labels)


# --------------------------------------------------------------------------------------------
# Transfer


def test_trend_recovers_noiseless_line() -> None:
    x = np.array([0.0, 0.1, 0.35, 0.5, 0.9])
    t = linear_trend(x, -40.0 * x + 7.5)
    assert t.slope == pytest.approx(-40.0, rel=1e-12)
    assert t.intercept == pytest.approx(7.5, rel=1e-12)
    assert t.r2 == pytest.approx(1.0)
    np.testing.assert_allclose(t(x), -40.0 * x + 7.5)
    rng = np.random.default_rng(0)
    y = 3.0 * x + rng.normal(size=x.size)
    slope, intercept = np.polyfit(x, y, 1)
    t = linear_trend(x, y)
    assert (t.slope, t.intercept) == pytest.approx((slope, intercept), rel=1e-10)
    assert t.r2 == pytest.approx(stats.pearsonr(x, y).statistic ** 2, rel=1e-10)
    with pytest.raises(ValueError, match="all equal"):
        linear_trend([1.0, 1.0, 1.0], [1.0, 2.0, 3.0])


def test_spearman_matches_scipy_with_ties() -> None:
    x = np.array([0.1, 0.2, 0.2, 0.4, 0.5, 0.5, 0.7, 0.9])
    y = np.array([5.0, 4.0, 4.5, 4.5, 2.0, 3.0, 1.0, 1.0])
    r = spearman_bootstrap(x, y, n_boot=100)
    ref = stats.spearmanr(x, y)
    assert r.rho == pytest.approx(ref.statistic, rel=1e-12)
    assert r.p_value == pytest.approx(ref.pvalue, rel=1e-9)


def test_spearman_monotone_decrease_excludes_zero() -> None:
    rng = np.random.default_rng(4)
    x = np.sort(rng.uniform(0.0, 1.0, 25))
    exact = spearman_bootstrap(x, -np.exp(2 * x), n_boot=500)
    assert exact.rho == pytest.approx(-1.0)
    assert exact.ci_low == pytest.approx(-1.0) and exact.ci_high == pytest.approx(-1.0)
    noisy = spearman_bootstrap(x, -50 * x + rng.normal(0.0, 3.0, x.size), n_boot=1000)
    assert noisy.rho < -0.9
    assert noisy.ci_high < 0.0 and noisy.excludes_zero
    assert noisy.ci_low <= noisy.rho <= noisy.ci_high


def test_spearman_independent_noise_interval_covers_zero() -> None:
    hits = 0
    for s in range(40):
        rng = np.random.default_rng(1000 + s)
        r = spearman_bootstrap(rng.uniform(size=30), rng.normal(size=30), n_boot=500, seed=s)
        assert r.ci_low < r.ci_high
        hits += r.ci_low <= 0.0 <= r.ci_high
    # Nominal 95 %; a percentile bootstrap at n=30 undercovers a little, a broken one badly.
    assert hits >= 34


def test_spearman_bootstrap_matches_loop_and_is_seeded() -> None:
    rng = np.random.default_rng(5)
    x, y = rng.uniform(size=15), rng.normal(size=15)
    r = spearman_bootstrap(x, y, n_boot=300, seed=11)
    idx = np.random.default_rng(11).integers(0, 15, size=(300, 15))
    loop = []
    for row in idx:
        if np.ptp(x[row]) > 0 and np.ptp(y[row]) > 0:
            loop.append(stats.spearmanr(x[row], y[row]).statistic)
    assert r.n_boot_valid == len(loop)
    lo, hi = np.quantile(loop, [0.025, 0.975])
    assert (r.ci_low, r.ci_high) == pytest.approx((lo, hi), rel=1e-10)
    again = spearman_bootstrap(x, y, n_boot=300, seed=11)
    assert (again.ci_low, again.ci_high) == (r.ci_low, r.ci_high)
    other = spearman_bootstrap(x, y, n_boot=300, seed=12)
    assert (other.ci_low, other.ci_high) != (r.ci_low, r.ci_high)


def test_compare_and_gap_trend() -> None:
    rng = np.random.default_rng(6)
    d = rng.uniform(0, 1, 20)
    casnet = -20 * d + rng.normal(0, 0.5, 20)
    hcp = -60 * d + rng.normal(0, 0.5, 20)
    out = compare_transfer({"CASNET": (d, casnet), "HCP-I": (d, hcp)}, n_boot=300)
    assert [a.method for a in out] == ["CASNET", "HCP-I"]
    assert out[0].trend.slope == pytest.approx(-20, abs=1.5)
    assert out[1].trend.slope == pytest.approx(-60, abs=1.5)
    g = gap_trend(d, casnet, hcp, method_a="CASNET", method_b="HCP-I", n_boot=500)
    assert g.slope == pytest.approx(40, abs=2.0)
    assert g.ci_low > 0 and g.ci_low <= g.slope <= g.ci_high
    same = gap_trend(d, casnet, casnet, n_boot=100)
    assert same.slope == 0.0 and same.mean_gap == 0.0
    a = analyze_transfer(d, casnet, method="CASNET", robots=[f"r{i}" for i in range(20)])
    assert a.robots[3] == "r3"
    with pytest.raises(ValueError, match="robots has 2 names"):
        analyze_transfer(d, casnet, robots=["a", "b"])
    with pytest.raises(ValueError, match="20 entries but performance has 19"):
        analyze_transfer(d, casnet[:-1])


def test_normalized_score_and_retraining_loss() -> None:
    np.testing.assert_allclose(
        normalized_score([-100.0, -60.0, -20.0], -100.0, -20.0), [0, 50, 100]
    )
    # Per robot: random -100/-200, expert -20/-40; before 100 % and 75 %, after 90 % and 75 %.
    mean, per = retraining_loss([-20.0, -80.0], [-28.0, -80.0], [-100.0, -200.0], [-20.0, -40.0])
    np.testing.assert_allclose(per, [10.0, 0.0])
    assert mean == pytest.approx(5.0)
    with pytest.raises(ValueError, match="undefined"):
        normalized_score(1.0, 2.0, 2.0)


def test_sweep_summary() -> None:
    rng = np.random.default_rng(8)
    vals = {0.5: rng.normal(60, 5, 200), 0.25: rng.normal(80, 5, 30)}
    s = sweep_summary(vals, n_boot=500)
    np.testing.assert_array_equal(s.levels, [0.25, 0.5])
    np.testing.assert_allclose(s.mean, [vals[0.25].mean(), vals[0.5].mean()])
    assert np.all(s.ci_low < s.mean) and np.all(s.mean < s.ci_high)
    width = s.ci_high - s.ci_low
    # Standard error scales as 1/sqrt(n): the 200-sample level is about sqrt(200/30) narrower.
    assert width[0] / width[1] == pytest.approx(np.sqrt(200 / 30), rel=0.3)


# --------------------------------------------------------------------------------------------
# Tables


@pytest.mark.parametrize(
    ("means", "stds", "expected"),
    [
        # The paper's Table "Performance comparison: Reacher domain", cumulative row.
        ([-68.1, -42.7, -72.4, -80.8, -85.0, -99.1, -102.3, -106.0, -135.8, -130.2],
         [3.2, 4.0, 1.5, 2.2, 3.1, 2.4, 3.0, 3.9, 4.3, 1.3], (-92.2, 27.2)),
        ([-48.6, -33.5, -58.3, -65.7, -65.1, -78.6, -74.6, -75.4, -95.4, -95.1],
         [5.5, 2.3, 2.7, 3.3, 1.7, 4.7, 2.3, 4.0, 0.6, 2.3], (-69.0, 18.6)),
        ([-62.1, -42.0, -65.1, -72.7, -77.7, -91.4, -90.5, -102.2, -116.5, -116.3],
         [5.5, 1.9, 3.6, 4.6, 5.4, 5.2, 4.1, 8.7, 2.6, 5.3], (-83.6, 23.5)),
        # Manipulator domain, Expert column (success ratio).
        ([0.91, 0.79, 0.76], [0.14, 0.17, 0.18], (0.82, 0.18)),
    ],
)  # fmt: skip
def test_cumulative_reproduces_paper_tables(means, stds, expected) -> None:
    c = cumulative([Stat(m, s, 10) for m, s in zip(means, stds, strict=True)])
    # The per-robot inputs are printed rounded, so allow a little over half a unit of the last
    # digit; the plain std of the means (27.0, 18.3, 23.0, 0.06) misses by more.
    tol = 0.6 * (0.1 if abs(expected[0]) > 1 else 0.01)
    assert abs(c.mean - expected[0]) < tol
    assert abs(c.std - expected[1]) < tol
    assert abs(np.std(means) - expected[1]) > tol


def test_cumulative_equals_pooled_episodes() -> None:
    rng = np.random.default_rng(9)
    eps = [rng.normal(mu, sd, 25) for mu, sd in [(-50, 3), (-80, 6), (-120, 2)]]
    c = cumulative([mean_std(e) for e in eps])
    pooled = np.concatenate(eps)
    assert c.mean == pytest.approx(pooled.mean(), rel=1e-12)
    assert c.std == pytest.approx(pooled.std(), rel=1e-12)
    assert c.n == 3


def _results() -> dict[str, list[RobotResult]]:
    return {
        "Expert": [RobotResult("R-<1>", [-10.0, -12.0], [1, 0], "train"),
                   RobotResult("R-2", [-20.0, -20.0], [1, 1], "test")],
        "CASNET": [RobotResult("R-<1>", [-9.0, -9.0], [1, 1], "train"),
                   RobotResult("R-2", [-25.0, -15.0], [0, 1], "test"),
                   RobotResult("R-3", [0.04, -0.04], None, "test")],
    }  # fmt: skip


def test_results_table_cells_best_and_cumulative() -> None:
    t = results_table(_results(), title="Demo")
    assert t.methods == ("Expert", "CASNET") and t.robots == ("R-<1>", "R-2", "R-3")
    assert t.cells[("R-<1>", "Expert")] == Stat(-11.0, 1.0, 2)
    assert t.cells[("R-3", "Expert")] is None
    assert t.best("R-<1>") == {"CASNET"}
    assert t.best("R-2") == {"Expert", "CASNET"}  # -20.0 each: a tie bolds both
    assert t.best("R-3") == set()  # one method only: nothing to compare
    # CASNET cumulative over its three robots: means -9, -20, 0; stds 0, 5, 0.04.
    c = t.totals["CASNET"]
    assert c.mean == pytest.approx((-9 - 20 + 0) / 3)
    assert c.std == pytest.approx(np.sqrt((0 + 25 + 0.0016) / 3 + np.var([-9, -20, 0])))
    md = t.to_markdown()
    lines = [ln for ln in md.splitlines() if ln.startswith("|")]
    assert len(lines) == 2 + 3 + 1  # header, rule, robots, cumulative
    assert "| R-<1>* | -11.0 ± 1.0 | **-9.0 ± 0.0** |" in md
    assert "| R-3 | — | 0.0 ± 0.0 |" in md  # -0.04 rounds to 0.0, never "-0.0"
    assert "Cumulative over evaluated robots only for: Expert" in md
    h = t.to_html()
    assert "R-&lt;1&gt;*" in h and "<R-" not in h
    assert h.count("class='best'") == 4  # R-<1>, R-2 twice, cumulative (Expert -15.5 < -9.7)


def test_results_table_success_and_splits() -> None:
    t = results_table(_results(), metric="success", splits=("test",))
    assert t.robots == ("R-2", "R-3")
    assert t.cells[("R-2", "CASNET")] == Stat(0.5, 0.5, 2)
    assert t.cells[("R-3", "CASNET")] is None  # no success criterion recorded
    assert t.decimals == 2 and "Success ratio" in t.header
    with pytest.raises(ValueError, match="twice"):
        results_table({"A": [RobotResult("x", [1.0]), RobotResult("x", [2.0])]})
    with pytest.raises(ValueError, match="split"):
        RobotResult("x", [1.0], split="val")
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        RobotResult("x", [1.0], successes=[2.0])


# --------------------------------------------------------------------------------------------
# Run directories


def test_eval_json_round_trip(tmp_path) -> None:
    res = _results()["CASNET"]
    dist = {"R-2": 0.3, "R-3": 0.0}
    res = [dataclasses.replace(r, dov_distance=dist.get(r.robot)) for r in res]
    p = write_eval_json(tmp_path / "eval.json", res, method="CASNET")
    ev = read_eval_json(p)
    assert ev.method == "CASNET" and ev.dov_distance == {"R-2": 0.3, "R-3": 0.0}
    for a, b in zip(res, ev.results, strict=True):
        assert a.robot == b.robot and a.split == b.split
        np.testing.assert_array_equal(a.returns, b.returns)
        assert (a.successes is None) == (b.successes is None)
    with pytest.raises(ValueError, match="dov_distance must be a finite number >= 0"):
        RobotResult("x", [1.0], dov_distance=-1.0)


def test_eval_json_keeps_every_field_and_merges(tmp_path) -> None:
    p = tmp_path / "eval.json"
    first = [RobotResult("a", [1.0, 2.0], [1, 0], "test", "g", final_distances=[0.1, 0.2],
                         sim_errors=1, dov_distance=0.5, nearest_train="t", dof=3),
             RobotResult("b", [3.0], forward_distances=[1.5], mean_speeds=[0.25], split="ood")]
    write_eval_json(p, first, method="M")
    ev = read_eval_json(p)
    assert [r.split for r in ev.results] == ["test", "ood"]
    assert ev.results[0].nearest_train == "t" and ev.results[0].dof == 3
    write_eval_json(p, [RobotResult("b", [4.0]), RobotResult("c", [0.0])], method="M",
                    merge=True)
    ev = read_eval_json(p)
    a, b, c = ev.results
    assert [a.robot, b.robot, c.robot] == ["a", "b", "c"] and ev.dov_distance == {"a": 0.5}
    np.testing.assert_array_equal(a.final_distances, [0.1, 0.2])
    assert a.sim_errors == 1 and a.group == "g" and a.split == "test"
    np.testing.assert_array_equal(b.returns, [4.0])  # replaced, not appended
    assert b.forward_distances is None and b.mean_speeds is None
    with pytest.raises(ValueError, match="1 final_distances for 2 returns"):
        RobotResult("x", [1.0, 2.0], final_distances=[0.1])


@pytest.mark.parametrize(
    ("robots", "match"),
    [
        ([], "non-empty list"),
        ([{"robot": "a", "returns": []}], r"robots\[0\] \(a\)\.returns must be a non-empty"),
        ([{"robot": "a", "returns": [1, "x"]}], "numbers only"),
        ([{"robot": "a", "returns": [1, 2], "successes": [1]}], "1 successes for 2 returns"),
        ([{"robot": "a", "returns": [1]}, {"robot": "a", "returns": [1]}], "appears twice"),
        ([{"robot": "a", "returns": [1], "split": "val"}], "split must be"),
        ([{"robot": "a", "returns": [1], "dov_distance": -1}], ">= 0"),
        ([{"robot": "a", "returns": [1, 2], "mean_speeds": [1]}], "1 mean_speeds for 2 returns"),
        ([{"robot": "a", "returns": [1], "sim_errors": -1}], "sim_errors must be"),
    ],
)
def test_eval_json_errors_name_the_problem(tmp_path, robots, match: str) -> None:
    p = tmp_path / "eval.json"
    p.write_text(json.dumps({"format": "casnet-warp-eval", "version": 1, "robots": robots}))
    with pytest.raises(RunDirError, match=match):
        read_eval_json(p)


def test_progress_csv_reading(tmp_path) -> None:
    p = tmp_path / "progress.csv"
    p.write_text(
        "time/steps,rollout/ep_return_mean,info/phase,train/loss\n"
        "100,-50.5,warmup,\n"
        "200,,train,0.25\n"
        "300,-40\n"
    )
    cols = read_progress_csv(p)
    assert list(cols) == ["time/steps", "rollout/ep_return_mean", "train/loss"]
    np.testing.assert_array_equal(cols["time/steps"], [100, 200, 300])
    np.testing.assert_array_equal(cols["rollout/ep_return_mean"], [-50.5, np.nan, -40.0])
    np.testing.assert_array_equal(cols["train/loss"], [np.nan, 0.25, np.nan])
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(RunDirError, match="empty"):
        read_progress_csv(tmp_path / "empty.csv")


def test_load_run(tmp_path) -> None:
    with pytest.raises(RunDirError, match="config.json is missing"):
        load_run(tmp_path)
    (tmp_path / "config.json").write_text(json.dumps({"method": "HCP-I", "seed": 2}))
    run = load_run(tmp_path)
    assert run.method == "HCP-I" and run.name == tmp_path.name
    assert run.progress is None and run.eval is None and run.representations is None
    x = np.random.default_rng(0).normal(size=(6, 3))
    write_representations(tmp_path / "representations.safetensors", x, list("aabbcc"))
    rep = read_representations(tmp_path / "representations.safetensors")
    np.testing.assert_allclose(rep.representations, x.astype(np.float32))
    assert rep.labels == tuple("aabbcc") and rep.robots is None
    (tmp_path / "config.json").write_text("[1, 2]")
    with pytest.raises(RunDirError, match="JSON object"):
        load_run(tmp_path)


# --------------------------------------------------------------------------------------------
# Plots


def _decode(png: bytes) -> np.ndarray:
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    img = imread(io.BytesIO(png), format="png")
    assert img.ndim == 3 and min(img.shape[:2]) > 100
    assert float(img[..., :3].std()) > 0.02, "blank figure"
    return img


def test_plots_render_png(tmp_path) -> None:
    x, labels = gaussian_clusters(n_per=5, n_groups=24, dim=4)  # more groups than tab20 colours
    _decode(plots.embedding_scatter_png(embed_pca(x, labels)))
    _decode(plots.embedding_scatter_png(x[:, :2], labels))
    d = np.linspace(0, 1, 8)
    ana = compare_transfer({"CASNET": (d, -d), "Other": (d, -2 * d)}, n_boot=50)
    _decode(plots.transfer_scatter_png(ana))
    csv = tmp_path / "progress.csv"
    csv.write_text(
        "time/steps,rollout/ep_return_mean\n" + "".join(f"{i},{-i}\n" for i in range(30))
    )
    _decode(plots.training_curves_png(csv, smooth=3))
    _decode(plots.sweep_png({"CASNET": sweep_summary({0.25: [90, 80], 0.5: [70, 60]}, n_boot=20)}))
    with pytest.raises(ValueError, match="no run logs column 'train/loss'"):
        plots.training_curves_png(csv, y="train/loss")
    assert plots.method_colors(["X", "CASNET"])["CASNET"] == "#1f77b4"


def test_knn_agreement_matches_sklearn_neighbours() -> None:
    from sklearn.neighbors import NearestNeighbors

    rng = np.random.default_rng(12)
    x = rng.normal(size=(40, 3))  # continuous: no distance ties
    labels = rng.integers(0, 2, size=40)
    _, idx = NearestNeighbors(n_neighbors=4).fit(x).kneighbors(x)
    assert np.all(idx[:, 0] == np.arange(40))
    expected = np.mean(labels[idx[:, 1:]] == labels[:, None])
    assert knn_label_agreement(x, labels, k=3) == pytest.approx(expected)


def test_eval_json_final_successes_beside_successes(tmp_path) -> None:
    # goal tasks: success at any step (successes) and at the last step (final_successes)
    p = tmp_path / "eval.json"
    write_eval_json(p, [RobotResult("a", [3.0, 0.0], [1, 0], final_successes=[0.0, 0.0],
                                    final_distances=[0.2, 0.9])])
    (a,) = read_eval_json(p).results
    np.testing.assert_array_equal(a.successes, [1.0, 0.0])
    np.testing.assert_array_equal(a.final_successes, [0.0, 0.0])
    assert json.loads(p.read_text())["robots"][0]["final_successes"] == [0.0, 0.0]
    with pytest.raises(ValueError, match="final_successes must lie in"):
        RobotResult("x", [1.0], final_successes=[2.0])
    p.write_text(json.dumps({"robots": [{"robot": "a", "returns": [1, 2],
                                         "final_successes": [True, 1.5]}]}))
    with pytest.raises(RunDirError, match=r"final_successes must lie in \[0, 1\]"):
        read_eval_json(p)
    p.write_text(json.dumps({"robots": [{"robot": "a", "returns": [1, 2],
                                         "final_successes": [1]}]}))
    with pytest.raises(RunDirError, match="1 final_successes for 2 returns"):
        read_eval_json(p)
