"""The scenario generator (sb3_sacha.envs.scenarios), its writer, ``sb3-sacha scen`` and the shipped dev set."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_sacha.cli import main as cli_main
from sb3_sacha.cli.scen import main
from sb3_sacha.envs.heuristics import shortest_path_distances
from sb3_sacha.envs.instances import connected_components, validate_instance
from sb3_sacha.envs.maps import SHIPPED_MAPS_DIR, SHIPPED_SCEN_DIR, find_scen_files, load_map, parse_scen, read_scen
from sb3_sacha.envs.scenarios import format_scen, generate_scenarios, save_scen, scen_filename

SHIPPED_MAPS = ["random-32-32-10", "random-32-32-20", "random-64-64-10", "random-64-64-20", "den312d",
                "warehouse-10-20-10-2-1"]
#: the seed of the shipped set (sb3_sacha/data/scen/README.md)
SHIPPED_SEED = 11


def test_generated_scenarios_follow_the_rules() -> None:
    grid = load_map("den312d")
    free = ~grid
    scenarios = generate_scenarios("den312d", 64, 3, seed=5)
    assert len(scenarios) == 3
    for scen in scenarios:
        assert (scen.map_name, scen.width, scen.height, scen.n_agents) == ("den312d", 65, 81, 64)
        validate_instance(grid, scen.starts, scen.goals)  # on free cells, distinct starts, distinct goals, reachable
        assert free[scen.starts[:, 0], scen.starts[:, 1]].all() and free[scen.goals[:, 0], scen.goals[:, 1]].all()
        distances = shortest_path_distances(grid, scen.goals)[np.arange(64), scen.starts[:, 0], scen.starts[:, 1]]
        np.testing.assert_array_equal(scen.optimal_lengths, distances)
    assert not np.array_equal(scenarios[0].starts, scenarios[1].starts)


def test_text_round_trips_through_the_parser_in_the_movingai_layout(tmp_path) -> None:
    scen = generate_scenarios("random-32-32-10", 23, 1, seed=0)[0]
    text = format_scen(scen)
    lines = text.splitlines()
    assert lines[0] == "version 1" and text.endswith("\n") and len(lines) == 24
    for i, line in enumerate(lines[1:]):
        fields = line.split("\t")
        assert len(fields) == 9 and fields[0] == str(i // 10) and fields[1:4] == ["random-32-32-10.map", "32", "32"]
        x, y, gx, gy = (int(v) for v in fields[4:8])
        assert (y, x) == tuple(scen.starts[i]) and (gy, gx) == tuple(scen.goals[i])  # x is the column
        assert fields[8] == str(int(scen.optimal_lengths[i]))
    back = parse_scen(text)
    for key in ("map_name", "width", "height"):
        assert getattr(back, key) == getattr(scen, key)
    for key in ("starts", "goals", "optimal_lengths"):
        np.testing.assert_array_equal(getattr(back, key), getattr(scen, key))
    save_scen(tmp_path / "x.scen", scen)
    assert (tmp_path / "x.scen").read_text() == text


def test_seeded_reproducible_and_independent_of_the_file_count() -> None:
    five = generate_scenarios("random-32-32-20", 16, 5, seed=3)
    two = generate_scenarios("random-32-32-20", 16, 2, seed=3)
    assert [format_scen(s) for s in five[:2]] == [format_scen(s) for s in two]
    assert format_scen(generate_scenarios("random-32-32-20", 16, 1, seed=4)[0]) != format_scen(five[0])
    grid = load_map("random-32-32-20")
    same = generate_scenarios(grid, 16, 1, seed=3, map_name="random-32-32-20")
    assert format_scen(same[0]) == format_scen(five[0])


def test_uniform_over_free_cells() -> None:
    grid = np.zeros((3, 4), dtype=bool)
    grid[1, 1] = True
    counts = np.zeros((2, 3, 4))
    for scen in generate_scenarios(grid, 3, 400, seed=0, map_name="tiny"):
        for which, cells in enumerate((scen.starts, scen.goals)):
            np.add.at(counts[which], (cells[:, 0], cells[:, 1]), 1)
    expected = 400 * 3 / 11  # 11 free cells, 3 agents per file: each cell ~109 +- 9 (sd) times
    assert counts[:, 1, 1].sum() == 0
    assert np.all(np.abs(counts[:, ~grid] - expected) < 50)


def test_goals_stay_in_their_start_component() -> None:
    grid = np.zeros((5, 5), dtype=bool)
    grid[:, 2] = True  # two components of 10 cells
    labels = connected_components(grid)
    for scen in generate_scenarios(grid, 20, 20, seed=1, map_name="split"):
        np.testing.assert_array_equal(labels[scen.starts[:, 0], scen.starts[:, 1]], labels[scen.goals[:, 0], scen.goals[:, 1]])
        assert np.isfinite(scen.optimal_lengths).all()


@pytest.mark.parametrize(("kwargs", "needle"), [
    ({"agents": 0}, "agents must be a positive integer"),
    ({"agents": 923}, "922 free cells"),
    ({"agents": 4, "files": 0}, "files must be a positive integer"),
    ({"agents": 4, "seed": -1}, "seed must be a non-negative integer"),
])
def test_bad_arguments_are_value_errors(kwargs, needle) -> None:
    with pytest.raises(ValueError, match=needle):
        generate_scenarios("random-32-32-10", **kwargs)


def test_a_grid_needs_a_map_name() -> None:
    with pytest.raises(ValueError, match="map_name"):
        generate_scenarios(np.zeros((2, 2), dtype=bool), 1)


@pytest.mark.parametrize("name", SHIPPED_MAPS)
def test_the_shipped_dev_set_regenerates_from_its_seed(name: str) -> None:
    files = find_scen_files(name, SHIPPED_SCEN_DIR, label="dev")
    assert [path.name for path in files] == [scen_filename(name, "dev", k) for k in range(1, 26)]
    grid = load_map(SHIPPED_MAPS_DIR / f"{name}.map")
    for path in files:
        scen = read_scen(path)
        assert scen.n_agents == 64
        validate_instance(grid, scen.starts, scen.goals)
    last = generate_scenarios(SHIPPED_MAPS_DIR / f"{name}.map", 64, 25, seed=SHIPPED_SEED)[-1]
    assert format_scen(last) == files[-1].read_text()


# --------------------------------------------------------------------------------------------------- command line
def test_cli_writes_the_files_find_scen_files_reads(tmp_path, capsys) -> None:
    out = tmp_path / "scen"
    assert cli_main(["scen", "--map", "random-32-32-10,den312d", "--agents", "8", "--files", "3", "--seed", "2",
                     "--out", str(out)]) == 0
    assert "random-32-32-10-dev-{1..3}.scen" in capsys.readouterr().out
    for name in ("random-32-32-10", "den312d"):
        files = find_scen_files(name, out)
        assert [p.name for p in files] == [f"{name}-dev-{k}.scen" for k in (1, 2, 3)]
        expected = generate_scenarios(name, 8, 3, seed=2)
        assert [p.read_text() for p in files] == [format_scen(s) for s in expected]
    assert main(["--map", "den312d", "--agents", "8", "--files", "2", "--seed", "2", "--label", "test",
                 "--out", str(out)]) == 0
    assert [p.name for p in find_scen_files("den312d", out, label="test")] == ["den312d-test-1.scen", "den312d-test-2.scen"]
    assert [p.name for p in find_scen_files("den312d", out, label="dev")] == [f"den312d-dev-{k}.scen" for k in (1, 2, 3)]


def test_cli_refuses_to_overwrite_without_force(tmp_path, capsys) -> None:
    args = ["--map", "random-32-32-10", "--agents", "4", "--files", "2", "--out", str(tmp_path)]
    assert main([*args, "--seed", "1"]) == 0
    before = (tmp_path / "random-32-32-10-dev-1.scen").read_text()
    assert main([*args, "--seed", "2"]) == 2
    assert "random-32-32-10-dev-1.scen" in capsys.readouterr().err
    assert (tmp_path / "random-32-32-10-dev-1.scen").read_text() == before
    assert main([*args, "--seed", "2", "--force"]) == 0
    assert (tmp_path / "random-32-32-10-dev-1.scen").read_text() != before


def test_cli_refuses_a_clash_before_it_generates_any_scenario(tmp_path, capsys, monkeypatch) -> None:
    (tmp_path / "den312d-dev-2.scen").write_text("kept")
    drawn = []
    monkeypatch.setattr("sb3_sacha.cli.scen.generate_scenarios", lambda *args, **kwargs: drawn.append(args) or [])
    assert main(["--map", "den312d", "--agents", "4", "--files", "3", "--out", str(tmp_path)]) == 2
    assert "den312d-dev-2.scen" in capsys.readouterr().err and drawn == []
    assert (tmp_path / "den312d-dev-2.scen").read_text() == "kept"


@pytest.mark.parametrize(("args", "needle"), [
    (["--agents", "0"], "'0'"),
    (["--agents", "many"], "'many'"),
    (["--agents", "923"], "923"),
    (["--files", "-2"], "'-2'"),
    (["--seed", "-1"], "'-1'"),
    (["--seed", "x1"], "'x1'"),
    (["--label", "a-b"], "'a-b'"),
    (["--label", "7"], "'7'"),
    (["--map", "no-such-map"], "no-such-map"),
    (["--map", "random-32-32-10,random-32-32-10.map"], "random-32-32-10"),
    (["--bogus"], "--bogus"),
])
def test_cli_bad_arguments_are_one_line_exit_2_and_write_nothing(tmp_path, capsys, args, needle) -> None:
    base = ["--map", "random-32-32-10", "--agents", "4", "--out", str(tmp_path / "out")]
    assert main([*base, *args]) == 2  # a repeated option: argparse keeps the last value
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("sb3-sacha scen: error:") and needle in err
    assert not (tmp_path / "out").exists()


def test_cli_missing_options_and_an_out_file(tmp_path, capsys) -> None:
    assert main(["--agents", "4"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--map" in err and "--out" in err
    (tmp_path / "file").write_text("")
    assert main(["--map", "den312d", "--agents", "4", "--out", str(tmp_path / "file")]) == 2
    assert str(tmp_path / "file") in capsys.readouterr().err


def test_cli_plants_pairs_in_narrow_passages_when_asked(tmp_path, capsys) -> None:
    out = tmp_path / "jams"
    assert main(["--map", "den312d", "--agents", "16", "--files", "2", "--seed", "4", "--label", "jams",
                 "--planted-pairs", "3", "--out", str(out)]) == 0
    files = find_scen_files("den312d", out, label="jams")
    expected = generate_scenarios("den312d", 16, 2, seed=4, planted_pairs=3)
    assert [p.read_text() for p in files] == [format_scen(s) for s in expected]
    for scen in expected:
        assert (np.abs(scen.starts[0:6:2] - scen.starts[1:6:2]).sum(axis=1) == 1).all(), "three pairs face to face"
    assert main(["--map", "den312d", "--agents", "4", "--planted-pairs", "-1", "--out", str(out)]) == 2
    assert "--planted-pairs" in capsys.readouterr().err
