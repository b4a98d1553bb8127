"""Rendering of MAPF states as text and RGB images.

Pure functions over plain arrays, with no dependency on the environment classes:

* ``grid``: 2-D array of shape ``(rows, cols)``; a true / non-zero cell is an obstacle.
* ``positions`` and ``goals``: integer arrays of shape ``(n_agents, 2)`` holding ``(row, col)`` cells.

:func:`render_rgb` uses numpy only, so it is fast and always available; :func:`save_image` needs pillow
(``pip install sb3-sacha[render]``).
"""

from __future__ import annotations

import colorsys
import os
from collections.abc import Sequence

import numpy as np

from sb3_sacha.common.validation import check_non_negative_int, check_positive_int, is_integer

__all__ = [
    "AGENT_ON_GOAL_SYMBOL",
    "AGENT_SYMBOLS",
    "BACKGROUND",
    "FOV_BACKGROUND",
    "FREE_SYMBOL",
    "GOAL_SYMBOLS",
    "GRID_LINE",
    "OBSTACLE",
    "OBSTACLE_SYMBOL",
    "agent_colors",
    "agent_symbol",
    "goal_colors",
    "goal_symbol",
    "render_ansi",
    "render_rgb",
    "save_image",
]

# --- colours (RGB, uint8) -------------------------------------------------------------------------------------------
BACKGROUND = np.array([246, 246, 243], dtype=np.uint8)  # free cell
FOV_BACKGROUND = np.array([255, 236, 179], dtype=np.uint8)  # free cell inside the highlighted field of view
OBSTACLE = np.array([52, 52, 58], dtype=np.uint8)
GRID_LINE = np.array([222, 222, 218], dtype=np.uint8)
_OUTLINE = np.array([30, 30, 30], dtype=np.uint8)  # agent circle outline
_GOAL_WHITE_MIX = 0.55  # goal squares: agent colour mixed with this much white

# tab10 without its grey: saturated, well separated, colour-blind friendlier than a plain HSV wheel.
_BASE_PALETTE = np.array(
    [
        [31, 119, 180],  # blue
        [255, 127, 14],  # orange
        [44, 160, 44],  # green
        [214, 39, 40],  # red
        [148, 103, 189],  # purple
        [140, 86, 75],  # brown
        [227, 119, 194],  # pink
        [188, 189, 34],  # olive
        [23, 190, 207],  # cyan
    ],
    dtype=np.uint8,
)
# (saturation, value) pairs cycled for the generated colours after the base palette.
_SV_CYCLE = ((0.85, 0.90), (0.65, 0.70), (0.75, 0.95), (0.90, 0.60))
_GOLDEN = 0.6180339887498949

# --- text symbols ---------------------------------------------------------------------------------------------------
OBSTACLE_SYMBOL = "@"
FREE_SYMBOL = "."
AGENT_ON_GOAL_SYMBOL = "*"
AGENT_SYMBOLS = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
GOAL_SYMBOLS = "abcdefghijklmnopqrstuvwxyz"


def agent_colors(n: int) -> np.ndarray:
    """Distinct, stable colours for ``n`` agents, as a ``(n, 3)`` uint8 array.

    The first nine are the tab10 palette without its grey; the rest walk the hue circle by the golden angle
    while cycling a few saturation / value levels. ``agent_colors(n)[:k]`` equals ``agent_colors(k)``, and
    every colour keeps a chroma (max minus min channel) of at least 60, so none is close to white, black or
    the grey of obstacles, background and grid lines.
    """
    n = check_non_negative_int("n", n)
    out = np.empty((n, 3), dtype=np.uint8)
    n_base = min(n, len(_BASE_PALETTE))
    out[:n_base] = _BASE_PALETTE[:n_base]
    for i in range(n_base, n):
        j = i - len(_BASE_PALETTE)
        hue = (0.07 + j * _GOLDEN) % 1.0
        sat, val = _SV_CYCLE[j % len(_SV_CYCLE)]
        out[i] = np.round(np.array(colorsys.hsv_to_rgb(hue, sat, val)) * 255.0)
    return out


def goal_colors(colors: np.ndarray) -> np.ndarray:
    """Fill colour of the goal squares for agent ``colors``: each colour lightened towards white."""
    colors = np.asarray(colors, dtype=np.float64)
    return np.round(colors * (1.0 - _GOAL_WHITE_MIX) + 255.0 * _GOAL_WHITE_MIX).astype(np.uint8)


