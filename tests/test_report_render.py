"""The HTML report: self-contained, and renders in a real browser with every image loaded.

The rendering test drives headless Chromium (Debian package ``chromium``; ``.ci/run`` installs it
and sets ``CI=true``). Under CI a missing browser fails the test: a report nobody has seen
render is not tested. Elsewhere (a fresh clone without Chromium) the browser tests are skipped
with the reason shown in pytest's summary. Set CASNET_CHROMIUM to a browser binary to use
another one, and CASNET_REPORT_ARTIFACTS to a folder to keep the rendered report and its
screenshot.
"""

from __future__ import annotations

import base64
import dataclasses
import io
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from analysis.report import (
    FigureBlock,
    GroupBlock,
    Report,
    RepresentationInput,
    Section,
    TableBlock,
    build_report,
    render_html,
    write_report,
)
from analysis.transfer import sweep_summary
from casnet_warp.rundir import RobotResult, write_eval_json, write_representations

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
METHODS = ("Expert", "CASNET", "HCP-I")


def synthetic_inputs(seed: int = 0) -> dict:
    """A reacher-like family (1-6 links, 3 variants each) with made-up but plausible numbers."""
    rng = np.random.default_rng(seed)
    robots = [(f"Reacher-v{dof}{v}", dof, "train" if v == 3 or dof == 6 else "test")
              for dof in range(1, 7) for v in (1, 2, 3)]  # fmt: skip
    offset = {"Expert": -22.0, "CASNET": 0.0, "HCP-I": -12.0}
    spread = {"Expert": 3.0, "CASNET": 3.0, "HCP-I": 5.0}
    dist = {name: float(rng.uniform(0.05, 0.6)) if split == "test" else 0.0
            for name, _, split in robots}  # fmt: skip
    results = {}
    for m in METHODS:
        slope = {"Expert": 0.0, "CASNET": -25.0, "HCP-I": -60.0}[m]
        rows = []
        for name, dof, split in robots:
            mean = -30.0 - 10.0 * dof + offset[m] + slope * dist[name] + rng.normal(0.0, 3.0)
            rets = rng.normal(mean, spread[m], size=20)
            succ = (rng.uniform(size=20) < np.clip(1.0 + mean / 150.0, 0, 1)).astype(float)
            rows.append(RobotResult(name, rets, succ, split, f"v{dof}x"))
        results[m] = rows
    test = [name for name, _, split in robots if split == "test"]
    expert = {r.robot: r.returns.mean() for r in results["Expert"]}
    transfer = {}
    for m in ("CASNET", "HCP-I"):
        by = {r.robot: r.returns.mean() for r in results[m]}
        transfer[m] = (np.array([dist[n] for n in test]),
                       np.array([by[n] - expert[n] for n in test]))  # fmt: skip
    centers = rng.normal(0.0, 4.0, size=(6, 24))
    reps, labels = [], []
    for _name, dof, _ in robots:
        reps.append(centers[dof - 1] + rng.normal(0.0, 1.2, size=(6, 24)))
        labels += [f"v{dof}x"] * 6
    steps = np.linspace(0, 2e6, 120)
    logs = {}
    for m, tau, top in (("CASNET", 4e5, -65.0), ("HCP-I", 6e5, -80.0)):
        ret = top + (-260.0 - top) * np.exp(-steps / tau) + rng.normal(0, 4, steps.size)
        logs[m] = {
            "time/steps": steps,
            "rollout/ep_return_mean": ret,
            "train/entropy": 1.5 * np.exp(-steps / 1e6) + rng.normal(0, 0.02, steps.size),
        }
    sweeps = {
        m: sweep_summary({lvl: rng.normal(top - drop * lvl, 8.0, 30)
                          for lvl in (0.25, 0.5, 0.75, 1.0)}, seed=seed)
        for m, top, drop in (("CASNET", 95.0, 25.0), ("HCP-I", 90.0, 60.0))
    }  # fmt: skip
    return {
        "results": results,
        "transfer": transfer,
        "representations": RepresentationInput(np.concatenate(reps), labels, method="CASNET"),
        "training_logs": logs,
        "sweeps": sweeps,
        "dist": dist,
    }


def synthetic_report(seed: int = 0) -> Report:
    d = synthetic_inputs(seed)
    return build_report(
        title="Reacher family: CASNET vs. baselines",
        subtitle="Planar reachers, 1-6 links · PPO · synthetic numbers for testing",
        summary={
            "Family": "reacher (18 robots)",
            "Algorithm": "PPO",
            "Seeds": "1, 2, 3",
            "Env. steps": "2,000,000",
            "Test robots": "10",
        },  # fmt: skip
        config={"algo": "ppo", "lr": 3e-4, "family": {"name": "reacher", "dof": [1, 6]}},
        results=d["results"],
        representations=d["representations"],
        transfer=d["transfer"],
        transfer_label="zero-shot return minus Expert's",
        training_logs=d["training_logs"],
        training_columns=("rollout/ep_return_mean", "train/entropy"),
        sweeps=d["sweeps"],
        seed=seed,
        n_boot=500,
    )


