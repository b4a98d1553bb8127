"""``sb3-sacha maps``: generated map files that ``scen`` and ``benchmark`` read back."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_sacha.cli import main as cli_main
from sb3_sacha.cli.maps import main
from sb3_sacha.envs.instances import connected_components
from sb3_sacha.envs.maps import load_map, random_grid
from sb3_sacha.envs.samplers import RoomMapSampler


def test_rooms_maps_are_the_sampler_s_seeded_draws_and_feed_scen_and_benchmark(tmp_path, capsys) -> None:
    maps, scen = tmp_path / "maps", tmp_path / "scen"
    assert cli_main(["maps", "--kind", "rooms", "--size", "40x30", "--files", "3", "--seed", "4", "--out", str(maps)]) == 0
    assert "rooms-40-30-{1..3}.map" in capsys.readouterr().out
    files = sorted(maps.iterdir())
    assert [p.name for p in files] == [f"rooms-40-30-{k}.map" for k in (1, 2, 3)]
    rngs = np.random.default_rng(4).spawn(3)
    for path, rng in zip(files, rngs):
        grid = load_map(path)
        np.testing.assert_array_equal(grid, RoomMapSampler((40, 30))(rng))
        assert connected_components(grid).max() == 0
    assert len({p.read_text() for p in files}) == 3, "each file is its own draw"
    assert cli_main(["scen", "--map", str(files[0]), "--agents", "6", "--files", "1", "--out", str(scen)]) == 0
    out = tmp_path / "bench.json"
    assert cli_main(["benchmark", "--quiet", "--policy", "pibt", "--maps-dir", str(maps), "--scen-dir", str(scen),
                     "--maps", "rooms-40-30-1", "--agents", "6", "--scen-files", "1", "--out", str(out)]) == 0
    assert out.is_file()


def test_random_maps_and_a_chosen_name(tmp_path, capsys) -> None:
    assert main(["--kind", "random", "--size", "12", "--density", "0.2", "--files", "2", "--seed", "1",
                 "--out", str(tmp_path)]) == 0
    rngs = np.random.default_rng(1).spawn(2)
    for k, rng in enumerate(rngs, start=1):
        np.testing.assert_array_equal(load_map(tmp_path / f"random-12-12-20-{k}.map"), random_grid(12, 12, 0.2, rng))
    assert main(["--kind", "rooms", "--size", "20", "--files", "1", "--name", "halls", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "halls-1.map").is_file()


def test_refuses_to_overwrite_without_force(tmp_path, capsys) -> None:
    args = ["--kind", "rooms", "--size", "24", "--files", "2", "--out", str(tmp_path)]
    assert main([*args, "--seed", "1"]) == 0
    before = (tmp_path / "rooms-24-24-1.map").read_text()
    assert main([*args, "--seed", "2"]) == 2
    assert "rooms-24-24-1.map" in capsys.readouterr().err
    assert (tmp_path / "rooms-24-24-1.map").read_text() == before
    assert main([*args, "--seed", "2", "--force"]) == 0
    assert (tmp_path / "rooms-24-24-1.map").read_text() != before


@pytest.mark.parametrize(("args", "needle"), [
    (["--kind", "mazes", "--size", "20"], "'mazes'"),
    (["--kind", "rooms", "--size", "0x4"], "'0x4'"),
    (["--kind", "rooms", "--size", "20by20"], "'20by20'"),
    (["--kind", "rooms", "--size", "4x40"], "smaller than one room"),
    (["--kind", "rooms", "--size", "20", "--density", "0.2"], "--density applies to --kind random only"),
    (["--kind", "random", "--size", "20"], "--kind random needs --density"),
    (["--kind", "random", "--size", "20", "--density", "1"], "'1'"),
    (["--kind", "random", "--size", "20", "--density", "nan"], "'nan'"),
    (["--kind", "rooms", "--size", "20", "--files", "0"], "'0'"),
    (["--kind", "rooms", "--size", "20", "--seed", "-3"], "'-3'"),
    (["--kind", "rooms", "--size", "20", "--name", "a/b"], "'a/b'"),
    (["--size", "20"], "--kind"),
])
def test_bad_arguments_are_one_line_exit_2_and_write_nothing(tmp_path, capsys, args, needle) -> None:
    assert main([*args, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("sb3-sacha maps: error:") and needle in err
    assert not (tmp_path / "out").exists()


def test_an_out_that_is_a_file_is_refused(tmp_path, capsys) -> None:
    (tmp_path / "file").write_text("")
    assert main(["--kind", "rooms", "--size", "20", "--out", str(tmp_path / "file")]) == 2
    assert str(tmp_path / "file") in capsys.readouterr().err
