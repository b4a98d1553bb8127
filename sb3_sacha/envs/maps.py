"""MovingAI benchmark maps and scenarios: parsing, lookup, saving and random generation.

The maps and scenarios come from the MovingAI MAPF benchmark (https://movingai.com/benchmarks/mapf). Grids are
boolean arrays of shape (rows, cols) with True marking an obstacle; cells are (row, col) pairs.

Bare names are looked up in the folders of ``$SB3_SACHA_MAPS`` / ``$SB3_SACHA_SCENS``, then the current folder, then
the data shipped inside the package (:data:`SHIPPED_MAPS_DIR`: the six maps of the paper's protocol and its harder
variants; :data:`SHIPPED_SCEN_DIR`: a development set made by :mod:`sb3_sacha.envs.scenarios`).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sb3_sacha.common.validation import check_positive_int

MAPS_PATH_ENV = "SB3_SACHA_MAPS"
SCEN_PATH_ENV = "SB3_SACHA_SCENS"
BENCHMARK_URL = "https://movingai.com/benchmarks/mapf"
#: package data: the MovingAI maps and the development scenarios shipped with sb3-sacha (the last lookup places)
DATA_DIR = Path(__file__).resolve().parent.parent / "data"
SHIPPED_MAPS_DIR = DATA_DIR / "maps"
SHIPPED_SCEN_DIR = DATA_DIR / "scen"
_SHIPPED_DIRS = {MAPS_PATH_ENV: SHIPPED_MAPS_DIR, SCEN_PATH_ENV: SHIPPED_SCEN_DIR}

FREE_CHARS = frozenset(".G")
OBSTACLE_CHARS = frozenset("@OTSW")
_HEADER_KEYS = ("type", "height", "width")
_SCEN_FIELDS = 9

PathLike = str | os.PathLike
SeedLike = int | np.random.Generator | None

__all__ = [
    "BENCHMARK_URL",
    "MAPS_PATH_ENV",
    "SCEN_PATH_ENV",
    "SHIPPED_MAPS_DIR",
    "SHIPPED_SCEN_DIR",
    "ScenarioFile",
    "check_scen_matches_map",
    "find_scen_files",
    "load_map",
    "load_scen",
    "parse_map",
    "parse_scen",
    "random_grid",
    "read_scen",
    "sample_density",
    "save_map",
]


# ----------------------------------------------------------------------------------------------------------- lookup
def user_dirs(env_var: str) -> list[Path]:
    """Directories listed (os.pathsep-separated) in ``env_var``, followed by the current directory."""
    listed = [Path(entry) for entry in os.environ.get(env_var, "").split(os.pathsep) if entry]
    return [*listed, Path.cwd()]


def shipped_dir(env_var: str) -> Path | None:
    """The package's own data folder for ``env_var`` (maps or scenarios), None for other variables."""
    return _SHIPPED_DIRS.get(env_var)


def search_dirs(env_var: str) -> list[Path]:
    """Lookup order for bare names: the dirs of ``env_var``, the current directory, then the shipped data folder."""
    shipped = shipped_dir(env_var)
    return [*user_dirs(env_var), *([shipped] if shipped is not None else [])]


def resolve_data_file(path_or_name: PathLike, suffix: str, env_var: str) -> Path:
    """Resolve an existing path, or a bare name (``suffix`` optional) through :func:`search_dirs` (``env_var``, cwd,
    the shipped folder)."""
    given = Path(path_or_name)
    if given.is_file():
        return given
    looked = [given]
    if given.name == str(path_or_name):  # a bare name: no directory part
        filename = given.name if given.name.endswith(suffix) else given.name + suffix
        for directory in search_dirs(env_var):
            candidate = directory / filename
            if candidate.is_file():
                return candidate
            looked.append(candidate)
    places = "\n  ".join(str(p) for p in dict.fromkeys(looked))
    raise FileNotFoundError(
        f"{suffix} file {str(path_or_name)!r} not found; looked in:\n  {places}\n"
        f"Set ${env_var} to an {os.pathsep!r}-separated list of directories holding the files. "
        f"They come from the MovingAI MAPF benchmark ({BENCHMARK_URL})."
    )


# ------------------------------------------------------------------------------------------------------------- maps
def _header_value(lines: list[str], index: int, key: str, source: str) -> str:
    """The value of header line ``index`` (0-based), which must read ``key <value>``."""
    if index >= len(lines):
        raise ValueError(f"{source}:{index + 1}: missing header line {key!r}")
    parts = lines[index].split()
    if len(parts) != 2 or parts[0].lower() != key:
        raise ValueError(f"{source}:{index + 1}: expected '{key} <value>', got {lines[index]!r}")
    return parts[1]


def _header_size(lines: list[str], index: int, key: str, source: str) -> int:
    """A positive integer header value (``height`` or ``width``)."""
    value = _header_value(lines, index, key, source)
    try:
        size = int(value)
    except ValueError:
        raise ValueError(f"{source}:{index + 1}: {key} must be an integer, got {value!r}") from None
    if size < 1:
        raise ValueError(f"{source}:{index + 1}: {key} must be positive, got {size}")
    return size