@pytest.fixture(scope="module")
def report_html() -> str:
    return render_html(synthetic_report())


def _results_tables(report: Report) -> list:
    out = []
    for sec in report.sections:
        for b in sec.blocks:
            for x in b.blocks if isinstance(b, GroupBlock) else (b,):
                if isinstance(x, TableBlock) and x.table is not None:
                    out.append(x.table)
    return out


def _img_srcs(doc: str) -> list[str]:
    return re.findall(r"<img\b[^>]*\bsrc=['\"]([^'\"]*)['\"]", doc)


def test_html_is_self_contained(report_html: str) -> None:
    doc = report_html
    assert not re.search(r"https?://", doc, re.IGNORECASE), "report references a web address"
    assert not re.search(r"<(script|link|iframe|object|embed)\b", doc, re.IGNORECASE)
    assert not re.search(r"url\(|@import", doc, re.IGNORECASE), "CSS must not load resources"
    assert "default-src 'none'" in doc
    srcs = _img_srcs(doc)
    assert len(srcs) == doc.count("<img"), "an <img> without a parsable src"
    assert len(srcs) == 5  # t-SNE, PCA, transfer, OOD sweep, training
    for src in srcs:
        assert src.startswith("data:image/png;base64,"), src[:60]
        png = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert png.startswith(PNG_SIGNATURE)
        img = imread(io.BytesIO(png), format="png")
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
        assert float(img[..., :3].std()) > 0.02, "a blank figure"


def test_html_content_and_escaping(report_html: str) -> None:
    doc = report_html
    assert "<div class='cards'>" in doc
    for text in ("Results per robot", "Learned representations", "Zero-shot transfer",
                 "Out-of-distribution", "Training", "Cumulative", "Silhouette by DOV group",
                 "Spearman"):  # fmt: skip
        assert text in doc, text
    assert doc.count("<figcaption>") == 5
    evil = Report(
        title="<script>alert(1)</script> & co",
        sections=(Section("s", (FigureBlock(_tiny_png(), "a 'quoted' <caption>"),)),),
    )
    out = render_html(evil)
    assert "<script>" not in out and "&lt;script&gt;" in out
    assert "&lt;caption&gt;" in out


def _tiny_png() -> bytes:
    from matplotlib.figure import Figure

    from analysis.plots import figure_to_png

    fig = Figure(figsize=(1, 1))
    fig.add_subplot().plot([0, 1], [0, 1])
    return figure_to_png(fig, dpi=50)


def test_write_report_writes_html_markdown_and_figures(tmp_path: Path) -> None:
    paths = write_report(synthetic_report(), tmp_path, stem="r")
    assert paths.html.read_text().startswith("<!DOCTYPE html>")
    md = paths.markdown.read_text()
    assert md.startswith("# Reacher family")
    assert "| **Cumulative** |" in md
    assert len(paths.figures) == 5
    for f in paths.figures:
        assert f.read_bytes().startswith(PNG_SIGNATURE)
        assert f"(r_figures/{f.name})" in md


def test_report_from_run_directories(tmp_path: Path) -> None:
    from analysis.report import build_report_from_runs

    d = synthetic_inputs(1)
    runs = []
    for m in ("CASNET", "HCP-I"):
        for s in (1, 2):
            run = tmp_path / f"{m}-s{s}"
            run.mkdir()
            (run / "config.json").write_text(
                f'{{"name": "{m}-s{s}", "method": "{m}", "algo": "ppo", "family": "reacher", '
                f'"seed": {s}}}'
            )
            logs = d["training_logs"][m]
            lines = ["time/steps,rollout/ep_return_mean,train/note"]
            pairs = zip(logs["time/steps"], logs["rollout/ep_return_mean"], strict=True)
            lines += [f"{a},{b},x" for a, b in pairs]
            (run / "progress.csv").write_text("\n".join(lines) + "\n")
            rows = [dataclasses.replace(r, dov_distance=d["dist"][r.robot])
                    if r.split == "test" else r for r in d["results"][m]]
            write_eval_json(run / "eval.json", rows, method=m)
            if m == "CASNET":
                rep = d["representations"]
                write_representations(run / "representations.safetensors",
                                      rep.representations, rep.labels)  # fmt: skip
            runs.append(run)
    rep = build_report_from_runs(runs, n_boot=200)
    doc = render_html(rep)
    assert "CASNET" in doc and "HCP-I" in doc
    assert len(_img_srcs(doc)) == 4  # t-SNE, PCA, transfer, training; no sweep without inputs
    # Two seeds per method pooled: each robot's cell summarises 2 x 20 episodes.
    table = _results_tables(rep)[0]
    robot = table.robots[0]
    assert table.cells[(robot, "CASNET")].n == 40
    assert dict(rep.summary)["Seeds"] == "1, 2"


