"""Random MAPF scenarios in MovingAI ``.scen`` format: seeded generation and writing.

A scenario file holds one agent per line after a ``version 1`` header, with the tab-separated columns
``bucket map width height start_x start_y goal_x goal_y optimal_length`` (x is the column, y the row). As in
the development set of the shared data, the bucket is the agent's index // 10, the map column is the map's file
name (``den312d.map``) and the optimal length is the single-agent shortest-path length, an integer.

Generation: the starts are distinct and drawn uniformly from the free cells; the goals are distinct and drawn
uniformly from the free cells of each start's connected component (on a map of one component, uniformly from the
free cells), so every goal is reachable from its start. A start and its own goal may coincide (length 0), as in
MovingAI's random scenarios. File ``k`` (1-based) of map ``m`` with seed ``s`` uses its own generator,
``numpy.random.default_rng([s, crc32(m), k])``: the files do not depend on how many are generated, and maps
generated with the same seed get unrelated draws. The command line is ``sb3-sacha scen`` (:mod:`sb3_sacha.cli.scen`).

With ``planted_pairs`` > 0 (beyond the paper's protocol, a stress test), the first ``2 * planted_pairs`` agents start
face to face in narrow passages (:class:`~sb3_sacha.envs.jams.PlantedSwaps`) and the others as above.
"""

from __future__ import annotations

import re
import zlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sb3_sacha.common.validation import check_non_negative_int, check_positive_int
from sb3_sacha.envs.heuristics import shortest_path_distances
from sb3_sacha.envs.instances import connected_components
from sb3_sacha.envs.jams import PlantedSwaps
from sb3_sacha.envs.maps import PathLike, ScenarioFile, _check_grid, _map_stem, load_map

__all__ = ["BUCKET_SIZE", "DEFAULT_LABEL", "format_scen", "generate_scenarios", "sample_scenario", "save_scen",
           "scen_filename", "write_scenarios"]

#: agents per bucket: the bucket column holds the agent's index // BUCKET_SIZE
BUCKET_SIZE = 10
#: label of generated files, ``{map}-{label}-{k}.scen``
DEFAULT_LABEL = "dev"
_LABEL = re.compile(r"[A-Za-z_][A-Za-z0-9_.]*")


def check_label(label: str) -> str:
    """``label`` if it can sit in ``{map}-{label}-{k}.scen`` (a letter or ``_`` first, no ``-``), else ValueError."""
    if not isinstance(label, str) or not _LABEL.fullmatch(label):
        raise ValueError(f"label must start with a letter or '_' and hold only letters, digits, '_' and '.', got {label!r}")
    return label


def scen_filename(map_name: str, label: str, index: int) -> str:
    """``{map}-{label}-{index}.scen``, the names :func:`~sb3_sacha.envs.maps.find_scen_files` accepts."""
    return f"{_map_stem(map_name)}-{check_label(label)}-{check_positive_int('index', index)}.scen"


def _file_rng(seed: int, map_name: str, index: int) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(map_name.encode()), index])


def sample_scenario(grid: np.ndarray, agents: int, rng: np.random.Generator, map_name: str,
                    components: np.ndarray | None = None, planted_pairs: int = 0) -> ScenarioFile:
    """One scenario of ``agents`` agents on ``grid`` drawn from ``rng`` (see the module docstring for the rule).

    ``components`` (:func:`~sb3_sacha.envs.instances.connected_components` of ``grid``) may be passed to skip
    recomputing it; ``planted_pairs`` pairs are planted face to face in narrow passages (:class:`PlantedSwaps`).
    """
    grid = _check_grid(grid)
    rows, cols = grid.shape
    labels = (connected_components(grid) if components is None else np.asarray(components)).ravel()
    free = np.flatnonzero(labels >= 0)
    agents = check_positive_int("agents", agents)
    if agents > len(free):
        raise ValueError(f"agents={agents} exceeds the {len(free)} free cells of map {map_name!r}")
    if planted_pairs:
        starts, goals = PlantedSwaps(planted_pairs)(grid, agents, rng)
        return _scenario_file(grid, starts, goals, map_name)
    start_idx = rng.choice(free, size=agents, replace=False)
    goal_idx = np.empty(agents, dtype=np.int64)
    start_labels = labels[start_idx]
    for component in dict.fromkeys(start_labels.tolist()):  # components in order of their first agent
        members = np.flatnonzero(start_labels == component)
        # the starts in a component are distinct cells of it, so it always holds enough distinct goals
        goal_idx[members] = rng.choice(np.flatnonzero(labels == component), size=len(members), replace=False)
    starts = np.stack(np.divmod(start_idx.astype(np.int64), cols), axis=1)
    goals = np.stack(np.divmod(goal_idx, cols), axis=1)
    return _scenario_file(grid, starts, goals, map_name)


