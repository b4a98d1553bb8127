"""Pictures of whole episodes, drawn like the paper's Fig. 1 with :mod:`sb3_sacha.envs.rendering`.

``paths`` is an integer array ``(n_agents, T + 1, 2)`` of the cells ``(row, col)`` of every agent at every time step.
A GIF holds one frame per time step (a time bar along its bottom edge), a PNG or SVG the final state with the trails.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from sb3_sacha.common.atomic import atomic_file
from sb3_sacha.envs.rendering import BACKGROUND, FOV_BACKGROUND, OBSTACLE, agent_colors, goal_colors, render_rgb

__all__ = ["FORMATS", "MAX_PICTURE_PIXELS", "check_picture_format", "check_picture_size", "episode_frames", "require_pillow",
           "save_episode", "svg_image"]

FORMATS = (".gif", ".png", ".svg")
_BAR = OBSTACLE  # colour of the time bar along the bottom edge of GIF frames


def check_picture_format(path: str | os.PathLike) -> None:
    """ValueError unless ``path`` ends in one of :data:`FORMATS`; ImportError when its format needs pillow and it is
    missing.

    :param path: the picture's file name
    """
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise ValueError(f"{path}: unknown picture format {path.suffix!r}; use one of {', '.join(FORMATS)}")
    if path.suffix.lower() != ".svg":
        require_pillow()


#: the most pixels one picture (a GIF frame) may have: 10^8, 300 MB of RGB, far above any map drawn at a readable size
MAX_PICTURE_PIXELS = 100_000_000


def check_picture_size(grid_shape: tuple[int, ...], cell_size: int, option: str = "cell_size") -> None:
    """ValueError, before any episode runs, when a ``grid_shape`` map drawn at ``cell_size`` pixels per cell would
    exceed :data:`MAX_PICTURE_PIXELS`; the message names ``option`` and the largest cell size that fits.

    :param grid_shape: (rows, cols) of the map
    :param cell_size: pixels per cell
    :param option: the argument or option that set the cell size
    """
    rows, cols = int(grid_shape[0]), int(grid_shape[1])
    if rows * cols * cell_size * cell_size > MAX_PICTURE_PIXELS:
        largest = math.isqrt(MAX_PICTURE_PIXELS // (rows * cols))
        raise ValueError(f"{option} {cell_size}: a {rows} x {cols} map would be a {rows * cell_size} x {cols * cell_size} "
                         f"picture, above {MAX_PICTURE_PIXELS:,} pixels; use at most {largest}")


def require_pillow() -> None:
    """ImportError (one line, with the pip command) when pillow, which writes PNG and GIF, is missing."""
    try:
        import PIL  # noqa: F401
    except ImportError:
        raise ImportError("rendering PNG or GIF needs pillow: pip install 'sb3-sacha[render]'") from None


def _mark_time(frame: np.ndarray, t: int, steps: int) -> None:
    """A time bar along the bottom pixel row; it also keeps consecutive frames distinct (pillow merges equal ones)."""
    width = frame.shape[1]
    frame[-1, : int(np.ceil(width * t / max(steps, 1)))] = _BAR
    if width <= steps:  # the bar may not grow every frame: alternate the last pixel
        frame[-1, -1] = _BAR if t % 2 else BACKGROUND


def episode_frames(grid: np.ndarray, goals: np.ndarray, paths: np.ndarray, cell_size: int = 12, trails: bool = True,
                   fov: tuple[int, int] | None = None, time_bar: bool = True) -> list[np.ndarray]:
    """RGB frames of every time step 0..T (T + 1 frames) of an episode.

    :param grid: the obstacle grid
    :param goals: (n, 2) goal cells
    :param paths: (n, T + 1, 2) the episode's cells
    :param cell_size: pixels per cell
    :param trails: draw each agent's trail so far
    :param fov: (agent, L) whose field of view is shaded, or None
    :param time_bar: draw the time bar along the bottom edge
    :return: T + 1 images (rows * cell_size, cols * cell_size, 3)
    """
    steps = paths.shape[1] - 1
    frames = []
    for t in range(steps + 1):
        frame = render_rgb(grid, paths[:, t], goals, cell_size=cell_size,
                           trails=list(paths[:, : t + 1]) if trails else None, fov=fov)
        if time_bar:
            _mark_time(frame, t, steps)
        frames.append(frame)
    return frames


def _hex(color: np.ndarray) -> str:
    return "#" + "".join(f"{int(v):02x}" for v in color)


def svg_image(grid: np.ndarray, goals: np.ndarray, paths: np.ndarray, cell_size: int = 12, trails: bool = True,
              fov: tuple[int, int] | None = None) -> str:
    """The final state of an episode as SVG text, ``cols * cell_size`` x ``rows * cell_size`` pixels.

    :param grid: the obstacle grid
    :param goals: (n, 2) goal cells
    :param paths: (n, T + 1, 2) the episode's cells
    :param cell_size: pixels per cell
    :param trails: draw the agents' trails
    :param fov: (agent, L) whose field of view is shaded, or None
    :return: the SVG document
    """
    grid = np.asarray(grid, dtype=bool)
    rows, cols = grid.shape
    n, s = len(goals), cell_size
    colors, fills = agent_colors(n), goal_colors(agent_colors(n))
    final = paths[:, -1]
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{cols * s}" height="{rows * s}" '
             f'viewBox="0 0 {cols * s} {rows * s}">',
             f'<rect width="{cols * s}" height="{rows * s}" fill="{_hex(BACKGROUND)}"/>']
    if fov is not None:
        agent, size = fov
        r0, c0 = final[agent] - size // 2
        top, left = max(r0, 0), max(c0, 0)
        bottom, right = min(r0 + size, rows), min(c0 + size, cols)
        parts.append(f'<rect x="{left * s}" y="{top * s}" width="{(right - left) * s}" height="{(bottom - top) * s}" '
                     f'fill="{_hex(FOV_BACKGROUND)}" stroke="{_hex(colors[agent])}"/>')
    for r in range(rows):  # obstacles as horizontal runs
        padded = np.concatenate([[False], grid[r], [False]])
        edges = np.flatnonzero(padded[1:] != padded[:-1])
        for start, stop in zip(edges[::2], edges[1::2]):
            parts.append(f'<rect x="{start * s}" y="{r * s}" width="{(stop - start) * s}" height="{s}" '
                         f'fill="{_hex(OBSTACLE)}"/>')
    inset = max(1, round(s * 0.12))
    for i in range(n - 1, -1, -1):
        r, c = goals[i]
        parts.append(f'<rect x="{c * s + inset}" y="{r * s + inset}" width="{s - 2 * inset}" height="{s - 2 * inset}" '
                     f'fill="{_hex(fills[i])}" stroke="{_hex(colors[i])}"/>')
    if trails:
        for i in range(n):
            points = " ".join(f"{c * s + s / 2:g},{r * s + s / 2:g}" for r, c in paths[i])
            parts.append(f'<polyline points="{points}" fill="none" stroke="{_hex(colors[i])}" '
                         f'stroke-width="{max(1, s // 8)}"/>')
    for i in range(n - 1, -1, -1):
        r, c = final[i]
        parts.append(f'<circle cx="{c * s + s / 2:g}" cy="{r * s + s / 2:g}" r="{0.4 * s:g}" fill="{_hex(colors[i])}" '
                     f'stroke="#1e1e1e"/>')
    parts.append("</svg>")
    return "\n".join(parts) + "\n"


def save_episode(out: str | os.PathLike, grid: np.ndarray, goals: np.ndarray, paths: np.ndarray, cell_size: int = 12,
                 trails: bool = True, fov: tuple[int, int] | None = None, fps: float = 4.0) -> None:
    """Write the picture of an episode by the suffix of ``out`` (:data:`FORMATS`), through a temporary file in the same
    folder renamed into place at the end (an :class:`~sb3_sacha.common.atomic.OutputError` names ``out``).

    :param out: the picture's path: ``.gif`` (every step), ``.png`` or ``.svg`` (the final state)
    :param grid: the obstacle grid
    :param goals: (n, 2) goal cells
    :param paths: (n, T + 1, 2) the episode's cells
    :param cell_size: pixels per cell
    :param trails: draw the agents' trails
    :param fov: (agent, L) whose field of view is shaded, or None
    :param fps: GIF frames per second
    """
    out = Path(out)
    check_picture_format(out)
    suffix = out.suffix.lower()
    with atomic_file(out) as temporary:
        if suffix == ".svg":
            temporary.write_text(svg_image(grid, goals, paths, cell_size, trails, fov))
            return
        from PIL import Image

        if suffix == ".png":
            frame = render_rgb(grid, paths[:, -1], goals, cell_size=cell_size, trails=list(paths) if trails else None,
                               fov=fov)
            Image.fromarray(frame).save(temporary, format="PNG")
        else:
            images = [Image.fromarray(frame) for frame in episode_frames(grid, goals, paths, cell_size, trails, fov)]
            images[0].save(temporary, format="GIF", save_all=True, append_images=images[1:],
                           duration=max(1, round(1000 / fps)), loop=0)
