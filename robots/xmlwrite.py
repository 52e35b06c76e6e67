"""Writing robot files (MJCF, URDF): numbers, vectors and robot tags as XML attribute text."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from typing import Any

import numpy as np
from lxml import etree

__all__ = ["format_number", "format_vector", "sub_element", "tags_json"]


def format_number(x: float) -> str:
    """``x`` as the shortest text that reads back to the same float; ``"0"`` for +-0."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"cannot write non-finite number {x!r} to MJCF")
    if x == 0.0:
        return "0"  # also folds -0.0, which MuJoCo reads the same
    return repr(x)


def format_vector(xs: Iterable[float]) -> str:
    """Numbers separated by spaces (:func:`format_number` each)."""
    return " ".join(format_number(x) for x in xs)


def tags_json(tags: dict[str, Any]) -> str:
    """Robot tags as sorted JSON (numpy values and tuples as plain JSON); ValueError if a tag
    cannot be written."""
    def convert(obj: Any) -> Any:
        if isinstance(obj, np.generic):
            return obj.item()
        if isinstance(obj, np.ndarray):
            return obj.tolist()
        if isinstance(obj, (tuple, set, frozenset)):
            return list(obj)
        raise TypeError(type(obj).__name__)

    try:
        return json.dumps(tags, sort_keys=True, default=convert)
    except TypeError as exc:
        raise ValueError(
            f"robot tags must be JSON-serialisable to be written to a robot file: {exc}"
        ) from exc


def sub_element(parent: etree._Element, tag: str, **attrs: str) -> etree._Element:
    """A new child ``tag`` of ``parent`` with the attributes given."""
    el = etree.SubElement(parent, tag)
    for k, v in attrs.items():
        el.set(k, v)
    return el
