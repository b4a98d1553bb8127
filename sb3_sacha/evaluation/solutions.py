"""Solution files: one JSON per episode, the format ``benchmark --save-paths`` writes (see docs/evaluation.md).

``{"map": "den312d", "scen": "den312d-dev-1.scen", "n_agents": 8, "max_steps": 256, "paths": [[[row, col], ...]]}``
named ``{scen file stem}-{n_agents}.json``; ``paths[i][t]`` is agent i's cell at time t, and a path shorter than
``max_steps + 1`` means the agent stays at its last cell. Extra keys (``policy``, ``collisions``...) are allowed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from sb3_sacha.common.atomic import atomic_file

__all__ = ["REQUIRED_KEYS", "make_solution", "read_solution", "solution_filename", "trim_paths", "write_json_atomic"]

REQUIRED_KEYS = ("map", "scen", "n_agents", "max_steps", "paths")


def solution_filename(scen: str | os.PathLike, n_agents: int) -> str:
    """``{scen file stem}-{n_agents}.json``."""
    return f"{Path(scen).stem}-{int(n_agents)}.json"


def trim_paths(paths: np.ndarray) -> list[list[list[int]]]:
    """(n, T, 2) paths as lists, each cut after the last change of its cell (the rest is implied by the format)."""
    paths = np.asarray(paths)
    if paths.shape[1] < 2:
        return paths.tolist()
    moved = (paths[:, 1:] != paths[:, :-1]).any(axis=2)  # (n, T - 1)
    ends = np.where(moved.any(axis=1), moved.shape[1] - np.argmax(moved[:, ::-1], axis=1), 0) + 1
    return [paths[i, :end].tolist() for i, end in enumerate(ends)]


def make_solution(map_name: str, scen: str | os.PathLike, max_steps: int, paths: np.ndarray, **extra: Any) -> dict[str, Any]:
    """The solution record of one episode; ``paths`` (n, T, 2) are trimmed with :func:`trim_paths`."""
    trimmed = trim_paths(paths)
    return {"map": map_name, "scen": Path(scen).name, "n_agents": len(trimmed), "max_steps": int(max_steps),
            "paths": trimmed, **extra}


def read_solution(path: str | os.PathLike) -> dict[str, Any]:
    """Load a solution file; ``paths`` becomes a list of (T_i, 2) int64 arrays. ValueError naming the file if malformed."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: not valid JSON ({error})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object")
    missing = [key for key in REQUIRED_KEYS if key not in data]
    if missing:
        raise ValueError(f"{path}: missing key(s) {missing}")
    try:
        paths = [np.asarray(agent, dtype=np.int64).reshape(-1, 2) for agent in data["paths"]]
    except (TypeError, ValueError) as error:
        raise ValueError(f"{path}: paths must be lists of [row, col] pairs ({error})") from None
    if len(paths) != int(data["n_agents"]):
        raise ValueError(f"{path}: n_agents is {data['n_agents']} but the file holds {len(paths)} paths")
    return {**data, "paths": paths}


def write_json_atomic(path: str | os.PathLike, data: Any, indent: int | None = None) -> None:
    """Write ``data`` as JSON through a temporary file in the same folder, then rename it into place."""
    with atomic_file(path) as temporary:
        text = json.dumps(data, indent=indent, separators=None if indent else (",", ":"))
        temporary.write_text(text + "\n")