def _scenario_file(grid: np.ndarray, starts: np.ndarray, goals: np.ndarray, map_name: str) -> ScenarioFile:
    """The scenario of ``starts`` and ``goals`` on ``grid``, with each agent's single-agent shortest-path length."""
    rows, cols = grid.shape
    agents = len(starts)
    distances = shortest_path_distances(grid, goals)
    lengths = distances[np.arange(agents), starts[:, 0], starts[:, 1]].astype(np.float64)
    if not np.isfinite(lengths).all():  # pragma: no cover - goals are drawn in their start's component
        raise RuntimeError("a generated goal is unreachable from its start")
    for array in (starts, goals, lengths):
        array.setflags(write=False)
    return ScenarioFile(_map_stem(map_name), cols, rows, starts, goals, lengths)


def generate_scenarios(map_name_or_grid: PathLike | np.ndarray, agents: int, files: int = 1, seed: int = 0, *,
                       map_name: str | None = None, planted_pairs: int = 0) -> list[ScenarioFile]:
    """``files`` seeded scenarios of ``agents`` agents each on a map.

    :param map_name_or_grid: a map name (``"den312d"``, looked up like :func:`~sb3_sacha.envs.maps.load_map`), a
        ``.map`` path, or a bool grid (True = obstacle); a grid needs ``map_name``.
    :param agents: agents per file (distinct starts, distinct goals).
    :param files: number of files; file ``k`` is the same whatever ``files`` is.
    :param seed: non-negative integer; the same seed, map and ``k`` always give the same file.
    :param map_name: the map's name as the files record it (default: the stem of the name or path).
    :param planted_pairs: pairs of agents planted face to face in narrow passages (0: none, the paper's protocol).
    """
    if isinstance(map_name_or_grid, np.ndarray):
        grid = _check_grid(map_name_or_grid)
        if map_name is None:
            raise ValueError("generate_scenarios on a grid needs map_name= (the map's name the files record)")
        name = _map_stem(map_name)
    else:
        grid = load_map(map_name_or_grid)
        name = _map_stem(str(map_name if map_name is not None else Path(map_name_or_grid)))
    if not name or any(ch.isspace() for ch in name):
        raise ValueError(f"map name must be non-empty without whitespace, got {name!r}")
    agents, files = check_positive_int("agents", agents), check_positive_int("files", files)
    seed = check_non_negative_int("seed", seed)
    planted_pairs = check_non_negative_int("planted_pairs", planted_pairs)
    components = connected_components(grid)
    return [sample_scenario(grid, agents, _file_rng(seed, name, k), name, components, planted_pairs)
            for k in range(1, files + 1)]


def format_scen(scen: ScenarioFile) -> str:
    """MovingAI ``.scen`` text of ``scen`` (``version 1``, then one tab-separated line per agent, x = column)."""
    lines = ["version 1"]
    for i, (start, goal, length) in enumerate(zip(scen.starts, scen.goals, scen.optimal_lengths)):
        length_text = str(int(length)) if float(length).is_integer() else repr(float(length))
        fields = (i // BUCKET_SIZE, f"{scen.map_name}.map", scen.width, scen.height,
                  int(start[1]), int(start[0]), int(goal[1]), int(goal[0]), length_text)
        lines.append("\t".join(str(field) for field in fields))
    return "\n".join(lines) + "\n"


def save_scen(path: PathLike, scen: ScenarioFile) -> None:
    """Write ``scen`` as a MovingAI ``.scen`` file."""
    Path(path).write_text(format_scen(scen))


def write_scenarios(scenarios: Sequence[ScenarioFile], out_dir: PathLike, label: str = DEFAULT_LABEL,
                    first_index: int = 1) -> list[Path]:
    """Write ``scenarios`` as ``{map}-{label}-{k}.scen`` (k from ``first_index``) into ``out_dir``; the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, scen in enumerate(scenarios, start=first_index):
        path = out / scen_filename(scen.map_name, label, k)
        save_scen(path, scen)
        paths.append(path)
    return paths
