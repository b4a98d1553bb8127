"""``sb3-sacha render`` and render_episode: image sizes, one GIF frame per time step, errors."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.cli.render import main
from sb3_sacha.envs import POMAPFEnv, load_map, make_pomapf
from sb3_sacha.evaluation import render_episode

MAP = "random-32-32-10"


class Stay:
    """A policy whose agents never move: every frame of its episode shows the same state."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.full(len(observation["fov"]), 4), state


def cli(args: list[str], capsys) -> tuple[int, str, str]:
    code = main(args)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_gif_has_one_frame_per_step(tmp_path, maps_dir, scen_dir, capsys) -> None:
    out = tmp_path / "episode.gif"
    code, stdout, err = cli(["--policy", "greedy", "--map", str(maps_dir / f"{MAP}.map"), "--scen",
                             str(scen_dir / f"{MAP}-dev-1.scen"), "--agents", "4", "--max-steps", "20",
                             "--cell-size", "3", "--fov", "0", "--out", str(out)], capsys)
    assert code == 0, err
    steps = int(re.search(r"(\d+) steps", stdout).group(1))
    with Image.open(out) as image:
        assert image.n_frames == steps + 1 and image.size == (32 * 3, 32 * 3)


def test_gif_keeps_frames_in_which_nobody_moves(tmp_path, maps_dir) -> None:
    env = POMAPFEnv(load_map(maps_dir / f"{MAP}.map"), num_agents=3, max_episode_steps=6, seed=0)
    result = render_episode(Stay(), env, tmp_path / "still.gif", cell_size=2)
    assert result["paths"].shape == (3, 7, 2)
    with Image.open(result["out"]) as image:
        assert image.n_frames == 7


def test_png_size_is_grid_times_cell_size(tmp_path, maps_dir, capsys) -> None:
    out = tmp_path / "final.png"
    code, _, err = cli(["--policy", "greedy", "--map", str(maps_dir / "den312d.map"), "--agents", "6", "--max-steps", "10",
                        "--cell-size", "5", "--out", str(out)], capsys)  # a random instance on the map
    assert code == 0, err
    grid = load_map(maps_dir / "den312d.map")
    with Image.open(out) as image:
        assert image.size == (grid.shape[1] * 5, grid.shape[0] * 5)


def test_svg_size_and_agents(tmp_path, maps_dir) -> None:
    env = POMAPFEnv(load_map(maps_dir / f"{MAP}.map"), num_agents=5, max_episode_steps=8, seed=2)
    result = render_episode("greedy", env, tmp_path / "final.svg", cell_size=10, fov_agent=1)
    text = Path(result["out"]).read_text()
    assert 'width="320" height="320"' in text and text.count("<circle") == 5 and text.count("<polyline") == 5


def test_render_a_model(tmp_path, maps_dir) -> None:
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=3, map_size=8, density=0.1) for _ in range(2)])
    model = SACHA("AttnCommPolicy", venv, buffer_size=100, seed=0,
                  policy_kwargs={"features_extractor_kwargs": {"features_dim": 16, "channels": 4, "num_heads": 2}})
    model.save(tmp_path / "m.zip")
    env = POMAPFEnv(load_map(maps_dir / f"{MAP}.map"), num_agents=4, max_episode_steps=5, seed=0)
    for policy in (model, str(tmp_path / "m.zip")):
        result = render_episode(policy, env, tmp_path / "m.png", cell_size=2)
        assert result["paths"].shape == (4, 6, 2)


def test_render_takes_the_heuristic_norm_the_model_records(tmp_path, maps_dir, capsys, record_envs) -> None:
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=3, map_size=8, density=0.1,
                                            heuristic_norm="relative_distance") for _ in range(2)])
    SACHA("AttnPolicy", venv, buffer_size=100, seed=0,
          policy_kwargs={"features_extractor_kwargs": {"features_dim": 16, "channels": 4, "num_heads": 2}},
          ).save(tmp_path / "m.zip")
    from sb3_sacha.cli import render

    built = record_envs(render)
    common = ["--policy", str(tmp_path / "m.zip"), "--map", str(maps_dir / f"{MAP}.map"), "--agents", "3", "--max-steps", "3"]
    code, _, err = cli([*common, "--out", str(tmp_path / "m.png")], capsys)
    assert code == 0, err
    assert [env.heuristic_norm for env in built] == ["relative_distance"] and (tmp_path / "m.png").exists()
    code, _, err = cli([*common, "--heuristic-norm", "relative", "--out", str(tmp_path / "r.png")], capsys)
    assert code == 2 and "heuristic_norm='relative_distance'" in err and not (tmp_path / "r.png").exists()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--agents", "4", "--out", "x.bmp"], "x.bmp"),
        (["--agents", "4", "--fov", "9", "--out", "x.png"], "--fov"),
        (["--out", "x.png"], "--agents"),
        (["--agents", "65", "--scen", f"{MAP}-dev-1", "--out", "x.png"], f"{MAP}-dev-1"),
        (["--agents", "4", "--policy", "nope", "--out", "x.png"], "nope"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, maps_dir, capsys, monkeypatch, args, needle) -> None:
    monkeypatch.chdir(tmp_path)
    policy = [] if "--policy" in args else ["--policy", "greedy"]
    code, _, err = cli([*policy, "--map", str(maps_dir / f"{MAP}.map"), "--max-steps", "4", *args], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err
    assert list(tmp_path.iterdir()) == []