def _parse_row(row: str, width: int, lineno: int, source: str) -> np.ndarray:
    """One map row as a boolean obstacle vector."""
    if len(row) != width:
        raise ValueError(f"{source}:{lineno}: map row has {len(row)} cells, expected width {width}")
    bad = set(row) - FREE_CHARS - OBSTACLE_CHARS
    if bad:
        column = min(row.index(ch) for ch in bad)
        raise ValueError(f"{source}:{lineno}: invalid map character {row[column]!r} at column {column}")
    return np.array([ch in OBSTACLE_CHARS for ch in row], dtype=bool)


def parse_map(text: str, source: str = "<string>") -> np.ndarray:
    """Parse MovingAI ``.map`` text into a bool obstacle grid of shape (height, width)."""
    lines = [line.rstrip() for line in text.splitlines()]
    _header_value(lines, 0, "type", source)
    height = _header_size(lines, 1, "height", source)
    width = _header_size(lines, 2, "width", source)
    if len(lines) < 4 or lines[3].strip().lower() != "map":
        raise ValueError(f"{source}:4: expected the line 'map' after the header")
    rows = lines[4 : 4 + height]
    if len(rows) < height:
        raise ValueError(f"{source}:{len(lines) + 1}: map has {len(rows)} rows, expected height {height}")
    extra = next((i for i, line in enumerate(lines[4 + height :], start=5 + height) if line), None)
    if extra is not None:
        raise ValueError(f"{source}:{extra}: unexpected content after the {height} map rows")
    return np.stack([_parse_row(row, width, lineno, source) for lineno, row in enumerate(rows, start=5)])


def load_map(path_or_name: PathLike) -> np.ndarray:
    """Load a ``.map`` file given by path or by bare name (e.g. ``"den312d"``): ``$SB3_SACHA_MAPS``, cwd, shipped maps."""
    path = resolve_data_file(path_or_name, ".map", MAPS_PATH_ENV)
    return parse_map(path.read_text(), source=str(path))


def _check_grid(grid: np.ndarray) -> np.ndarray:
    """``grid`` as a 2-D bool array, or ValueError."""
    grid = np.asarray(grid)
    if grid.ndim != 2 or grid.dtype != bool or 0 in grid.shape:
        raise ValueError(f"grid must be a non-empty 2-D bool array, got dtype {grid.dtype} shape {grid.shape}")
    return grid


def format_map(grid: np.ndarray) -> str:
    """MovingAI ``.map`` text for ``grid`` (``@`` obstacles, ``.`` free)."""
    grid = _check_grid(grid)
    rows = ("".join(row) for row in np.where(grid, "@", "."))
    return f"type octile\nheight {grid.shape[0]}\nwidth {grid.shape[1]}\nmap\n" + "\n".join(rows) + "\n"


def save_map(path: PathLike, grid: np.ndarray) -> None:
    """Write ``grid`` as a MovingAI ``.map`` file."""
    Path(path).write_text(format_map(grid))


# -------------------------------------------------------------------------------------------------------- scenarios
@dataclass(frozen=True, eq=False)
class ScenarioFile:
    """A parsed ``.scen`` file; ``starts``/``goals`` are read-only int64 (n, 2) arrays of (row, col)."""

    map_name: str
    width: int
    height: int
    starts: np.ndarray
    goals: np.ndarray
    optimal_lengths: np.ndarray

    @property
    def n_agents(self) -> int:
        """Number of agents the file holds."""
        return len(self.starts)


def _scen_record(line: str, lineno: int, source: str) -> tuple[str, int, int, int, int, int, int, float]:
    """(map, width, height, start_x, start_y, goal_x, goal_y, optimal_length) of one scenario line."""
    fields = [field.strip() for field in line.split("\t")]
    if len(fields) != _SCEN_FIELDS:
        raise ValueError(f"{source}:{lineno}: expected {_SCEN_FIELDS} tab-separated fields, got {len(fields)}")
    try:
        int(fields[0])
        width, height, sx, sy, gx, gy = (int(field) for field in fields[2:8])
        optimal = float(fields[8])
    except ValueError as error:
        raise ValueError(f"{source}:{lineno}: malformed scenario line ({error})") from None
    for name, value, bound in (("start_x", sx, width), ("start_y", sy, height), ("goal_x", gx, width), ("goal_y", gy, height)):
        if not 0 <= value < bound:
            raise ValueError(f"{source}:{lineno}: {name}={value} outside the {width}x{height} map")
    return fields[1], width, height, sx, sy, gx, gy, optimal


def _map_stem(name: str) -> str:
    """Map name without directory and ``.map`` suffix."""
    name = Path(name).name
    return name[: -len(".map")] if name.endswith(".map") else name


