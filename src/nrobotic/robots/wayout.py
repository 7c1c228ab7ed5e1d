"""The shortest way from where a robot stands to the nearest place out of a region (a
moving object's way), through the free space: a grid search, for a robot that holds
inside such a way long before the object comes (no straight move gets it out of an
aisle, round a shelf's end into the cross-aisle, which is where the way ends).

An 8-connected grid of ``cell``-metre cells within ``reach`` of the start, the free ones
linked to their free neighbours, searched by Dijkstra (``scipy.sparse.csgraph``) for the
nearest cell that is out; the chain of cells back to the start is then cut short
wherever a straight segment checks valid, so the path has a vertex only where it turns.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

Array = npt.NDArray[np.float64]
Mask = npt.NDArray[np.bool_]


def way_out(
    start: Array,
    free: Callable[[Array], Mask],
    out: Callable[[Array], Mask],
    valid: Callable[[Array, Array], Mask],
    reach: float = 12.0,
    cell: float = 0.25,
) -> Array | None:
    """A path ``(k, 2)`` from ``start`` to the nearest point (by the way there) that
    ``out`` accepts, through points ``free`` accepts, its straight segments ones
    ``valid`` (taking ``(n, 2)`` starts and ends) accepts; None if none within
    ``reach``. ``free`` and ``out`` take ``(n, 2)`` points. The start itself counts as
    free (a robot stands there)."""
    if reach <= 0 or cell <= 0:
        raise ValueError(f"reach and cell must be > 0, got {reach}, {cell}")
    p = np.asarray(start, dtype=float).reshape(2)
    n = int(np.ceil(reach / cell))
    side = 2 * n + 1
    ij = np.stack(np.meshgrid(np.arange(-n, n + 1), np.arange(-n, n + 1), indexing="ij"), -1)
    pts = p + ij.reshape(-1, 2) * cell
    inside = np.hypot(*(ij.reshape(-1, 2).T)) * cell <= reach
    ok = inside.copy()
    ok[inside] = np.asarray(free(pts[inside]), dtype=bool)
    s = n * side + n  # the start's cell
    ok[s] = True
    grid = ok.reshape(side, side)
    rows: list[npt.NDArray[np.intp]] = []
    cols: list[npt.NDArray[np.intp]] = []
    weights: list[Array] = []
    index = np.arange(side * side).reshape(side, side)
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a = grid[max(0, -di): side - max(0, di), max(0, -dj): side - max(0, dj)]
        b = grid[max(0, di):, max(0, dj): side + min(0, dj)][: a.shape[0], : a.shape[1]]
        ia = index[max(0, -di): side - max(0, di), max(0, -dj): side - max(0, dj)]
        ib = index[max(0, di):, max(0, dj): side + min(0, dj)][: a.shape[0], : a.shape[1]]
        both = a & b
        rows.append(ia[both])
        cols.append(ib[both])
        weights.append(np.full(int(both.sum()), cell * float(np.hypot(di, dj))))
    r, c, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(weights)
    graph = coo_matrix((w, (r, c)), shape=(side * side, side * side)).tocsr()
    dist, pred = dijkstra(graph, directed=False, indices=s, return_predecessors=True)
    reached = np.flatnonzero(np.isfinite(dist) & ok)
    if len(reached) == 0:
        return None
    good = reached[np.asarray(out(pts[reached]), dtype=bool)]
    if len(good) == 0:
        return None
    goal = int(good[np.argmin(dist[good])])
    chain = [goal]
    while chain[-1] != s:
        chain.append(int(pred[chain[-1]]))
    cells = pts[chain[::-1]]
    cells[0] = p
    return _shortcut(cells, valid)


def _shortcut(chain: Array, valid: Callable[[Array, Array], Mask]) -> Array:
    """``chain`` with each vertex joined straight to the farthest later one the segment
    to which ``valid`` accepts (the next one always: neighbouring free cells)."""
    out = [chain[0]]
    i = 0
    while i < len(chain) - 1:
        later = chain[i + 1:]
        ok = np.asarray(valid(np.repeat(chain[i][None], len(later), 0), later), dtype=bool)
        hits = np.flatnonzero(ok)
        i = i + 1 + (int(hits[-1]) if len(hits) else 0)
        out.append(chain[i])
    return np.asarray(out, dtype=float)
