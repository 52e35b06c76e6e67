"""Learned robot representations: 2-D embeddings and cluster-quality numbers.

The paper ("Learned data-representations") projects CASNET's robot-level representations with
t-SNE and observes that they cluster by DOV group (robots that differ in the same degree of
variation) while similar morphologies overlap. This module makes that observation measurable:

- :func:`embed_tsne` and :func:`embed_pca` turn a representation matrix ``(N, D)`` into 2-D
  coordinates ``(N, 2)`` for a scatter plot coloured by group label.
- :func:`silhouette_by_group` and :func:`knn_label_agreement` say how well the groups separate.
  Both are computed in the original ``D``-dimensional space by :func:`cluster_quality`, not in the
  2-D embedding: t-SNE exaggerates clusters by construction, so numbers read off its output would
  flatter any representation.

Every function is pure: numpy in, numpy (or a small frozen dataclass) out, randomness only from an
explicit ``seed``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from sklearn.decomposition import PCA
from sklearn.manifold import TSNE
from sklearn.metrics import pairwise_distances, silhouette_score

__all__ = [
    "ClusterQuality",
    "Embedding",
    "cluster_quality",
    "embed",
    "embed_pca",
    "embed_tsne",
    "knn_chance_level",
    "knn_label_agreement",
    "silhouette_by_group",
]


@dataclass(frozen=True)
class Embedding:
    """A 2-D (or k-D) embedding of a representation matrix.

    Attributes:
        coords: (N, n_components) embedded points, row ``i`` is representation ``i``.
        labels: (N,) group label of each point (as given, e.g. DOV group names).
        method: "tsne" or "pca".
        params: the settings that produced it (seed, perplexity, ...), for captions.
        explained_variance_ratio: (n_components,) for PCA, None for t-SNE.
    """

    coords: np.ndarray
    labels: np.ndarray
    method: str
    params: dict
    explained_variance_ratio: np.ndarray | None = None


@dataclass(frozen=True)
class ClusterQuality:
    """How well representations separate by group label.

    Attributes:
        silhouette: mean silhouette coefficient in [-1, 1]; ~0 for labels unrelated to geometry.
        knn_agreement: mean fraction of each point's ``k`` nearest neighbours (itself excluded)
            that share its label, in [0, 1].
        knn_chance: the agreement expected if labels were assigned at random with the same group
            sizes (see :func:`knn_chance_level`), the baseline to read ``knn_agreement`` against.
        k: neighbours used.
        n_points: N.
        n_groups: number of distinct labels.
        metric: distance used for both numbers.
    """

    silhouette: float
    knn_agreement: float
    knn_chance: float
    k: int
    n_points: int
    n_groups: int
    metric: str


def _as_matrix(x: np.ndarray, name: str = "representations") -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array (N, D), got shape {arr.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"{name} is empty: shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise ValueError(f"{name} contains NaN or inf (first in row {bad})")
    return arr


def _as_labels(labels: Sequence | np.ndarray, n: int) -> np.ndarray:
    lab = np.asarray(labels)
    if lab.ndim != 1:
        raise ValueError(f"labels must be 1-D (N,), got shape {lab.shape}")
    if lab.shape[0] != n:
        raise ValueError(f"labels has {lab.shape[0]} entries but representations has {n} rows")
    return lab


def _need_groups(lab: np.ndarray, what: str) -> int:
    n_groups = len(np.unique(lab))
    if n_groups < 2:
        raise ValueError(f"{what} needs at least 2 distinct labels, got {n_groups}")
    if n_groups >= lab.shape[0]:
        raise ValueError(
            f"{what} needs fewer distinct labels than points (got {n_groups} labels for "
            f"{lab.shape[0]} points): every group must have a second member"
        )
    return n_groups


def embed_tsne(
    representations: np.ndarray,
    labels: Sequence | np.ndarray | None = None,
    *,
    seed: int = 0,
    perplexity: float | None = None,
    n_components: int = 2,
    max_iter: int = 1000,
) -> Embedding:
    """t-SNE embedding (scikit-learn, exact gradients below 200 points, Barnes-Hut above).

    Args:
        representations: (N, D) one row per robot (or per robot and sample).
        labels: (N,) group labels carried along for plotting; None gives all "".
        seed: scikit-learn's ``random_state``; same seed and data give the same coordinates.
        perplexity: defaults to ``min(30, (N - 1) / 3)``; scikit-learn requires it below N, and
            a third of N keeps each point's neighbourhood smaller than a typical group.
        n_components: 2 for plots.
        max_iter: optimisation steps.

    Returns:
        Embedding with coords (N, n_components).
    """
    x = _as_matrix(representations)
    n = x.shape[0]
    if n < 4:
        raise ValueError(f"t-SNE needs at least 4 points, got {n}")
    lab = _as_labels(labels if labels is not None else [""] * n, n)
    perp = float(min(30.0, (n - 1) / 3.0) if perplexity is None else perplexity)
    if not 0 < perp < n:
        raise ValueError(f"perplexity must be in (0, N={n}), got {perp}")
    tsne = TSNE(
        n_components=n_components,
        perplexity=perp,
        init="pca",
        learning_rate="auto",
        max_iter=max_iter,
        random_state=seed,
        # Barnes-Hut's approximation only pays for itself on larger sets; exact is
        # deterministic and fast enough for a family of robots.
        method="exact" if n < 200 else "barnes_hut",
    )
    coords = tsne.fit_transform(x)
    return Embedding(
        coords=np.asarray(coords, dtype=np.float64),
        labels=lab,
        method="tsne",
        params={"seed": seed, "perplexity": perp, "max_iter": max_iter},
    )


def embed_pca(
    representations: np.ndarray,
    labels: Sequence | np.ndarray | None = None,
    *,
    n_components: int = 2,
) -> Embedding:
    """PCA embedding: projection onto the top principal directions of the centred data.

    The sign of each component is fixed so that its largest-magnitude loading is positive, which
    makes the output independent of the SVD routine's sign convention.

    Args:
        representations: (N, D).
        labels: (N,) carried along for plotting.
        n_components: at most min(N, D).

    Returns:
        Embedding with coords (N, n_components) and explained_variance_ratio (n_components,).
    """
    x = _as_matrix(representations)
    n, d = x.shape
    if n < 2:
        raise ValueError(f"PCA needs at least 2 points, got {n}")
    if not 1 <= n_components <= min(n, d):
        raise ValueError(f"n_components must be in [1, min(N, D)={min(n, d)}], got {n_components}")
    lab = _as_labels(labels if labels is not None else [""] * n, n)
    pca = PCA(n_components=n_components, svd_solver="full")
    coords = pca.fit_transform(x)
    comps = pca.components_
    signs = np.sign(comps[np.arange(n_components), np.argmax(np.abs(comps), axis=1)])
    signs[signs == 0] = 1.0
    return Embedding(
        coords=np.asarray(coords * signs, dtype=np.float64),
        labels=lab,
        method="pca",
        params={"n_components": n_components},
        explained_variance_ratio=np.asarray(pca.explained_variance_ratio_, dtype=np.float64),
    )


def embed(
    representations: np.ndarray,
    labels: Sequence | np.ndarray | None = None,
    *,
    method: Literal["tsne", "pca"] = "tsne",
    seed: int = 0,
) -> Embedding:
    """Dispatch to :func:`embed_tsne` or :func:`embed_pca` by name."""
    if method == "tsne":
        return embed_tsne(representations, labels, seed=seed)
    if method == "pca":
        return embed_pca(representations, labels)
    raise ValueError(f"unknown embedding method {method!r}; use 'tsne' or 'pca'")


def silhouette_by_group(
    representations: np.ndarray,
    labels: Sequence | np.ndarray,
    *,
    metric: str = "euclidean",
) -> float:
    """Mean silhouette coefficient of the points grouped by label.

    For point i with mean distance a_i to its own group and b_i to the nearest other group,
    s_i = (b_i - a_i) / max(a_i, b_i); the result is the mean over all points. High (near 1) means
    tight, well-separated groups; near 0 means the labels do not follow the geometry.

    Args:
        representations: (N, D).
        labels: (N,) at least 2 groups, fewer groups than points.
        metric: any scikit-learn pairwise metric ("euclidean", "cosine", ...).
    """
    x = _as_matrix(representations)
    lab = _as_labels(labels, x.shape[0])
    _need_groups(lab, "silhouette score")
    return float(silhouette_score(x, lab, metric=metric))


def knn_label_agreement(
    representations: np.ndarray,
    labels: Sequence | np.ndarray,
    *,
    k: int = 5,
    metric: str = "euclidean",
) -> float:
    """Mean fraction of each point's k nearest neighbours that carry the same label.

    The point itself is excluded even when other points coincide with it exactly. Distance ties
    are broken by row order, so the result is deterministic. Exact search, O(N^2) distances.

    Args:
        representations: (N, D).
        labels: (N,).
        k: neighbours per point, 1 <= k <= N - 1.
        metric: any scikit-learn pairwise metric.

    Returns:
        Agreement in [0, 1]; compare it with :func:`knn_chance_level`.
    """
    x = _as_matrix(representations)
    n = x.shape[0]
    lab = _as_labels(labels, n)
    if not 1 <= k <= n - 1:
        raise ValueError(f"k must be in [1, N-1={n - 1}], got {k}")
    same = np.empty((n, k), dtype=bool)
    # Row blocks bound memory at block x N distances; a plain stable sort breaks distance ties by
    # row order and excluding self by index (not by zero distance) handles duplicate points.
    block = 1024
    for start in range(0, n, block):
        rows = np.arange(start, min(start + block, n))
        d = pairwise_distances(x[rows], x, metric=metric)
        d[np.arange(rows.size), rows] = np.inf
        neigh = np.argsort(d, axis=1, kind="stable")[:, :k]
        same[rows] = lab[neigh] == lab[rows, None]
    return float(np.mean(same))


def knn_chance_level(labels: Sequence | np.ndarray) -> float:
    """kNN label agreement expected when labels are shuffled at random.

    A neighbour of a point in group g (size n_g) is another point drawn without replacement from
    the remaining N - 1, so it shares the label with probability (n_g - 1) / (N - 1); averaging
    over points gives sum_g (n_g / N) (n_g - 1) / (N - 1), independent of k.
    """
    lab = np.asarray(labels)
    n = lab.shape[0]
    if n < 2:
        raise ValueError(f"need at least 2 labels, got {n}")
    _, counts = np.unique(lab, return_counts=True)
    return float(np.sum(counts * (counts - 1)) / (n * (n - 1)))


def cluster_quality(
    representations: np.ndarray,
    labels: Sequence | np.ndarray,
    *,
    k: int = 5,
    metric: str = "euclidean",
) -> ClusterQuality:
    """Silhouette and kNN agreement by group, in the representation space ``(N, D)``.

    ``k`` is clipped to N - 1 so that small families still get a number.
    """
    x = _as_matrix(representations)
    lab = _as_labels(labels, x.shape[0])
    n_groups = _need_groups(lab, "cluster quality")
    k_eff = int(min(k, x.shape[0] - 1))
    return ClusterQuality(
        silhouette=silhouette_by_group(x, lab, metric=metric),
        knn_agreement=knn_label_agreement(x, lab, k=k_eff, metric=metric),
        knn_chance=knn_chance_level(lab),
        k=k_eff,
        n_points=int(x.shape[0]),
        n_groups=n_groups,
        metric=metric,
    )
