"""The quickstart's own report (a real, tiny quickstart run) renders in headless Chromium:
every image loads and the page is not blank."""

from __future__ import annotations

import re

import numpy as np
from matplotlib.image import imread
from test_report_render import _CHECK_SCRIPT, _chromium, _run_browser

from casnet_warp import cli


def test_quickstart_report_renders_in_chromium(tmp_path, capsys):
    exe = _chromium()
    out = tmp_path / "qs"
    rc = cli.main(["quickstart", "--out", str(out), "--steps", "1500", "--worlds", "1",
                   "--episodes", "1", "--no-progress"])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    html = out / "report.html"
    doc = html.read_text()
    n_img = len(re.findall(r"<img\b", doc))
    assert n_img >= 3, f"the quickstart report has only {n_img} images"

    shot = tmp_path / "shot.png"
    _run_browser(exe, tmp_path / "p1", f"--screenshot={shot}", "--window-size=1280,2000",
                 html.as_uri())  # fmt: skip
    img = imread(shot)[..., :3]
    assert float(img.std()) > 0.05, "screenshot is (nearly) blank"
    assert np.mean(img.std(axis=(1, 2)) > 0.01) > 0.5

    probe = doc.replace("default-src 'none';", "default-src 'none'; script-src 'unsafe-inline';")
    probe_path = tmp_path / "probe.html"
    probe_path.write_text(probe.replace("</body>", _CHECK_SCRIPT + "</body>"))
    r = _run_browser(exe, tmp_path / "p2", "--window-size=1280,2000",
                     "--virtual-time-budget=10000", "--dump-dom", probe_path.as_uri())  # fmt: skip
    m = re.search(r"<title>IMGCHECK n=(\d+) bad=(\d+) height=(\d+)</title>", r.stdout)
    assert m, f"image check did not run: {r.stderr[-1000:]}"
    n, bad, _ = (int(g) for g in m.groups())
    assert n == n_img and bad == 0, f"{bad} of {n} images failed to load"