def parse_scen(text: str, source: str = "<string>") -> ScenarioFile:
    """Parse MovingAI ``.scen`` text (``version 1`` then one agent per line; x = column, y = row)."""
    lines = text.splitlines()
    if not lines or lines[0].split()[:1] != ["version"]:
        raise ValueError(f"{source}:1: expected a 'version' header line")
    records = [(lineno, _scen_record(line, lineno, source)) for lineno, line in enumerate(lines[1:], start=2) if line.strip()]
    if not records:
        raise ValueError(f"{source}: no agents in the scenario file")
    first = records[0][1][:3]
    for lineno, record in records:
        if record[:3] != first:
            raise ValueError(f"{source}:{lineno}: map/size {record[:3]} differs from the first line's {first}")
    table = np.array([record[3:7] for _, record in records], dtype=np.int64)
    arrays = (table[:, [1, 0]], table[:, [3, 2]], np.array([record[7] for _, record in records]))
    for array in arrays:
        array.setflags(write=False)
    return ScenarioFile(_map_stem(first[0]), first[1], first[2], *arrays)


def read_scen(path: PathLike) -> ScenarioFile:
    """Read a ``.scen`` file given by path or by bare name: ``$SB3_SACHA_SCENS``, cwd, shipped scenarios."""
    path = resolve_data_file(path, ".scen", SCEN_PATH_ENV)
    return parse_scen(path.read_text(), source=str(path))


def load_scen(path: PathLike, n_agents: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(starts, goals) of the first ``n_agents`` agents (all if None) as int64 (n, 2) arrays of (row, col)."""
    path = resolve_data_file(path, ".scen", SCEN_PATH_ENV)
    scen = read_scen(path)
    n_agents = scen.n_agents if n_agents is None else check_positive_int("n_agents", n_agents)
    if n_agents > scen.n_agents:
        raise ValueError(f"{path}: asked for {n_agents} agents but the file holds only {scen.n_agents}")
    return scen.starts[:n_agents].copy(), scen.goals[:n_agents].copy()


def find_scen_files(map_name: str, scen_dir: PathLike | None = None, label: str | None = None) -> list[Path]:
    """``{map_name}-*.scen`` files in ``scen_dir``, by trailing integer.

    Only ``{map}-{k}.scen`` and ``{map}-{label}-{k}.scen`` with a non-numeric label match, so that the files of
    ``random-32-32-10`` are not taken for files of a map called ``random-32-32``; ``label`` keeps only
    ``{map}-{label}-{k}.scen``. Without ``scen_dir``: the files of the map in the ``$SB3_SACHA_SCENS`` dirs and the
    cwd, or, when those hold none, the shipped scenarios (never a mix of both).
    """
    stem = _map_stem(map_name)
    middle = "(?:[^-\\d][^-]*-)?" if label is None else re.escape(label) + "-"
    pattern = re.compile(rf"{re.escape(stem)}-{middle}(\d+)\.scen")

    def matching(dirs: list[Path]) -> list[Path]:
        found = {path.resolve(): path for directory in dirs for path in directory.glob(f"{stem}-*.scen")}
        keyed = [(int(match.group(1)), path.name, path) for path in found.values() if (match := pattern.fullmatch(path.name))]
        return [path for _, _, path in sorted(keyed, key=lambda item: item[:2])]

    if scen_dir is not None:
        return matching([Path(scen_dir)])
    return matching(user_dirs(SCEN_PATH_ENV)) or matching([SHIPPED_SCEN_DIR])


def check_scen_matches_map(scen: ScenarioFile, grid: np.ndarray) -> None:
    """ValueError if the scenario's declared width/height differ from the grid's."""
    rows, cols = _check_grid(grid).shape
    if (scen.height, scen.width) != (rows, cols):
        raise ValueError(
            f"scenario for map {scen.map_name!r} is {scen.width}x{scen.height} (width x height) but the grid is {cols}x{rows}"
        )


# ----------------------------------------------------------------------------------------------- random generation
def random_grid(rows: int, cols: int, density: float, seed: SeedLike = None) -> np.ndarray:
    """A (rows, cols) grid with exactly ``round(density * rows * cols)`` obstacles placed uniformly at random."""
    rows, cols = check_positive_int("rows", rows), check_positive_int("cols", cols)
    if not 0.0 <= density < 1.0:  # also rejects NaN
        raise ValueError(f"density must lie in [0, 1), got {density!r}")
    rng = np.random.default_rng(seed)
    grid = np.zeros(rows * cols, dtype=bool)
    grid[rng.choice(rows * cols, size=round(density * rows * cols), replace=False)] = True
    return grid.reshape(rows, cols)


def sample_density(rng: SeedLike, low: float = 0.0, high: float = 0.5, mode: float = 0.33) -> float:
    """Obstacle density from the triangular distribution (low, mode, high) used for training (paper Sec. VI-A)."""
    if not low <= mode <= high or not low < high:
        raise ValueError(f"need low <= mode <= high and low < high, got {low}, {mode}, {high}")
    return float(np.random.default_rng(rng).triangular(low, mode, high))
