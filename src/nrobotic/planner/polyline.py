"""Arc-length operations on a path given as its vertices.

They do what ``LineString.project`` and ``shapely.ops.substring`` do, without building
geometries: a robot cuts its own path ahead, and the other robots' paths, several
times every control tick. Paths have a few dozen vertices at most, and on so few a
plain loop is several times faster than numpy's per-call overhead.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import pairwise

import numpy as np
import numpy.typing as npt

Point2 = tuple[float, float]
Coords = Sequence[Sequence[float]] | npt.NDArray[np.float64]


def _points(coords: Coords) -> Sequence[Sequence[float]]:
    return coords.tolist() if isinstance(coords, np.ndarray) else coords


def arc_lengths(coords: Coords) -> list[float]:
    """The distance along the path at each vertex (the first is 0)."""
    return _arc(_points(coords))


def _arc(pts: Sequence[Sequence[float]]) -> list[float]:
    s = [0.0]
    for (ax, ay), (bx, by) in pairwise(pts):
        s.append(s[-1] + math.hypot(bx - ax, by - ay))
    return s


def locate(coords: Coords, x: float, y: float) -> float:
    """The distance along the path of its point nearest to (x, y) (the first if tied)."""
    pts = _points(coords)
    best, at, s = math.inf, 0.0, 0.0
    for (ax, ay), (bx, by) in pairwise(pts):
        dx, dy = bx - ax, by - ay
        ll = dx * dx + dy * dy
        t = 0.0 if ll <= 0.0 else min(max(((x - ax) * dx + (y - ay) * dy) / ll, 0.0), 1.0)
        gap = math.hypot(ax + t * dx - x, ay + t * dy - y)
        length = math.sqrt(ll)
        if gap < best:
            best, at = gap, s + t * length
        s += length
    return at


def cut(coords: Coords, start: float, end: float) -> list[Point2] | None:
    """The part of the path from ``start`` to ``end`` metres along it (clamped to the
    path), or None if that part is shorter than a nanometre."""
    pts = _points(coords)
    s = _arc(pts)
    start = min(max(start, 0.0), s[-1])
    end = min(max(end, start), s[-1])
    if end - start <= 1e-9:
        return None
    out: list[Point2] = []
    for i in range(len(pts) - 1):
        s0, s1 = s[i], s[i + 1]
        if s1 <= start or s1 <= s0:
            continue
        (ax, ay), (bx, by) = pts[i], pts[i + 1]
        if not out:
            t = (start - s0) / (s1 - s0)
            out.append((ax + t * (bx - ax), ay + t * (by - ay)))
        if s1 >= end:
            t = (end - s0) / (s1 - s0)
            out.append((ax + t * (bx - ax), ay + t * (by - ay)))
            break
        out.append((bx, by))
    return out
