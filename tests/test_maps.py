"""Tests of sb3_sacha.envs.maps: MovingAI map/scenario parsing, lookup, saving and random generation."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_sacha.envs.instances import validate_instance
from sb3_sacha.envs.maps import (
    MAPS_PATH_ENV,
    SCEN_PATH_ENV,
    SHIPPED_MAPS_DIR,
    SHIPPED_SCEN_DIR,
    ScenarioFile,
    check_scen_matches_map,
    find_scen_files,
    load_map,
    load_scen,
    parse_map,
    parse_scen,
    random_grid,
    read_scen,
    sample_density,
    save_map,
)

#: name -> ((rows, cols), free cells), from the shared data's README (sb3_sacha/data/maps/README.md).
SHARED_MAPS = {
    "random-32-32-10": ((32, 32), 922),
    "random-64-64-10": ((64, 64), 3687),
    "den312d": ((81, 65), 2445),
    "warehouse-10-20-10-2-1": ((63, 161), 5699),
    "random-32-32-20": ((32, 32), 819),
    "random-64-64-20": ((64, 64), 3270),
}

SMALL_MAP = "type octile\nheight 2\nwidth 3\nmap\n.@G\nOTS\n"


def map_text(*rows: str, header: str | None = None) -> str:
    """A .map text with the given rows (default header from the rows' sizes)."""
    header = header if header is not None else f"type octile\nheight {len(rows)}\nwidth {len(rows[0])}\nmap\n"
    return header + "\n".join(rows) + "\n"


def error_at(source: str, line: int) -> str:
    """Regex matching an error message that names ``source`` and line ``line``."""
    return re.escape(f"{source}:{line}:")


@pytest.fixture
def map_env(monkeypatch: pytest.MonkeyPatch, maps_dir: Path) -> Path:
    monkeypatch.setenv(MAPS_PATH_ENV, str(maps_dir))
    return maps_dir


@pytest.fixture
def scen_env(monkeypatch: pytest.MonkeyPatch, scen_dir: Path) -> Path:
    monkeypatch.setenv(SCEN_PATH_ENV, str(scen_dir))
    return scen_dir


# ------------------------------------------------------------------------------------------------------ shared maps
@pytest.mark.parametrize("name", sorted(SHARED_MAPS))
def test_shared_maps_have_documented_shape_and_free_cells(name: str, maps_dir: Path) -> None:
    shape, free = SHARED_MAPS[name]
    grid = load_map(maps_dir / f"{name}.map")
    assert grid.dtype == bool
    assert grid.shape == shape
    assert int((~grid).sum()) == free


def test_load_map_by_bare_name_with_and_without_suffix(map_env: Path) -> None:
    expected = load_map(map_env / "den312d.map")
    np.testing.assert_array_equal(load_map("den312d"), expected)
    np.testing.assert_array_equal(load_map("den312d.map"), expected)


def test_load_map_searches_every_listed_dir_then_cwd(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, maps_dir: Path) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "mine").mkdir()
    save_map(tmp_path / "mine" / "tiny.map", np.array([[True, False]]))
    monkeypatch.setenv(MAPS_PATH_ENV, os.pathsep.join([str(tmp_path / "empty"), str(tmp_path / "mine"), str(maps_dir)]))
    np.testing.assert_array_equal(load_map("tiny"), [[True, False]])
    monkeypatch.setenv(MAPS_PATH_ENV, "")
    monkeypatch.chdir(tmp_path / "mine")
    np.testing.assert_array_equal(load_map("tiny"), [[True, False]])


def test_load_map_unknown_name_lists_every_place_and_the_source(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    dirs = [tmp_path / "a", tmp_path / "b"]
    monkeypatch.setenv(MAPS_PATH_ENV, os.pathsep.join(map(str, dirs)))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FileNotFoundError) as info:
        load_map("no-such-map")
    message = str(info.value)
    for place in [*dirs, tmp_path]:
        assert str(place / "no-such-map.map") in message
    assert MAPS_PATH_ENV in message
    assert "movingai.com/benchmarks/mapf" in message


def test_load_map_missing_path_raises_file_not_found(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=re.escape(str(tmp_path / "x" / "gone.map"))):
        load_map(tmp_path / "x" / "gone.map")