def agent_symbol(i: int) -> str:
    """Text symbol of agent ``i``: ``A``..``Z``, cycled."""
    return AGENT_SYMBOLS[i % len(AGENT_SYMBOLS)]


def goal_symbol(i: int) -> str:
    """Text symbol of agent ``i``'s goal: the lowercase of its agent symbol."""
    return GOAL_SYMBOLS[i % len(GOAL_SYMBOLS)]


# --- validation -----------------------------------------------------------------------------------------------------
def _as_grid(grid: np.ndarray) -> np.ndarray:
    arr = np.asarray(grid)
    if arr.ndim != 2 or 0 in arr.shape:
        raise ValueError(f"grid must be a non-empty 2-D array (rows, cols), got shape {arr.shape}")
    if not (arr.dtype == bool or np.issubdtype(arr.dtype, np.number)):
        raise ValueError(f"grid must be boolean or numeric (non-zero = obstacle), got dtype {arr.dtype}")
    return arr.astype(bool)


def _as_cells(name: str, cells: np.ndarray | Sequence, shape: tuple[int, int]) -> np.ndarray:
    arr = np.asarray(cells)
    if arr.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n_agents, 2) of (row, col) cells, got shape {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.integer) or (np.issubdtype(arr.dtype, np.floating) and np.all(arr == np.round(arr)))):
        raise ValueError(f"{name} must hold integer (row, col) cells, got dtype {arr.dtype}")
    arr = arr.astype(np.int64)
    rows, cols = shape
    bad = (arr[:, 0] < 0) | (arr[:, 0] >= rows) | (arr[:, 1] < 0) | (arr[:, 1] >= cols)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name}[{i}] = {tuple(arr[i].tolist())} lies outside the {rows} x {cols} grid")
    return arr


def _as_state(grid, positions, goals) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    grid = _as_grid(grid)
    positions = _as_cells("positions", positions, grid.shape)
    goals = _as_cells("goals", goals, grid.shape)
    if positions.shape != goals.shape:
        raise ValueError(f"positions and goals must have the same shape, got {positions.shape} and {goals.shape}")
    return grid, positions, goals


# --- text -----------------------------------------------------------------------------------------------------------
def render_ansi(grid: np.ndarray, positions: np.ndarray, goals: np.ndarray, color: bool = False) -> str:
    """The state as text: one line per grid row, one character per cell.

    Legend:

    * ``@`` obstacle, ``.`` free cell;
    * ``A``..``Z``: agent ``i`` is drawn as ``AGENT_SYMBOLS[i % 26]`` (agent 0 is ``A``, agent 25 is ``Z``,
      agent 26 is ``A`` again);
    * ``a``..``z``: the goal of agent ``i`` is the lowercase of its agent symbol (agent 0's goal is ``a``);
    * ``*``: an agent standing on its own goal.

    An agent hides any goal under it; where several agents (or goals) share a cell, the lowest index is shown.
    With 26 or more agents the letters repeat; ``color=True`` then tells them apart by wrapping each agent,
    goal and ``*`` symbol in a 24-bit ANSI colour escape in that agent's :func:`agent_colors` colour (the
    characters per line then exceed ``cols``). The string has no trailing newline.
    """
    grid, positions, goals = _as_state(grid, positions, goals)
    rows, cols = grid.shape
    n = len(positions)
    chars = np.where(grid, OBSTACLE_SYMBOL, FREE_SYMBOL).astype("<U32")
    palette = agent_colors(n) if color else None

    def paint(symbol: str, i: int) -> str:
        if palette is None:
            return symbol
        r, g, b = (int(v) for v in palette[i])
        return f"\x1b[1;38;2;{r};{g};{b}m{symbol}\x1b[0m"

    # Reverse order so that the lowest index ends on top; agents after goals so that they hide them.
    for i in range(n - 1, -1, -1):
        r, c = goals[i]
        chars[r, c] = paint(goal_symbol(i), i)
    for i in range(n - 1, -1, -1):
        r, c = positions[i]
        on_goal = r == goals[i, 0] and c == goals[i, 1]
        chars[r, c] = paint(AGENT_ON_GOAL_SYMBOL if on_goal else agent_symbol(i), i)
    return "\n".join("".join(chars[r]) for r in range(rows))


