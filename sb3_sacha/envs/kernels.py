"""Compiled observation kernel (numba), equivalent to :meth:`GridBatch.observe_numpy`, the reference implementation.

Building the observation is the environment's hot path (K x 3 x L x L floats per agent and step); one fused pass
per agent avoids the large temporary index arrays of the vectorised numpy version. Without numba, or with
``SB3_SACHA_BACKEND=numpy``, the numpy version is used.
"""

from __future__ import annotations

import os

import numpy as np

try:  # pragma: no cover - exercised through the backend switch
    import numba

    HAVE_NUMBA = os.environ.get("SB3_SACHA_BACKEND", "numba") != "numpy"
except ImportError:  # pragma: no cover
    numba = None  # type: ignore[assignment]
    HAVE_NUMBA = False


def _observe_fused(  # noqa: C901 - one fused loop on purpose
    rows: np.ndarray,
    position: np.ndarray,
    width: np.ndarray,
    obstacle: np.ndarray,
    occupant: np.ndarray,
    hmap: np.ndarray,
    hmap_minus_cell: np.ndarray,
    key_base: np.ndarray,
    relative: bool,
    own_distance: bool,
    mark_priority: bool,
    priority: np.ndarray,
    lower_mark: np.float32,
    fov: np.ndarray,
    neighbors: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Fill ``fov`` (m, K, 3, L, L) and ``neighbors`` (m, K) for the agents ``rows`` (see ``GridBatch.observe``).

    ``position`` holds flat cells of the padded layout, ``width`` each agent's padded row stride. ``relative``
    subtracts each slot agent's own value and clips to [-1, 1]; ``own_distance`` (with it) then writes
    ``r / (r + 1)`` at the slot agent's own cell, ``r`` its own value (``"relative_distance"``). ``mark_priority``
    writes ``lower_mark`` instead of 1 in the agents channel for the agents whose ``priority`` is below the observer's.
    """
    m, k_slots, _, side, _ = fov.shape
    pad = side // 2
    sentinel = np.iinfo(np.int64).max
    best = np.full((m, k_slots), sentinel, dtype=np.int64)  # sorted keys of the slots found so far
    for ii in numba.prange(m) if HAVE_NUMBA else range(m):
        i = rows[ii]
        corner = position[i] - pad * width[i] - pad  # window's top-left cell
        for k in range(k_slots):
            neighbors[ii, k] = -1
        # one pass over the window: obstacle and agent channels of slot 0, and the K - 1 nearest other agents
        # (smallest (Manhattan rank, index) keys, kept sorted by insertion)
        for dr in range(side):
            start = corner + dr * width[i]
            for dc in range(side):
                cell = start + dc
                fov[ii, 0, 0, dr, dc] = obstacle[cell]
                who = occupant[cell]
                fov[ii, 0, 1, dr, dc] = who >= 0
                if mark_priority and who >= 0 and priority[who] < priority[i]:
                    fov[ii, 0, 1, dr, dc] = lower_mark
                if who >= 0 and who != i:
                    key = key_base[dr * side + dc] + who
                    slot = k_slots - 1
                    if key < best[ii, slot]:
                        while slot > 1 and key < best[ii, slot - 1]:
                            best[ii, slot] = best[ii, slot - 1]
                            neighbors[ii, slot] = neighbors[ii, slot - 1]
                            slot -= 1
                        best[ii, slot] = key
                        neighbors[ii, slot] = who
        neighbors[ii, 0] = i
        for k in range(k_slots):
            j = neighbors[ii, k]
            if j < 0:
                fov[ii, k] = 0.0
                continue
            if k > 0:
                fov[ii, k, 0] = fov[ii, 0, 0]
                fov[ii, k, 1] = fov[ii, 0, 1]
            base = hmap_minus_cell[j] + corner
            reference = hmap[hmap_minus_cell[j] + position[j]] if relative else np.float32(0.0)
            for dr in range(side):
                start = base + dr * width[i]
                for dc in range(side):
                    value = hmap[start + dc]
                    if relative:
                        value = min(max(value - reference, np.float32(-1.0)), np.float32(1.0))
                    fov[ii, k, 2, dr, dc] = value
            if own_distance:
                offset = position[j] - corner  # the slot agent stands inside the window
                fov[ii, k, 2, offset // width[i], offset % width[i]] = reference / (reference + np.float32(1.0))


observe_fused = numba.njit(cache=True, nogil=True, parallel=True)(_observe_fused) if HAVE_NUMBA else None


def _bfs_distances(free: np.ndarray, sources: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """Fill ``out`` (n, rows, cols) with 4-connected BFS distances from each source cell over ``free`` cells."""
    rows, cols = free.shape
    for g in numba.prange(len(sources)) if HAVE_NUMBA else range(len(sources)):
        dist = out[g]
        queue = np.empty(rows * cols, dtype=np.int64)
        r0, c0 = sources[g, 0], sources[g, 1]
        dist[r0, c0] = 0.0
        queue[0] = r0 * cols + c0
        head, tail = 0, 1
        while head < tail:
            cell = queue[head]
            head += 1
            r, c = cell // cols, cell % cols
            nd = dist[r, c] + 1.0
            for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                rr, cc = r + dr, c + dc
                if 0 <= rr < rows and 0 <= cc < cols and free[rr, cc] and dist[rr, cc] == np.inf:
                    dist[rr, cc] = nd
                    queue[tail] = rr * cols + cc
                    tail += 1


bfs_distances = numba.njit(cache=True, nogil=True, parallel=True)(_bfs_distances) if HAVE_NUMBA else None