# ----------------------------------------------------------------------------------------------------- map parsing
def test_parse_map_reads_every_character_class() -> None:
    grid = parse_map(SMALL_MAP)
    np.testing.assert_array_equal(grid, [[False, True, False], [True, True, True]])
    np.testing.assert_array_equal(parse_map(map_text("W")), [[True]])


def test_parse_map_tolerates_crlf_trailing_whitespace_and_empty_line() -> None:
    text = SMALL_MAP.replace("\n", "  \r\n") + "\r\n"
    np.testing.assert_array_equal(parse_map(text), parse_map(SMALL_MAP))


@pytest.mark.parametrize(
    ("text", "line", "what"),
    [
        (map_text("..", ".x"), 6, "'x'"),
        (map_text("...", ".."), 6, "2 cells"),
        (map_text("..", "...", header="type octile\nheight 2\nwidth 2\nmap\n"), 6, "3 cells"),
        (map_text("..", header="type octile\nheight 2\nwidth 2\nmap\n"), 6, "1 rows"),
        (map_text("..", header="type octile\nhieght 1\nwidth 2\nmap\n"), 2, "height"),
        (map_text("..", header="type octile\nheight one\nwidth 2\nmap\n"), 2, "integer"),
        (map_text("..", header="type octile\nheight 1\nwidth 2.5\nmap\n"), 3, "integer"),
        (map_text("..", header="type octile\nheight 0\nwidth 2\nmap\n"), 2, "positive"),
        (map_text("..", header="height 1\nwidth 2\nmap\n"), 1, "type"),
        (map_text("..", header="type octile\nheight 1\nwidth 2\nmaps\n"), 4, "map"),
        (map_text("..", "..", header="type octile\nheight 1\nwidth 2\nmap\n"), 6, "after"),
        ("", 1, "type"),
    ],
)
def test_parse_map_errors_name_source_and_line(text: str, line: int, what: str) -> None:
    with pytest.raises(ValueError, match=error_at("bad.map", line)) as info:
        parse_map(text, source="bad.map")
    assert what in str(info.value)


def test_load_map_error_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.map"
    path.write_text(map_text("..", ".?"))
    with pytest.raises(ValueError, match=error_at(str(path), 6)):
        load_map(path)


@pytest.mark.parametrize("name", sorted(SHARED_MAPS))
def test_save_load_round_trip_of_shared_maps(name: str, maps_dir: Path, tmp_path: Path) -> None:
    grid = load_map(maps_dir / f"{name}.map")
    save_map(tmp_path / "copy.map", grid)
    np.testing.assert_array_equal(load_map(tmp_path / "copy.map"), grid)


@settings(max_examples=50, deadline=None)
@given(rows=st.integers(1, 12), cols=st.integers(1, 12), density=st.floats(0.0, 0.95), seed=st.integers(0, 2**32 - 1))
def test_save_load_round_trip_of_random_grids(rows: int, cols: int, density: float, seed: int, tmp_path_factory) -> None:
    grid = random_grid(rows, cols, density, seed)
    path = tmp_path_factory.mktemp("maps") / "random.map"
    save_map(path, grid)
    assert path.read_text().startswith(f"type octile\nheight {rows}\nwidth {cols}\nmap\n")
    loaded = load_map(path)
    assert loaded.dtype == bool
    np.testing.assert_array_equal(loaded, grid)