# --- images ---------------------------------------------------------------------------------------------------------
def _disc_masks(cell_size: int) -> tuple[np.ndarray, np.ndarray]:
    """(fill, outline) boolean masks of the agent disc inside one cell."""
    if cell_size < 5:
        full = np.ones((cell_size, cell_size), dtype=bool)
        return full, np.zeros_like(full)
    centre = (cell_size - 1) / 2.0
    yy, xx = np.mgrid[0:cell_size, 0:cell_size]
    dist = np.hypot(yy - centre, xx - centre)
    radius = 0.40 * cell_size
    outline_width = max(1.0, cell_size / 12.0)
    disc = dist <= radius
    return disc & (dist <= radius - outline_width), disc & (dist > radius - outline_width)


def _square_masks(cell_size: int) -> tuple[np.ndarray, np.ndarray]:
    """(fill, outline) boolean masks of the goal square inside one cell."""
    if cell_size < 5:
        full = np.ones((cell_size, cell_size), dtype=bool)
        return full, np.zeros_like(full)
    inset = max(1, round(cell_size * 0.12))
    width = max(1, cell_size // 8)
    square = np.zeros((cell_size, cell_size), dtype=bool)
    square[inset : cell_size - inset, inset : cell_size - inset] = True
    inner = np.zeros_like(square)
    inner[inset + width : cell_size - inset - width, inset + width : cell_size - inset - width] = True
    return inner, square & ~inner


def _paint(img: np.ndarray, cell: np.ndarray, cell_size: int, mask: np.ndarray, color: np.ndarray) -> None:
    r, c = int(cell[0]), int(cell[1])
    block = img[r * cell_size : (r + 1) * cell_size, c * cell_size : (c + 1) * cell_size]
    block[mask] = color


def _check_fov(fov, n: int) -> tuple[int, int]:
    try:
        index, size = fov
    except (TypeError, ValueError):
        raise ValueError(f"fov must be a pair (agent_index, L), got {fov!r}") from None
    for name, value in (("agent_index", index), ("L", size)):
        if not is_integer(value):
            raise ValueError(f"fov {name} must be an integer, got {value!r}")
    if not 0 <= index < n:
        raise ValueError(f"fov agent_index {index} out of range for {n} agents")
    if size < 1:
        raise ValueError(f"fov L must be >= 1, got {size}")
    return int(index), int(size)


def _draw_trail(img: np.ndarray, path: np.ndarray, cell_size: int, color: np.ndarray) -> None:
    """Thin polyline through the centres of the cells of ``path``, with a dot on each cell."""
    height, width = img.shape[:2]
    centres = path * cell_size + cell_size // 2
    thickness = max(1, cell_size // 8)
    lo, hi = -(thickness // 2), thickness - thickness // 2
    pts = [centres[:1]]
    for a, b in zip(centres[:-1], centres[1:], strict=True):
        steps = int(np.abs(b - a).max())
        if steps:
            t = np.arange(1, steps + 1, dtype=np.float64)[:, None] / steps
            pts.append(np.round(a + (b - a) * t).astype(np.int64))
    line = np.concatenate(pts)
    for dy in range(lo, hi):
        for dx in range(lo, hi):
            ys = np.clip(line[:, 0] + dy, 0, height - 1)
            xs = np.clip(line[:, 1] + dx, 0, width - 1)
            img[ys, xs] = color
    dot = thickness + 1 if cell_size >= 6 else 0
    for dy in range(lo - dot // 2, hi + dot - dot // 2):
        for dx in range(lo - dot // 2, hi + dot - dot // 2):
            ys = np.clip(centres[:, 0] + dy, 0, height - 1)
            xs = np.clip(centres[:, 1] + dx, 0, width - 1)
            img[ys, xs] = color


def render_rgb(
    grid: np.ndarray,
    positions: np.ndarray,
    goals: np.ndarray,
    cell_size: int = 12,
    trails: Sequence[np.ndarray | None] | None = None,
    fov: tuple[int, int] | None = None,
) -> np.ndarray:
    """The state as an RGB image of shape ``(rows * cell_size, cols * cell_size, 3)``, dtype uint8.

    Drawn in the style of Fig. 1 of the SACHA paper: a light background (:data:`BACKGROUND`) with faint grid
    lines, dark obstacles (:data:`OBSTACLE`), agent ``i``'s goal as a square in its colour
    (``agent_colors(n)[i]``) lightened (:func:`goal_colors`) and outlined in the full colour, and agent ``i`` as
    a filled disc in its colour with a dark outline. The centre pixel of a cell is thus the agent colour for an
    occupied cell, the goal colour for an unoccupied goal, and otherwise the background or obstacle colour.

    Args:
        grid: ``(rows, cols)`` obstacle grid (true / non-zero = obstacle).
        positions: ``(n, 2)`` agent cells ``(row, col)``.
        goals: ``(n, 2)`` goal cells.
        cell_size: pixels per cell side (>= 1; below 5 cells are drawn as flat squares without outlines).
        trails: optional sequence of ``n`` paths (``(T_i, 2)`` arrays of cells, or ``None`` to skip one),
            drawn as thin lines in the agent's colour through the cell centres, with a dot on each cell.
        fov: optional ``(agent_index, L)``: the free cells of that agent's ``L x L`` field of view (centred on
            it, rows and columns ``pos - L // 2`` to ``pos - L // 2 + L - 1``, clipped to the grid) are shaded
            with :data:`FOV_BACKGROUND` and the window is outlined in the agent's colour.
    """
    grid, positions, goals = _as_state(grid, positions, goals)
    cell_size = check_positive_int("cell_size", cell_size)
    rows, cols = grid.shape
    n = len(positions)
    colors = agent_colors(n)

    free_color = np.broadcast_to(BACKGROUND, (rows, cols, 3)).copy()
    window = None
    fov_index = 0
    if fov is not None:
        fov_index, size = _check_fov(fov, n)
        r0, c0 = positions[fov_index] - size // 2
        window = (max(r0, 0), min(r0 + size, rows), max(c0, 0), min(c0 + size, cols))
        free_color[window[0] : window[1], window[2] : window[3]] = FOV_BACKGROUND
    cell_colors = np.where(grid[:, :, None], OBSTACLE, free_color)
    img = np.repeat(np.repeat(cell_colors, cell_size, axis=0), cell_size, axis=1)

    if cell_size >= 8:  # faint grid lines on the top/left edge of each free cell
        line_rows = np.zeros(rows * cell_size, dtype=bool)
        line_rows[::cell_size] = True
        line_cols = np.zeros(cols * cell_size, dtype=bool)
        line_cols[::cell_size] = True
        free_px = ~np.repeat(np.repeat(grid, cell_size, axis=0), cell_size, axis=1)
        img[(line_rows[:, None] | line_cols[None, :]) & free_px] = GRID_LINE

    if window is not None:
        top, bottom, left, right = (v * cell_size for v in window)
        fov_color = colors[fov_index]
        img[top, left:right] = fov_color
        img[bottom - 1, left:right] = fov_color
        img[top:bottom, left] = fov_color
        img[top:bottom, right - 1] = fov_color

    if trails is not None:
        if len(trails) != n:
            raise ValueError(f"trails must hold one path (or None) per agent: got {len(trails)} for {n} agents")
        for i, path in enumerate(trails):
            if path is None:
                continue
            cells = _as_cells(f"trails[{i}]", path, grid.shape)
            if len(cells):
                _draw_trail(img, cells, cell_size, colors[i])

    goal_fill, goal_outline = _square_masks(cell_size)
    fills = goal_colors(colors)
    for i in range(n - 1, -1, -1):
        _paint(img, goals[i], cell_size, goal_fill, fills[i])
        _paint(img, goals[i], cell_size, goal_outline, colors[i])

    disc_fill, disc_outline = _disc_masks(cell_size)
    for i in range(n - 1, -1, -1):
        _paint(img, positions[i], cell_size, disc_outline, _OUTLINE)
        _paint(img, positions[i], cell_size, disc_fill, colors[i])
    return img


def save_image(path: str | os.PathLike, rgb: np.ndarray) -> None:
    """Write an ``(H, W, 3)`` (or RGBA ``(H, W, 4)``) uint8 image as PNG (needs pillow)."""
    arr = np.asarray(rgb)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4) or 0 in arr.shape:
        raise ValueError(f"rgb must have shape (H, W, 3) or (H, W, 4), got {arr.shape}")
    if arr.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8, got dtype {arr.dtype}")
    try:
        from PIL import Image
    except ImportError as exc:
        raise ImportError("save_image needs pillow: pip install sb3-sacha[render]") from exc
    Image.fromarray(np.ascontiguousarray(arr)).save(os.fspath(path), format="PNG")
