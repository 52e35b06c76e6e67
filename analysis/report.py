"""Self-contained HTML reports (plus a markdown summary) of trained CASNET policies.

Two layers:

- :class:`Report` is plain data: a title, a run summary, key numbers, and sections made of
  tables, figures (PNG bytes) and text. :func:`render_html` turns it into one HTML file that
  opens offline: CSS inline, images as base64 ``data:image/png`` URIs, no scripts, no fonts or
  anything else fetched. A Content-Security-Policy meta tag (``default-src 'none'``) makes the
  browser refuse any outside resource even if one slipped in. :func:`render_markdown` gives the
  same content as markdown (figures as files beside it, or captions only).
- :func:`build_report` computes a report from analysis inputs (per-robot episode results,
  representation matrices, transfer points, training logs, OOD sweeps), all plain numpy and
  dataclasses. :func:`build_report_from_runs` reads run directories (``casnet_warp.rundir``) and
  calls it.

The page leads with what a reader wants first (title, what was run, the key numbers), then the
results tables, then figures with captions, then the full configuration folded away.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import io
import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from PIL import Image

from analysis import plots
from analysis.representations import cluster_quality, embed_pca, embed_tsne
from analysis.tables import ResultsTable, results_table
from analysis.transfer import (
    SweepSummary,
    TransferAnalysis,
    compare_transfer,
    gap_trend,
)
from casnet_warp.rundir import CHECKPOINT_DIR, RobotResult, RunData, load_run
from casnet_warp.safeio import atomic_write

__all__ = [
    "FigureBlock",
    "GroupBlock",
    "KeyNumber",
    "RepresentationInput",
    "Report",
    "ReportPaths",
    "Section",
    "TableBlock",
    "TextBlock",
    "build_report",
    "build_report_from_runs",
    "render_html",
    "render_markdown",
    "write_report",
]

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------------------------
# Report data


@dataclass(frozen=True)
class KeyNumber:
    """One headline number shown as a card.

    Attributes:
        label: what it is, e.g. "CASNET · zero-shot return".
        value: the number as text, e.g. "-69.0".
        detail: a line of context, e.g. "± 18.6 over 10 test robots".
        highlight: draw the card as the best of its kind.
    """

    label: str
    value: str
    detail: str = ""
    highlight: bool = False


@dataclass(frozen=True)
class FigureBlock:
    """A figure: PNG bytes, caption, alt text; ``name`` is the file stem in markdown output.

    A figure on its own is shown at most 820 px wide unless ``wide`` (multi-panel figures).
    """

    png: bytes
    caption: str
    alt: str = ""
    name: str = "figure"
    wide: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.png, (bytes, bytearray)) or not self.png.startswith(PNG_SIGNATURE):
            raise ValueError(f"figure {self.name!r}: png must be PNG file bytes")


@dataclass(frozen=True)
class TableBlock:
    """A results table (rendered by ResultsTable) or a simple table of rows.

    Give either ``table`` or ``header`` + ``rows`` (cells as text).
    """

    table: ResultsTable | None = None
    header: tuple[str, ...] = ()
    rows: tuple[tuple[str, ...], ...] = ()
    caption: str = ""
    notes: str = ""

    def __post_init__(self) -> None:
        if self.table is None and not self.header:
            raise ValueError("TableBlock needs a ResultsTable or a header")
        for r in self.rows:
            if len(r) != len(self.header):
                raise ValueError(f"table row {r} has {len(r)} cells for {len(self.header)} columns")


@dataclass(frozen=True)
class TextBlock:
    """A paragraph of plain text (escaped on output)."""

    text: str


@dataclass(frozen=True)
class GroupBlock:
    """Blocks laid out side by side (wrapping on narrow screens).

    Attributes:
        blocks: figures, tables or text.
        folded: if given, the group starts collapsed under this summary line (a plain
            <details> element, no script).
    """

    blocks: tuple[FigureBlock | TableBlock | TextBlock, ...]
    folded: str | None = None


Block = FigureBlock | TableBlock | TextBlock | GroupBlock


@dataclass(frozen=True)
class Section:
    """A titled part of the report."""

    title: str
    blocks: tuple[Block, ...]
    intro: str = ""


@dataclass(frozen=True)
class Report:
    """Everything a report shows, as plain data.

    Attributes:
        title: page title.
        subtitle: one line under it (family, algorithm, methods, ...).
        summary: (key, value) pairs shown in the header: what was run.
        key_numbers: headline cards under the header.
        sections: the body, in order.
        config: full configuration (flattened key -> value text), folded at the end.
        generated: a timestamp or other provenance line for the footer; None omits it (keeps the
            output a pure function of the inputs).
    """

    title: str
    subtitle: str = ""
    summary: tuple[tuple[str, str], ...] = ()
    key_numbers: tuple[KeyNumber, ...] = ()
    sections: tuple[Section, ...] = ()
    config: tuple[tuple[str, str], ...] = ()
    generated: str | None = None

    def figures(self) -> list[FigureBlock]:
        """All figures in page order (inside groups too)."""
        out = []
        for sec in self.sections:
            for b in sec.blocks:
                inner = b.blocks if isinstance(b, GroupBlock) else (b,)
                out.extend(x for x in inner if isinstance(x, FigureBlock))
        return out


# --------------------------------------------------------------------------------------------
# HTML


_CSS = """
:root{--fg:#1b2232;--muted:#5d6778;--line:#e4e8ee;--bg:#f4f6f9;--card:#fff;--accent:#1f77b4;
--hi:#0f7a4a;--hibg:#eaf6ef;--best:#eef5fc}
*{box-sizing:border-box}
html{-webkit-text-size-adjust:100%}
body{margin:0;background:var(--bg);color:var(--fg);
font:15px/1.55 system-ui,-apple-system,"Segoe UI",Roboto,"Helvetica Neue",Arial,sans-serif}
.wrap{max-width:1120px;margin:0 auto;padding:0 28px}
header.hero{background:linear-gradient(135deg,#15304d 0%,#1f5f99 60%,#2a7fc0 100%);color:#fff;
padding:34px 0 54px}
header.hero h1{font-size:30px;line-height:1.2;margin:0 0 6px;font-weight:650;letter-spacing:-.01em}
header.hero .subtitle{margin:0;opacity:.86;font-size:15.5px}
dl.summary{display:flex;flex-wrap:wrap;gap:10px 34px;margin:22px 0 0;padding:0}
dl.summary div{min-width:0}
dl.summary dt{font-size:11px;text-transform:uppercase;letter-spacing:.08em;opacity:.7}
dl.summary dd{margin:2px 0 0;font-weight:600;font-size:14px;word-break:break-word}
.cards{display:grid;grid-template-columns:repeat(auto-fill,minmax(240px,1fr));gap:14px;
margin-top:-34px;position:relative}
.card{background:var(--card);border-radius:10px;padding:14px 18px 15px;
box-shadow:0 1px 2px rgba(16,24,40,.06),0 2px 8px rgba(16,24,40,.08);border-top:3px solid #9fb3c8}
.card.hi{border-top-color:var(--hi)}
.card{position:relative}
.card .label{font-size:12.5px;color:var(--muted);font-weight:600;padding-right:44px}
.card .value{font-size:28px;font-weight:680;line-height:1.25;margin-top:4px;
font-variant-numeric:tabular-nums;letter-spacing:-.01em}
.card.hi .value{color:var(--hi)}
.card .detail{font-size:12.5px;color:var(--muted);margin-top:2px}
.badge{position:absolute;top:12px;right:12px;font-size:10.5px;font-weight:700;
letter-spacing:.05em;text-transform:uppercase;color:var(--hi);background:var(--hibg);
border-radius:999px;padding:1px 8px}
main section{background:var(--card);border-radius:10px;padding:22px 28px 24px;margin:18px 0;
box-shadow:0 1px 2px rgba(16,24,40,.05),0 1px 4px rgba(16,24,40,.06)}
main h2{font-size:20px;margin:0 0 4px;font-weight:650}
p.intro{color:var(--muted);margin:0 0 16px;max-width:80ch}
p.text{margin:12px 0;max-width:85ch}
.table-scroll{overflow-x:auto;margin:8px 0 18px}
table{border-collapse:collapse;width:100%;font-variant-numeric:tabular-nums;font-size:14px}
table.stats{width:auto;min-width:60%}
caption{caption-side:top;text-align:left;font-weight:650;font-size:15px;padding:0 0 8px}
th,td{padding:7px 12px;border-bottom:1px solid var(--line);text-align:right;white-space:nowrap}
th[scope=row],td.left,th.left,thead th:first-child{text-align:left}
thead th{font-weight:650;border-bottom:2px solid #c7d0db;color:#2a3344}
thead tr.sub th{font-weight:500;font-size:12px;color:var(--muted);text-align:center;
border-bottom:1px solid var(--line);padding-top:0}
tbody th[scope=row]{font-weight:500}
tbody tr:nth-child(even){background:#fafbfc}
tr.train th[scope=row]{color:var(--muted)}
td.best{font-weight:700;background:var(--best);color:#0f3d66}
td.na{color:#b0b7c3;text-align:center}
td .pm,td .s{color:var(--muted);font-weight:400}
td.best .s,td.best .pm{color:#3e6b93}
tfoot th,tfoot td{border-top:2px solid #c7d0db;border-bottom:none;font-weight:650}
p.table-notes,p.notes{font-size:12.5px;color:var(--muted);margin:6px 0 0}
.grid{display:grid;grid-template-columns:repeat(auto-fit,minmax(440px,1fr));gap:8px 28px;
align-items:start}
.grid>div{min-width:0}
section>figure{max-width:820px}
section>figure.wide{max-width:none}
details.fold{margin:6px 0 4px;border-top:1px solid var(--line);padding-top:12px}
details.fold summary{font-size:15px}
figure{margin:10px 0 6px}
figure img{display:block;width:100%;height:auto;border:1px solid var(--line);border-radius:6px;
background:#fff}
figcaption{font-size:13px;color:var(--muted);margin-top:8px;line-height:1.45}
figcaption b{color:var(--fg)}
details{margin-top:4px}
details summary{cursor:pointer;font-weight:650;font-size:16px}
details table{margin-top:12px}
details td{white-space:normal;word-break:break-word}
footer{color:var(--muted);font-size:12px;text-align:center;padding:10px 0 34px}
@media (max-width:640px){.wrap{padding:0 14px}.grid{grid-template-columns:1fr}
main section{padding:16px}}
@media print{body{background:#fff}header.hero{background:none;color:#000;padding-bottom:10px}
.cards{margin-top:0}main section,.card{box-shadow:none;border:1px solid #ddd;break-inside:avoid}}
"""

# The page needs nothing but its own inline CSS and data: images; say so to the browser.
_CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"


def _e(s: str) -> str:
    return html.escape(str(s), quote=True)


def _data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _table_html(b: TableBlock) -> str:
    if b.table is not None:
        inner = b.table.to_html()
    else:
        parts = ["<table class='stats'>"]
        if b.caption:
            parts.append(f"<caption>{_e(b.caption)}</caption>")
        parts.append("<thead><tr>")
        parts.extend(
            f"<th scope='col'{' class=left' if i == 0 else ''}>{_e(h)}</th>"
            for i, h in enumerate(b.header)
        )
        parts.append("</tr></thead><tbody>")
        for row in b.rows:
            cells = [f"<th scope='row'>{_e(row[0])}</th>"]
            cells.extend(f"<td>{_e(c)}</td>" for c in row[1:])
            parts.append("<tr>" + "".join(cells) + "</tr>")
        parts.append("</tbody></table>")
        inner = "".join(parts)
    notes = f"<p class='notes'>{_e(b.notes)}</p>" if b.notes else ""
    return f"<div class='table-scroll'>{inner}{notes}</div>"


def _block_html(b: Block, counter: list[int]) -> str:
    if isinstance(b, FigureBlock):
        counter[0] += 1
        cls = " class='wide'" if b.wide else ""
        return (
            f"<figure{cls}><img src='{_data_uri(b.png)}' alt='{_e(b.alt or b.caption)}'>"
            f"<figcaption><b>Figure {counter[0]}.</b> {_e(b.caption)}</figcaption></figure>"
        )
    if isinstance(b, TableBlock):
        return _table_html(b)
    if isinstance(b, TextBlock):
        return f"<p class='text'>{_e(b.text)}</p>"
    if isinstance(b, GroupBlock):
        inner = "".join(f"<div>{_block_html(x, counter)}</div>" for x in b.blocks)
        grid = f"<div class='grid'>{inner}</div>"
        if b.folded is None:
            return grid
        return f"<details class='fold'><summary>{_e(b.folded)}</summary>{grid}</details>"
    raise TypeError(f"unknown report block {type(b).__name__}")


def render_html(report: Report) -> str:
    """One self-contained HTML document for the report (see the module docstring)."""
    out = [
        "<!DOCTYPE html>",
        "<html lang='en'><head><meta charset='utf-8'>",
        f"<meta http-equiv='Content-Security-Policy' content=\"{_CSP}\">",
        "<meta name='viewport' content='width=device-width,initial-scale=1'>",
        f"<title>{_e(report.title)}</title>",
        f"<style>{_CSS}</style>",
        "</head><body>",
        "<header class='hero'><div class='wrap'>",
        f"<h1>{_e(report.title)}</h1>",
    ]
    if report.subtitle:
        out.append(f"<p class='subtitle'>{_e(report.subtitle)}</p>")
    if report.summary:
        out.append("<dl class='summary'>")
        out.extend(f"<div><dt>{_e(k)}</dt><dd>{_e(v)}</dd></div>" for k, v in report.summary)
        out.append("</dl>")
    out.append("</div></header>")
    out.append("<main class='wrap'>")
    if report.key_numbers:
        out.append("<div class='cards'>")
        for k in report.key_numbers:
            badge = "<span class='badge'>best</span>" if k.highlight else ""
            cls = "card hi" if k.highlight else "card"
            detail = f"<div class='detail'>{_e(k.detail)}</div>" if k.detail else ""
            out.append(
                f"<div class='{cls}'><div class='label'>{_e(k.label)}{badge}</div>"
                f"<div class='value'>{_e(k.value)}</div>{detail}</div>"
            )
        out.append("</div>")
    counter = [0]
    for sec in report.sections:
        out.append(f"<section><h2>{_e(sec.title)}</h2>")
        if sec.intro:
            out.append(f"<p class='intro'>{_e(sec.intro)}</p>")
        for b in sec.blocks:
            out.append(_block_html(b, counter))
        out.append("</section>")
    if report.config:
        out.append("<section><details><summary>Full configuration</summary>")
        out.append("<table class='stats'><tbody>")
        out.extend(
            f"<tr><th scope='row'>{_e(k)}</th><td class='left'>{_e(v)}</td></tr>"
            for k, v in report.config
        )
        out.append("</tbody></table></details></section>")
    out.append("</main>")
    foot = "casnet-warp report"
    if report.generated:
        foot += " · " + report.generated
    out.append(f"<footer>{_e(foot)}</footer>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------------------------
# Markdown


def _md_escape(s: str) -> str:
    return re.sub(r"([\\`*_|<>\[\]])", r"\\\1", str(s))


def _slug(s: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", s.lower()).strip("_") or "figure"


def render_markdown(report: Report, figure_dir: str | None = None) -> str:
    """Markdown version of the report.

    Args:
        figure_dir: relative folder the figures are written to (by :func:`write_report`), used
            in image links; None lists figure captions only.
    """
    md = [f"# {_md_escape(report.title)}", ""]
    if report.subtitle:
        md += [_md_escape(report.subtitle), ""]
    if report.summary:
        md += [f"- **{_md_escape(k)}:** {_md_escape(v)}" for k, v in report.summary] + [""]
    if report.key_numbers:
        md += ["## Key numbers", ""]
        for k in report.key_numbers:
            best = " (best)" if k.highlight else ""
            detail = f" ({_md_escape(k.detail)})" if k.detail else ""
            md.append(f"- {_md_escape(k.label)}: **{_md_escape(k.value)}**{best}{detail}")
        md.append("")
    counter = [0]
    names = _figure_files(report)
    for sec in report.sections:
        md += [f"## {_md_escape(sec.title)}", ""]
        if sec.intro:
            md += [_md_escape(sec.intro), ""]
        for b in sec.blocks:
            md += _block_md(b, counter, names, figure_dir)
    if report.generated:
        md += ["---", f"_{_md_escape(report.generated)}_", ""]
    return "\n".join(md).rstrip() + "\n"


def _block_md(b: Block, counter: list[int], names: dict[int, str], figure_dir: str | None):
    md: list[str] = []
    if isinstance(b, FigureBlock):
        counter[0] += 1
        if figure_dir is not None:
            md += [f"![{_md_escape(b.alt or b.caption)}]({figure_dir}/{names[id(b)]})", ""]
        md += [f"_Figure {counter[0]}. {_md_escape(b.caption)}_", ""]
    elif isinstance(b, TableBlock):
        if b.table is not None:
            md += [b.table.to_markdown()]
        else:
            if b.caption:
                md += [f"**{_md_escape(b.caption)}**", ""]
            md.append("| " + " | ".join(_md_escape(h) for h in b.header) + " |")
            md.append("|---|" + "---:|" * (len(b.header) - 1))
            md += ["| " + " | ".join(_md_escape(c) for c in r) + " |" for r in b.rows]
            md.append("")
        if b.notes:
            md += [f"_{_md_escape(b.notes)}_", ""]
    elif isinstance(b, TextBlock):
        md += [_md_escape(b.text), ""]
    elif isinstance(b, GroupBlock):
        if b.folded:
            md += [f"### {_md_escape(b.folded)}", ""]
        for x in b.blocks:
            md += _block_md(x, counter, names, figure_dir)
    else:
        raise TypeError(f"unknown report block {type(b).__name__}")
    return md


def _figure_files(report: Report) -> dict[int, str]:
    names: dict[int, str] = {}
    for i, f in enumerate(report.figures(), 1):
        names[id(f)] = f"fig{i:02d}_{_slug(f.name)}.png"
    return names


@dataclass(frozen=True)
class ReportPaths:
    """Where :func:`write_report` put things."""

    html: Path
    markdown: Path
    figures: tuple[Path, ...] = ()


def _write_text(path: Path, text: str) -> None:
    atomic_write(path, text.encode("utf-8"), "report")


def write_report(
    report: Report,
    out_dir: str | os.PathLike,
    *,
    stem: str = "report",
    markdown_figures: bool = True,
) -> ReportPaths:
    """Write ``<stem>.html`` (self-contained) and ``<stem>.md`` beside it.

    Args:
        markdown_figures: also write the figures as PNG files under ``<stem>_figures/`` and link
            them from the markdown (the HTML never needs them).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    html_path = out / f"{stem}.html"
    md_path = out / f"{stem}.md"
    _write_text(html_path, render_html(report))
    fig_paths: list[Path] = []
    fig_dir = None
    if markdown_figures and report.figures():
        fig_dir = f"{stem}_figures"
        (out / fig_dir).mkdir(exist_ok=True)
        for f in report.figures():
            p = out / fig_dir / _figure_files(report)[id(f)]
            atomic_write(p, f.png, "report figure")
            fig_paths.append(p)
    _write_text(md_path, render_markdown(report, fig_dir))
    return ReportPaths(html=html_path, markdown=md_path, figures=tuple(fig_paths))


# --------------------------------------------------------------------------------------------
# Building a report from analysis inputs


@dataclass(frozen=True)
class RepresentationInput:
    """Robot-level representations to embed and score.

    Attributes:
        representations: (N, D) one row per robot (or per robot and evaluation state).
        labels: (N,) DOV group labels.
        method: which policy produced them (for captions), e.g. "CASNET".
        embeddings: which 2-D projections to draw.
        k: neighbours for the kNN label agreement.
    """

    representations: np.ndarray
    labels: Sequence[str] | np.ndarray
    method: str = "CASNET"
    embeddings: tuple[Literal["tsne", "pca"], ...] = ("tsne", "pca")
    k: int = 5


def _flatten(cfg: Mapping, prefix: str = "") -> list[tuple[str, str]]:
    out = []
    for k, v in cfg.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping) and v:
            out.extend(_flatten(v, key + "."))
        else:
            text = v if isinstance(v, str) else json.dumps(v)
            if len(text) > 300:
                text = text[:297] + "..."
            out.append((key, text))
    return out


def _fmt_num(x: float) -> str:
    """About three significant digits, never in exponent form below 1e6."""
    if not np.isfinite(x):
        return "n/a"
    ax = abs(x)
    if ax >= 1e6 or (0 < ax < 1e-3):
        s = f"{x:.2e}"
    elif ax >= 100:
        s = f"{x:.0f}"
    elif ax >= 10:
        s = f"{x:.1f}"
    elif ax >= 1:
        s = f"{x:.2f}"
    else:
        s = f"{x:.3f}"
    return s.lstrip("-") if s.lstrip("-").strip("0.") == "" else s


def build_report(
    *,
    title: str,
    subtitle: str = "",
    summary: Mapping[str, object] | None = None,
    config: Mapping | None = None,
    results: Mapping[str, Sequence[RobotResult]] | None = None,
    representations: RepresentationInput | None = None,
    transfer: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    transfer_label: str = "zero-shot mean return",
    training_logs: Mapping[str, Mapping[str, np.ndarray]] | None = None,
    training_columns: Sequence[str] = ("rollout/ep_return_mean",),
    sweeps: Mapping[str, SweepSummary] | None = None,
    seed: int = 0,
    n_boot: int = 2000,
    generated: str | None = None,
) -> Report:
    """Compute every analysis the inputs allow and lay them out as a Report.

    Every input is optional except the title; sections appear for what is given.

    Args:
        title, subtitle: page heading.
        summary: what was run, shown in the header (e.g. family, algorithm, steps, seeds).
        config: full configuration, shown folded at the end (nested dicts flattened).
        results: method -> per-robot evaluation episodes: results tables (zero-shot and
            training robots separately when splits are given) and headline numbers.
        representations: embedded with t-SNE/PCA and scored by DOV group.
        transfer: method -> (distances (N,), performance (N,)) for the transfer analysis.
        transfer_label: y-axis label of the transfer scatter.
        training_logs: run name -> progress columns (``casnet_warp.rundir.read_progress_csv``).
        training_columns: which log columns to plot (those absent from every run are skipped).
        sweeps: method -> OOD sweep summary (``analysis.transfer.sweep_summary``).
        seed: seeds t-SNE and every bootstrap.
        n_boot: bootstrap resamples.
        generated: footer provenance line (e.g. a timestamp), None for none.
    """
    keys: list[KeyNumber] = []
    sections: list[Section] = []

    if results:
        keys_r, secs_r = _results_part(results)
        keys += keys_r
        sections += secs_r

    if representations is not None:
        keys_p, sec_p = _representation_part(representations, seed)
        keys += keys_p
        sections.append(sec_p)

    if transfer:
        keys_t, sec_t = _transfer_part(transfer, transfer_label, seed, n_boot)
        keys += keys_t
        sections.append(sec_t)

    if sweeps:
        png = plots.sweep_png(sweeps)
        sections.append(
            Section(
                "Out-of-distribution sweep",
                (
                    FigureBlock(
                        png,
                        "Performance as the DOV limits are enlarged beyond the training range; "
                        "lines are means over the robots drawn at each level, bands their "
                        "bootstrap 95 % intervals. 100 % = expert policies, 0 % = random actions.",
                        name="ood_sweep",
                    ),
                ),
                intro="How far outside the training family the policy keeps working.",
            )
        )

    if training_logs:
        present = [c for c in training_columns if any(c in cols for cols in training_logs.values())]
        if present:
            png = plots.training_curves_png(training_logs, y=present, smooth=5)
            runs = ", ".join(n for n in training_logs if n) or "the run"
            sections.append(
                Section(
                    "Training",
                    (
                        FigureBlock(
                            png,
                            f"Training curves of {runs} against environment steps (summed over "
                            "all robots); thick lines are trailing 5-point means, faint lines the "
                            "logged values.",
                            name="training_curves",
                            wide=len(present) > 1,
                        ),
                    ),
                )
            )

    return Report(
        title=title,
        subtitle=subtitle,
        summary=tuple(
            (str(k), v if isinstance(v, str) else json.dumps(v)) for k, v in (summary or {}).items()
        ),
        key_numbers=tuple(keys),
        sections=tuple(sections),
        config=tuple(_flatten(config)) if config else (),
        generated=generated,
    )


def _fmt_p(p: float) -> str:
    if not np.isfinite(p):
        return "n/a"
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def _results_part(
    results: Mapping[str, Sequence[RobotResult]],
) -> tuple[list[KeyNumber], list[Section]]:
    all_rows = [r for rows in results.values() for r in rows]
    splits = {r.split for r in all_rows}
    has_success = any(r.successes is not None for r in all_rows)
    blocks: list[Block] = []
    keys: list[KeyNumber] = []

    groups: list[tuple[str, tuple[str | None, ...] | None]]
    if "test" in splits and len(splits) > 1:
        groups = [("Test robots", ("test",))]
        if "train" in splits:
            groups.append(("Training robots", ("train",)))
        if "ood" in splits:
            groups.append(("Robots outside the family's DOV limits", ("ood",)))
        if "custom" in splits:
            groups.append(("Robots from files", ("custom",)))
        if None in splits:
            groups.append(("Robots without a train/test split", (None,)))
    elif splits == {"test"}:
        groups = [("Test robots", None)]
    else:
        groups = [("All robots", None)]

    headline: ResultsTable | None = None
    headline_success: ResultsTable | None = None
    for i, (caption, keep) in enumerate(groups):
        tables = [results_table(results, metric="return", splits=keep, title=caption + " · return")]
        if has_success:
            ts = results_table(results, metric="success", splits=keep, title=caption + " · success")
            if any(v is not None for v in ts.totals.values()):
                tables.append(ts)
        if i == 0:
            headline = tables[0]
            headline_success = tables[1] if len(tables) > 1 else None
        tb = tuple(TableBlock(table=t) for t in tables)
        if i > 0:
            blocks.append(GroupBlock(tb, folded=f"{caption} ({len(tables[0].robots)})"))
        elif len(tb) > 1 and len(results) <= 3:
            # Side by side only while both fit half the page width.
            blocks.append(GroupBlock(tb))
        else:
            blocks.extend(tb)

    zero_shot = groups[0][0] == "Test robots"
    scope = "test robots" if zero_shot else "robots"
    best = headline.best(None)
    for m in headline.methods[:4]:
        s = headline.totals[m]
        if s is None:
            continue
        keys.append(
            KeyNumber(
                label=f"{m} · {'test-robot ' if zero_shot else ''}return",
                value=_fmt_num(s.mean),
                detail=f"± {_fmt_num(s.std)} cumulative over {s.n} {scope}",
                highlight=m in best,
            )
        )
    if headline_success is not None:
        top = sorted(headline_success.best(None)) or [headline_success.methods[0]]
        s = headline_success.totals[top[0]]
        if s is not None:
            keys.append(
                KeyNumber(
                    label=f"{top[0]} · {'test-robot ' if zero_shot else ''}success",
                    value=f"{s.mean:.2f}",
                    detail=f"best success ratio, ± {s.std:.2f} over {s.n} {scope}",
                )
            )
    n_robots = len({r.robot for r in all_rows})
    n_test = len({r.robot for r in all_rows if r.split == "test"})
    intro = (
        f"{len(results)} method{'s' if len(results) != 1 else ''} on {n_robots} robots"
        + (f", {n_test} of them never seen in training" if n_test else "")
        + ". Mean episode return ± standard deviation over evaluation episodes; the cumulative "
        "row pools all robots with equal weight, as in the paper's tables."
    )
    return keys, [Section("Results per robot", tuple(blocks), intro=intro)]


def _representation_part(rep: RepresentationInput, seed: int) -> tuple[list[KeyNumber], Section]:
    x = np.asarray(rep.representations, dtype=np.float64)
    labels = np.asarray([str(s) for s in rep.labels])
    q = cluster_quality(x, labels, k=rep.k)
    keys = [
        KeyNumber(
            "Silhouette by DOV group",
            f"{q.silhouette:.2f}",
            f"{rep.method} representations, {q.n_groups} groups, {q.n_points} points",
        ),
        KeyNumber(
            f"{q.k}-NN label agreement",
            f"{q.knn_agreement:.2f}",
            f"chance level {q.knn_chance:.2f}",
        ),
    ]
    blocks: list[Block] = []
    for method in rep.embeddings:
        if method == "tsne":
            emb = embed_tsne(x, labels, seed=seed)
            perp = emb.params["perplexity"]
            cap = (
                f"t-SNE of {rep.method}'s robot-level representations (perplexity {perp:.0f}, "
                f"seed {seed}), coloured by DOV group. Distances between clusters in t-SNE are "
                "not meaningful; the numbers below are computed in the original space."
            )
        elif method == "pca":
            emb = embed_pca(x, labels)
            ev = emb.explained_variance_ratio
            cap = (
                f"First two principal components of the same representations "
                f"({100 * float(ev.sum()):.0f} % of the variance); unlike t-SNE, distances here "
                "are linear in the representation space."
            )
        else:
            raise ValueError(f"unknown embedding {method!r}; use 'tsne' or 'pca'")
        blocks.append(FigureBlock(plots.embedding_scatter_png(emb), cap, name=method))
    blocks.append(
        TableBlock(
            header=("Cluster quality", "Value", "Reference"),
            rows=(
                ("Silhouette by DOV group", f"{q.silhouette:.3f}", "0 = unrelated, 1 = separated"),
                (
                    f"{q.k}-NN label agreement",
                    f"{q.knn_agreement:.3f}",
                    f"chance {q.knn_chance:.3f}",
                ),
                ("Points / groups / dimension", f"{q.n_points} / {q.n_groups} / {x.shape[1]}", ""),
            ),
            notes=f"Computed on the {x.shape[1]}-dimensional representations, {q.metric} distance.",
        )
    )
    figs = tuple(b for b in blocks if isinstance(b, FigureBlock))
    rest = tuple(b for b in blocks if not isinstance(b, FigureBlock))
    return keys, Section(
        "Learned representations",
        ((GroupBlock(figs),) if len(figs) > 1 else figs) + rest,
        intro=(
            "Do robots that differ in the same degrees of variation get similar representations? "
            "Tight, separate groups mean the encoder tells morphologies apart; overlap between "
            "similar groups is expected."
        ),
    )


def _transfer_part(
    transfer: Mapping[str, tuple[np.ndarray, np.ndarray]],
    label: str,
    seed: int,
    n_boot: int,
) -> tuple[list[KeyNumber], Section]:
    analyses: list[TransferAnalysis] = compare_transfer(transfer, n_boot=n_boot, seed=seed)
    png = plots.transfer_scatter_png(analyses, ylabel=label)
    rows = []
    for a in analyses:
        sp = a.spearman
        rows.append(
            (
                a.method,
                str(a.trend.n),
                _fmt_num(a.trend.slope),
                _fmt_num(a.trend.intercept),
                f"{a.trend.r2:.2f}",
                f"{sp.rho:.2f}",
                f"[{sp.ci_low:.2f}, {sp.ci_high:.2f}]",
                _fmt_p(sp.p_value),
            )
        )
    blocks: list[Block] = [
        FigureBlock(
            png,
            f"{label[:1].upper() + label[1:]} of each test robot against its DOV distance to the "
            "nearest training robot, with least-squares trends. The legend gives Spearman's ρ "
            f"and its bootstrap 95 % interval ({n_boot} resamples, seed {seed}).",
            name="transfer",
        ),
        TableBlock(
            header=("Method", "Robots", "Slope", "Intercept", "R²", "Spearman ρ", "95 % CI", "p"),
            rows=tuple(rows),
            caption="Performance against distance",
            notes="A slope near 0 and an interval containing 0 mean no measurable degradation "
            "with distance.",
        ),
    ]
    names = list(transfer)
    if len(names) >= 2:
        a_name, b_name = names[0], names[1]
        da = np.asarray(transfer[a_name][0])
        db = np.asarray(transfer[b_name][0])
        if da.shape == db.shape and np.allclose(da, db):
            g = gap_trend(
                da,
                transfer[a_name][1],
                transfer[b_name][1],
                method_a=a_name,
                method_b=b_name,
                n_boot=n_boot,
                seed=seed,
            )
            blocks.append(
                TextBlock(
                    f"Gap {a_name} − {b_name}: mean {_fmt_num(g.mean_gap)}, changing by "
                    f"{_fmt_num(g.slope)} per unit distance (95 % CI [{_fmt_num(g.ci_low)}, "
                    f"{_fmt_num(g.ci_high)}], paired bootstrap over the {g.n} shared robots)."
                )
            )
    keys = []
    for a in analyses[:2]:
        sp = a.spearman
        keys.append(
            KeyNumber(
                f"{a.method} · rank corr. with distance",
                f"{sp.rho:.2f}",
                f"Spearman ρ, 95 % CI [{sp.ci_low:.2f}, {sp.ci_high:.2f}], {sp.n} robots",
            )
        )
    return keys, Section(
        "Zero-shot transfer vs. morphology distance",
        tuple(blocks),
        intro=(
            "How performance on unseen robots falls off as they move away from the training "
            "family in DOV space."
        ),
    )


# --------------------------------------------------------------------------------------------
# Run directories


#: Key frames per rollout strip, the strip's frame size, and the episode steps shown.
ROLLOUT_FRAMES = 6
ROLLOUT_SIZE = (240, 180)
ROLLOUT_STEPS = 150


def _png(rgb: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def _rollout_robot(run: RunData) -> str | None:
    """The robot a run's strip shows: its first evaluated test robot, else its first training
    robot."""
    if run.eval is not None:
        for rr in run.eval.results:
            if rr.split == "test":
                return rr.robot
    robots = run.config.get("robots") or []
    return str(robots[0]) if robots else None


def rollout_section(runs: Sequence[RunData]) -> Section | None:
    """"Rollouts": per family, key frames of one deterministic episode of the first run with a
    checkpoint (a CASNET run if there is one), drawn by :mod:`casnet_warp.render`. Where no
    OpenGL context can be made the section says why instead of failing the report."""
    picked: dict[str, RunData] = {}
    for run in sorted(runs, key=lambda r: "casnet" not in str(r.config.get("policy", ""))):
        fam = str(run.config.get("family", ""))
        if fam and fam not in picked and (run.path / CHECKPOINT_DIR).is_dir():
            picked[fam] = run
    if not picked:
        return None
    blocks: list[Block] = []
    for fam, run in picked.items():
        robot = _rollout_robot(run)
        if robot is None:
            continue
        try:  # imported here: rendering loads torch and MuJoCo's GL context, may be missing
            from casnet_warp.render import keyframe_strip, rollout_frames

            ro = rollout_frames(run.path, robot, steps=ROLLOUT_STEPS, keyframes=ROLLOUT_FRAMES,
                                width=ROLLOUT_SIZE[0], height=ROLLOUT_SIZE[1])
        except (RuntimeError, ImportError, ValueError, OSError) as exc:
            blocks.append(TextBlock(f"{fam} ({run.name}, {robot}): no frames: {exc}"))
            continue
        span = (len(ro.frames) - 1) * ro.dt
        blocks.append(FigureBlock(
            _png(keyframe_strip(ro.frames, n=ROLLOUT_FRAMES)),
            caption=f"{run.method} ({run.name}) on {robot}, deterministic policy: "
            f"{len(ro.frames)} key frames over the first {span:.1f} s of an episode "
            f"(left to right; return over those steps {ro.episode_return:.1f}"
            + ("; the goal is the green sphere" if ro.goal is not None else "") + ").",
            alt=f"key frames of {robot}", name=f"rollout-{fam}", wide=True))
    if not blocks:
        return None
    return Section("Rollouts", tuple(blocks),
                   intro="What the policy does, frame by frame (casnet-warp render RUN --robot "
                   "NAME -o clip.gif gives the whole clip).")


def build_report_from_runs(
    run_dirs: Sequence[str | os.PathLike] | Sequence[RunData],
    *,
    title: str | None = None,
    seed: int = 0,
    n_boot: int = 2000,
    generated: str | None = None,
    rollouts: bool = False,
) -> Report:
    """Report comparing the runs in ``run_dirs`` (see ``casnet_warp.rundir`` for the layout).

    ``rollouts``: add key frames of an episode per family (:func:`rollout_section`; runs the
    policy and renders with MuJoCo, a few seconds).

    Runs with the same method (e.g. seeds 1, 2, 3) are pooled: their episodes per robot are
    concatenated. The transfer analysis uses each test robot's mean return minus the Expert's
    on the same robot when a method named "Expert" was evaluated (robot difficulty cancels),
    else the raw mean return; robots without a ``dov_distance`` are left out of it.
    Representations come from the first run that has them, preferring a CASNET run.
    """
    runs = [r if isinstance(r, RunData) else load_run(r) for r in run_dirs]
    if not runs:
        raise ValueError("build_report_from_runs needs at least one run directory")

    pooled: dict[str, dict[str, list[RobotResult]]] = {}
    dist: dict[str, dict[str, float]] = {}
    for run in runs:
        if run.eval is None:
            continue
        per_robot = pooled.setdefault(run.method, {})
        for rr in run.eval.results:
            per_robot.setdefault(rr.robot, []).append(rr)
        for robot, d in run.eval.dov_distance.items():
            prev = dist.setdefault(run.method, {}).get(robot)
            if prev is not None and not np.isclose(prev, d):
                raise ValueError(
                    f"runs of {run.method!r} disagree on the DOV distance of {robot!r}: "
                    f"{prev} vs {d}"
                )
            dist[run.method][robot] = d

    results: dict[str, list[RobotResult]] = {}
    for method, per_robot in pooled.items():
        rows = []
        for robot, parts in per_robot.items():
            succ = [p.successes for p in parts]
            rows.append(
                RobotResult(
                    robot,
                    np.concatenate([p.returns for p in parts]),
                    np.concatenate(succ) if all(s is not None for s in succ) else None,
                    parts[0].split,
                    parts[0].group,
                )
            )
        results[method] = rows

    # Raw returns mix robot difficulty (a 5-link reacher earns less than a 1-link one) into the
    # distance effect; with expert policies at hand, the gap to the expert removes it.
    expert = next((m for m in results if m.lower() == "expert"), None)
    expert_mean = {r.robot: float(r.returns.mean()) for r in results.get(expert, [])}
    transfer: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for method, rows in results.items():
        if method == expert:
            continue
        dm = dist.get(method, {})
        pts = []
        for r in rows:
            if r.robot not in dm or r.split == "train":
                continue
            if expert is not None and r.robot not in expert_mean:
                continue
            base = expert_mean[r.robot] if expert is not None else 0.0
            pts.append((dm[r.robot], float(r.returns.mean()) - base))
        if len(pts) >= 3:
            arr = np.array(pts)
            transfer[method] = (arr[:, 0], arr[:, 1])
    transfer_label = (
        f"zero-shot return minus {expert}'s" if expert is not None else "zero-shot mean return"
    )

    with_reps = [r for r in runs if r.representations is not None]
    with_reps.sort(key=lambda r: "casnet" not in r.method.lower())
    rep_input = None
    if with_reps:
        rd = with_reps[0].representations
        if len(set(rd.labels)) >= 2:
            rep_input = RepresentationInput(
                rd.representations, rd.labels, method=with_reps[0].method
            )

    logs = {r.name: r.progress for r in runs if r.progress}
    first = runs[0].config
    methods = list(dict.fromkeys(r.method for r in runs))
    summary: dict[str, object] = {}
    for key in ("family", "algo"):
        vals = list(dict.fromkeys(str(r.config[key]) for r in runs if key in r.config))
        if vals:
            summary[key.capitalize() if key != "algo" else "Algorithm"] = ", ".join(vals)
    summary["Methods"] = ", ".join(methods)
    summary["Runs"] = str(len(runs))
    seeds = [str(r.config["seed"]) for r in runs if "seed" in r.config]
    if seeds:
        summary["Seeds"] = ", ".join(dict.fromkeys(seeds))
    steps = [
        np.nanmax(r.progress["time/steps"])
        for r in runs
        if r.progress and "time/steps" in r.progress
    ]
    if steps:
        summary["Env. steps (max)"] = f"{max(steps):,.0f}"
    n_robots = len({rr.robot for rows in results.values() for rr in rows})
    if n_robots:
        summary["Robots evaluated"] = str(n_robots)
    config = first if len(runs) == 1 else {r.name: r.config for r in runs}
    report = build_report(
        title=title or (f"{runs[0].name}" if len(runs) == 1 else "Policy comparison"),
        subtitle=" · ".join(
            str(summary[k]) for k in ("Family", "Algorithm", "Methods") if k in summary
        ),
        summary=summary,
        config=config,
        results=results or None,
        representations=rep_input,
        transfer=transfer or None,
        transfer_label=transfer_label,
        training_logs=logs or None,
        seed=seed,
        n_boot=n_boot,
        generated=generated,
    )
    sec = rollout_section(runs) if rollouts else None
    if sec is not None:
        report = dataclasses.replace(report, sections=report.sections + (sec,))
    return report