# --------------------------------------------------------------------------------------------
# Headless browser


_CHECK_SCRIPT = """<script>
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var bad = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); });
  var h = document.documentElement.scrollHeight;
  document.title = 'IMGCHECK n=' + imgs.length + ' bad=' + bad.length + ' height=' + h;
});
</script>"""


def _chromium() -> str:
    exe = os.environ.get("CASNET_CHROMIUM")
    if exe:
        if not shutil.which(exe):
            pytest.fail(f"CASNET_CHROMIUM={exe!r} is not an executable")
        return exe
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        found = shutil.which(name)
        if found:
            return found
    how = "install it with: apt-get update && apt-get install -y chromium (or run .ci/run)"
    if _in_ci():
        pytest.fail("headless Chromium is required under CI for the report rendering tests and "
                    f"was not found on PATH; {how}")
    pytest.skip(f"no headless Chromium on PATH, so the report is not rendered in a browser; {how} "
                "(under CI=true this fails)")


def _in_ci() -> bool:
    """Whether the tests run under CI (``CI`` set, as .ci/run and CI services set it)."""
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


@pytest.mark.parametrize("ci", ["", "true"])
def test_a_missing_browser_skips_outside_ci_and_fails_under_ci(monkeypatch, tmp_path, ci):
    monkeypatch.delenv("CASNET_CHROMIUM", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))  # an empty folder: no browser on PATH
    monkeypatch.setenv("CI", ci)
    outcome = pytest.fail.Exception if ci else pytest.skip.Exception
    with pytest.raises(outcome, match="Chromium"):
        _chromium()


def _run_browser(exe: str, profile: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
           "--no-first-run", "--disable-extensions", "--mute-audio",
           f"--user-data-dir={profile}", *args]  # fmt: skip
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=90, check=False)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{exe} did not finish within 90 s: {' '.join(cmd)}")


def test_report_renders_in_headless_chromium(tmp_path: Path) -> None:
    exe = _chromium()
    report = synthetic_report()
    paths = write_report(report, tmp_path, stem="report")
    shot = tmp_path / "report.png"
    r = _run_browser(exe, tmp_path / "profile-shot", f"--screenshot={shot}",
                     "--window-size=1280,2000", paths.html.as_uri())  # fmt: skip
    assert shot.is_file(), f"no screenshot; browser said:\n{r.stderr[-2000:]}"
    img = imread(shot)[..., :3]
    assert img.shape[:2] == (2000, 1280)
    assert float(img.std()) > 0.05, "screenshot is (nearly) blank"
    # Blank-but-for-a-heading would pass a variance check; ask for real content across the page.
    rows_with_ink = np.mean(img.std(axis=(1, 2)) > 0.01)
    assert rows_with_ink > 0.5, f"only {rows_with_ink:.0%} of screenshot rows have content"

    # The same page with an image check added. The report's CSP forbids scripts, so the copy
    # allows inline script and nothing else; img-src stays data:-only, so an image that is not a
    # data URI would be blocked and counted as not loaded.
    doc = paths.html.read_text()
    assert "default-src 'none';" in doc
    probe = doc.replace("default-src 'none';", "default-src 'none'; script-src 'unsafe-inline';")
    probe = probe.replace("</body>", _CHECK_SCRIPT + "</body>")
    probe_path = tmp_path / "probe.html"
    probe_path.write_text(probe)
    r = _run_browser(exe, tmp_path / "profile-dom", "--window-size=1280,2000",
                     "--virtual-time-budget=10000", "--dump-dom", probe_path.as_uri())  # fmt: skip
    m = re.search(r"<title>IMGCHECK n=(\d+) bad=(\d+) height=(\d+)</title>", r.stdout)
    assert m, f"image check did not run; dump starts {r.stdout[:300]!r}; stderr {r.stderr[-1000:]}"
    n, bad, height = (int(g) for g in m.groups())
    assert n == 5 and bad == 0, f"{bad} of {n} images failed to load"
    assert height > 2000

    keep = os.environ.get("CASNET_REPORT_ARTIFACTS")
    if keep:
        dst = Path(keep)
        dst.mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, dst / "report_screenshot.png")
        shutil.copy(paths.html, dst / "report.html")
        shutil.copy(paths.markdown, dst / "report.md")


def test_every_robot_lands_in_a_table() -> None:
    rows = [RobotResult("a", [1.0], split="test"), RobotResult("b", [2.0], split="train"),
            RobotResult("c", [3.0])]  # fmt: skip
    rep = build_report(title="t", results={"CASNET": rows, "HCP-I": rows})
    tables = _results_tables(rep)
    assert sorted(r for t in tables for r in t.robots) == ["a", "b", "c"]
    assert [t.title for t in tables][0].startswith("Test robots")