def test_save_map_rejects_non_grids(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        save_map(tmp_path / "x.map", np.zeros((2, 2), dtype=int))
    with pytest.raises(ValueError):
        save_map(tmp_path / "x.map", np.zeros(4, dtype=bool))


# ------------------------------------------------------------------------------------------------------- scenarios
def scen_columns(path: Path) -> np.ndarray:
    """The integer columns (start_x, start_y, goal_x, goal_y, optimal_length) of a .scen file, read as plain text."""
    lines = path.read_text().splitlines()[1:]
    return np.array([[round(float(field)) for field in line.split("\t")[4:9]] for line in lines if line.strip()])


def test_read_scen_swaps_x_and_y(scen_dir: Path) -> None:
    path = scen_dir / "den312d-dev-1.scen"
    columns = scen_columns(path)  # x is the column, y the row
    scen = read_scen(path)
    assert isinstance(scen, ScenarioFile)
    assert (scen.map_name, scen.width, scen.height, scen.n_agents) == ("den312d", 65, 81, 64)
    np.testing.assert_array_equal(scen.starts, columns[:, [1, 0]])
    np.testing.assert_array_equal(scen.goals, columns[:, [3, 2]])
    np.testing.assert_array_equal(scen.optimal_lengths, columns[:, 4])
    with pytest.raises(ValueError):
        scen.starts[0, 0] = 0  # read-only


def test_read_scen_of_known_text() -> None:
    text = "version 1\n0\tden312d.map\t65\t81\t29\t60\t16\t63\t18\n0\tden312d.map\t65\t81\t42\t13\t53\t11\t13\n"
    scen = parse_scen(text)
    np.testing.assert_array_equal(scen.starts, [[60, 29], [13, 42]])
    np.testing.assert_array_equal(scen.goals, [[63, 16], [11, 53]])
    np.testing.assert_array_equal(scen.optimal_lengths, [18, 13])


def test_load_scen_first_n_agents(scen_dir: Path) -> None:
    path = scen_dir / "den312d-dev-1.scen"
    first = scen_columns(path)[0, [1, 0]]
    starts, goals = load_scen(path, n_agents=8)
    assert starts.shape == goals.shape == (8, 2)
    assert starts.dtype == goals.dtype == np.int64
    np.testing.assert_array_equal(starts[0], first)
    all_starts, all_goals = load_scen(path)
    assert len(all_starts) == len(all_goals) == 64
    np.testing.assert_array_equal(all_starts[:8], starts)
    starts[0] = -1  # a writable copy, not a view of anything shared
    np.testing.assert_array_equal(load_scen(path, 1)[0], [first])


def test_load_scen_by_bare_name(scen_env: Path) -> None:
    starts, _ = load_scen("den312d-dev-1", 3)
    np.testing.assert_array_equal(starts, load_scen(scen_env / "den312d-dev-1.scen", 3)[0])
    assert read_scen("den312d-dev-2.scen").n_agents == 64


def test_unknown_scen_mentions_env_var(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(SCEN_PATH_ENV, str(tmp_path))
    with pytest.raises(FileNotFoundError, match=SCEN_PATH_ENV) as info:
        load_scen("nothing-dev-1")
    assert str(tmp_path / "nothing-dev-1.scen") in str(info.value)


def test_load_scen_too_many_agents_names_file_and_counts(scen_dir: Path) -> None:
    path = scen_dir / "den312d-dev-1.scen"
    with pytest.raises(ValueError) as info:
        load_scen(path, n_agents=65)
    assert str(path) in str(info.value) and "65" in str(info.value) and "64" in str(info.value)


@pytest.mark.parametrize("n_agents", [0, -1, True, 2.0])
def test_load_scen_rejects_bad_agent_counts(scen_dir: Path, n_agents) -> None:
    with pytest.raises(ValueError):
        load_scen(scen_dir / "den312d-dev-1.scen", n_agents=n_agents)


@pytest.mark.parametrize("name", sorted(SHARED_MAPS))
def test_every_shared_scen_is_valid_for_its_map(name: str, maps_dir: Path, scen_dir: Path) -> None:
    grid = load_map(maps_dir / f"{name}.map")
    files = find_scen_files(name, scen_dir)
    assert [path.name for path in files] == [f"{name}-dev-{k}.scen" for k in range(1, 26)]
    for path in files:
        scen = read_scen(path)
        assert scen.map_name == name
        check_scen_matches_map(scen, grid)
        validate_instance(grid, scen.starts, scen.goals)


GOOD_LINE = "0\tm.map\t4\t3\t1\t2\t3\t0\t4"


@pytest.mark.parametrize(
    ("text", "line"),
    [
        (f"{GOOD_LINE}\n", 1),
        (f"version 1\n{GOOD_LINE}\n0\tm.map\t4\t3\t1\t2\t3\n", 3),
        (f"version 1\n{GOOD_LINE}\n0\tm.map\t4\t3\t1\tx\t3\t0\t4\n", 3),
        ("version 1\n0\tm.map\t4\t3\t4\t2\t3\t0\t4\n", 2),
        ("version 1\n0\tm.map\t4\t3\t1\t2\t3\t-1\t4\n", 2),
        (f"version 1\n{GOOD_LINE}\n{GOOD_LINE}\n0\tother.map\t4\t3\t1\t2\t3\t0\t4\n", 4),
        (f"version 1\n{GOOD_LINE}\n0\tm.map\t5\t3\t1\t2\t3\t0\t4\n", 3),
        ("version 1\n0\tm.map\t4\t3\t1\t2\t3\t0\tfar\n", 2),
    ],
)
def test_malformed_scen_names_file_and_line(tmp_path: Path, text: str, line: int) -> None:
    path = tmp_path / "bad.scen"
    path.write_text(text)
    with pytest.raises(ValueError, match=error_at(str(path), line)):
        read_scen(path)
    with pytest.raises(ValueError, match=error_at(str(path), line)):
        load_scen(path)


def test_scen_parsing_tolerates_crlf_and_blank_lines(tmp_path: Path) -> None:
    path = tmp_path / "ok.scen"
    path.write_text(f"version 1\r\n{GOOD_LINE}\r\n\r\n")
    scen = read_scen(path)
    assert (scen.map_name, scen.width, scen.height) == ("m", 4, 3)
    np.testing.assert_array_equal(scen.starts, [[2, 1]])
    np.testing.assert_array_equal(scen.goals, [[0, 3]])


def test_find_scen_files_orders_numerically_and_ignores_other_maps(tmp_path: Path) -> None:
    for name in ["m-10.scen", "m-2.scen", "m-even-1.scen", "m-1-dev-3.scen", "m2-1.scen", "m-x.scen", "m-3.map"]:
        (tmp_path / name).write_text("version 1\n")
    assert [p.name for p in find_scen_files("m", tmp_path)] == ["m-even-1.scen", "m-2.scen", "m-10.scen"]
    assert [p.name for p in find_scen_files("m.map", tmp_path)] == ["m-even-1.scen", "m-2.scen", "m-10.scen"]
    assert [p.name for p in find_scen_files("m-1", tmp_path)] == ["m-1-dev-3.scen"]
    assert find_scen_files("absent", tmp_path) == []


def test_find_scen_files_defaults_to_env_dirs(scen_env: Path) -> None:
    assert find_scen_files("den312d") == find_scen_files("den312d", scen_env)


def test_find_scen_files_label_keeps_only_that_label(tmp_path: Path) -> None:
    for name in ["m-dev-2.scen", "m-dev-10.scen", "m-even-1.scen", "m-3.scen", "m-dev-x.scen"]:
        (tmp_path / name).write_text("version 1\n")
    assert [p.name for p in find_scen_files("m", tmp_path, label="dev")] == ["m-dev-2.scen", "m-dev-10.scen"]
    assert find_scen_files("m", tmp_path, label="odd") == []


# ---------------------------------------------------------------------------------------------- shipped data lookup
@pytest.fixture
def no_user_data(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """No $SB3_SACHA_MAPS / $SB3_SACHA_SCENS, and an empty cwd: only the shipped data is left."""
    monkeypatch.delenv(MAPS_PATH_ENV, raising=False)
    monkeypatch.delenv(SCEN_PATH_ENV, raising=False)
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.mark.parametrize("name", sorted(SHARED_MAPS))
def test_every_map_is_shipped_and_found_by_bare_name(name: str, no_user_data: Path) -> None:
    shape, free = SHARED_MAPS[name]
    grid = load_map(name)
    assert grid.shape == shape and int((~grid).sum()) == free
    np.testing.assert_array_equal(grid, load_map(SHIPPED_MAPS_DIR / f"{name}.map"))
    files = find_scen_files(name)
    assert [p.name for p in files] == [f"{name}-dev-{k}.scen" for k in range(1, 26)]
    assert {p.parent for p in files} == {SHIPPED_SCEN_DIR}
    assert read_scen(f"{name}-dev-3").n_agents == 64


def test_env_var_and_cwd_come_before_the_shipped_data(monkeypatch: pytest.MonkeyPatch, no_user_data: Path) -> None:
    mine, other = no_user_data / "mine", no_user_data / "other"
    mine.mkdir()
    other.mkdir()
    save_map(mine / "den312d.map", np.array([[False, False]]))
    save_map(other / "den312d.map", np.array([[True, False]]))
    (mine / "den312d-dev-1.scen").write_text("version 1\n0\tden312d.map\t2\t1\t0\t0\t1\t0\t1\n")
    assert load_map("den312d").shape == (81, 65)  # nothing of the user's: the shipped map
    monkeypatch.chdir(other)
    np.testing.assert_array_equal(load_map("den312d"), [[True, False]])  # the cwd before the shipped map
    monkeypatch.setenv(MAPS_PATH_ENV, str(mine))
    monkeypatch.setenv(SCEN_PATH_ENV, str(mine))
    np.testing.assert_array_equal(load_map("den312d"), [[False, False]])  # the env var before the cwd
    assert read_scen("den312d-dev-1").width == 2
    # the user's folders hold a file of den312d: the shipped ones are not mixed in
    assert find_scen_files("den312d") == [mine / "den312d-dev-1.scen"]
    assert len(find_scen_files("random-32-32-10")) == 25  # none of that map there: the shipped ones


def test_unknown_name_lists_the_shipped_folder_too(no_user_data: Path) -> None:
    with pytest.raises(FileNotFoundError) as info:
        load_map("no-such-map")
    assert str(SHIPPED_MAPS_DIR / "no-such-map.map") in str(info.value)
    assert str(no_user_data / "no-such-map.map") in str(info.value)


def test_check_scen_matches_map(scen_dir: Path) -> None:
    scen = read_scen(scen_dir / "den312d-dev-1.scen")
    check_scen_matches_map(scen, np.zeros((81, 65), dtype=bool))
    with pytest.raises(ValueError, match="den312d"):
        check_scen_matches_map(scen, np.zeros((65, 81), dtype=bool))


# ----------------------------------------------------------------------------------------------- random generation
@settings(max_examples=100, deadline=None)
@given(rows=st.integers(1, 40), cols=st.integers(1, 40), density=st.floats(0.0, 0.999), seed=st.integers(0, 2**32 - 1))
def test_random_grid_has_exact_obstacle_count(rows: int, cols: int, density: float, seed: int) -> None:
    grid = random_grid(rows, cols, density, seed)
    assert grid.shape == (rows, cols) and grid.dtype == bool
    assert int(grid.sum()) == round(density * rows * cols)


def test_random_grid_seeding() -> None:
    np.testing.assert_array_equal(random_grid(20, 30, 0.3, 7), random_grid(20, 30, 0.3, 7))
    assert not np.array_equal(random_grid(20, 30, 0.3, 7), random_grid(20, 30, 0.3, 8))
    np.testing.assert_array_equal(random_grid(20, 30, 0.3, np.random.default_rng(7)), random_grid(20, 30, 0.3, 7))
    rng = np.random.default_rng(0)
    assert not np.array_equal(random_grid(20, 30, 0.3, rng), random_grid(20, 30, 0.3, rng))


def test_random_grid_places_obstacles_uniformly() -> None:
    counts = sum(random_grid(4, 5, 0.25, seed).astype(int) for seed in range(4000))
    # each cell is an obstacle with probability 0.25: 1000 +- ~27 (sd); allow > 5 sd
    assert np.all(np.abs(counts - 1000) < 150)


@pytest.mark.parametrize(
    ("rows", "cols", "density"),
    [(0, 5, 0.1), (5, -1, 0.1), (2.5, 5, 0.1), (True, 5, 0.1), (5, 5, 1.0), (5, 5, -0.1), (5, 5, float("nan"))],
)
def test_random_grid_validates_arguments(rows, cols, density) -> None:
    with pytest.raises(ValueError):
        random_grid(rows, cols, density, 0)


def test_sample_density_is_triangular() -> None:
    rng = np.random.default_rng(0)
    draws = np.array([sample_density(rng) for _ in range(20000)])
    assert isinstance(sample_density(rng), float)
    assert draws.min() >= 0.0 and draws.max() <= 0.5
    assert abs(draws.mean() - (0.0 + 0.5 + 0.33) / 3) < 0.003  # sd of the mean ~ 0.0007
    # the density peaks at the mode: more mass near 0.33 than near either end
    near = lambda x: np.mean(np.abs(draws - x) < 0.05)  # noqa: E731
    assert near(0.33) > near(0.05) and near(0.33) > near(0.45)


def test_sample_density_custom_bounds_and_validation() -> None:
    rng = np.random.default_rng(1)
    draws = np.array([sample_density(rng, 0.1, 0.2, 0.2) for _ in range(2000)])
    assert draws.min() >= 0.1 and draws.max() <= 0.2
    assert abs(draws.mean() - 0.5 / 3) < 0.003
    with pytest.raises(ValueError):
        sample_density(rng, 0.5, 0.1, 0.3)
    with pytest.raises(ValueError):
        sample_density(rng, 0.0, 0.5, 0.6)
