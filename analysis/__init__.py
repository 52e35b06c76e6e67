"""Analysis of trained policies: what the paper's result sections show, as tested functions.

Modules (import the one you need; nothing heavy is imported here):

- ``analysis.representations``: t-SNE / PCA embeddings of robot-level representations (N, D)
  and cluster quality by DOV group (silhouette, kNN label agreement vs. chance).
- ``analysis.transfer``: zero-shot performance against DOV distance to the nearest training
  robot (least-squares trend, Spearman rho with a seeded bootstrap interval, method comparison
  and gap trend), the paper's normalised score, retraining loss, OOD sweep summaries.
- ``analysis.tables``: per-robot results tables (mean +- std, success ratio) with the paper's
  cumulative row, as markdown and HTML.
- ``analysis.plots``: matplotlib figures (Agg canvas, no pyplot) returned as PNG bytes.
- ``analysis.report``: one self-contained HTML report plus a markdown summary.

The run directories these read (config.json, progress.csv, eval.json,
representations.safetensors) are :mod:`casnet_warp.rundir`'s contract.

Everything takes plain numpy arrays and small dataclasses, and every random draw comes from an
explicit seed, so the analysis runs (and is tested) without a trained policy at hand.
"""

__all__ = ["plots", "report", "representations", "tables", "transfer"]
