"""The demo: the shipped model planning beside PIBT and greedy (default), and the short training demo (--train)."""

from __future__ import annotations

import time

import pytest
from PIL import Image

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.cli.demo import DEMO_POLICIES, main
from sb3_sacha.common.callbacks import TimeLimitCallback
from sb3_sacha.envs import make_pomapf

TINY = ["--train", "--agents", "2", "--size", "5", "--density", "0.0", "--max-steps", "8", "--episodes", "3",
        "--cell-size", "4"]


def test_default_demo_shows_sacha_above_greedy(tmp_path, capsys) -> None:
    out = tmp_path / "episode.gif"
    table = main(["--out", str(out)])
    assert list(table) == list(DEMO_POLICIES) == ["SACHA", "SACHA + shield", "PIBT", "greedy"]
    assert table["SACHA"]["success_rate"] > table["greedy"]["success_rate"]
    assert table["SACHA + shield"]["collisions_per_agent_step"] == 0.0
    with Image.open(out) as image:
        assert image.format == "GIF" and image.n_frames > 1
    printed = capsys.readouterr().out
    assert "den312d, 16 agents, 5 scenario files" in printed and str(out) in printed
    header = next(line for line in printed.splitlines() if line.startswith("policy"))
    assert header.split()[1:4] == ["success", "avg", "step"]


def test_planning_demo_takes_a_model_file_and_the_argmax(tmp_path, capsys) -> None:
    from sb3_sacha.pretrained import pretrained_path

    table = main(["--model", str(pretrained_path("sacha_c")), "--agents", "4", "--scen-files", "2", "--deterministic",
                  "--map", "random-32-32-10", "--out", str(tmp_path / "e.gif")])
    assert all(row["n_agents"] == 4 and len(row["scen_files"]) == 2 for row in table.values())
    assert "argmax" in capsys.readouterr().out


def test_planning_demo_observes_with_the_models_heuristic_norm(tmp_path, capsys) -> None:
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=3, map_size=8, density=0.1,
                                            heuristic_norm="relative_distance") for _ in range(2)])
    SACHA("AttnPolicy", venv, buffer_size=100, seed=0,
          policy_kwargs={"features_extractor_kwargs": {"features_dim": 16, "channels": 4, "num_heads": 2}},
          ).save(tmp_path / "m.zip")
    table = main(["--model", str(tmp_path / "m.zip"), "--agents", "4", "--scen-files", "1", "--max-steps", "4",
                  "--map", "random-32-32-10", "--out", str(tmp_path / "e.gif")])
    assert set(table) == set(DEMO_POLICIES) and (tmp_path / "e.gif").exists()


@pytest.mark.parametrize(("argv", "message"), [
    (["--model", "nonexistent"], "unknown policy 'nonexistent'"),
    (["--map", "nowhere"], "nowhere"),
    (["--agents", "65"], "holds 64 agents, 65 asked for"),
    (["--scen-files", "0"], "--scen-files must be >= 1"),
])
def test_planning_demo_bad_input_is_one_line(argv, message, tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as raised:
        main([*argv, "--out", str(tmp_path / "e.gif")])
    assert message in str(raised.value) + capsys.readouterr().err


def test_greedy_training_mode(tmp_path, capsys) -> None:
    out = tmp_path / "greedy.png"
    results = main([*TINY, "--policy", "greedy", "--out", str(out)])
    assert len(results) == 3 and all("avg_step" in m for m in results)
    with Image.open(out) as image:
        assert image.size == (20, 20)
    printed = capsys.readouterr().out
    assert "greedy baseline" in printed and "SACHA" not in printed and str(out) in printed


def test_sacha_training_mode_trains_compares_and_draws_the_curve(tmp_path, capsys) -> None:
    out, saved, curve = tmp_path / "sacha.png", tmp_path / "demo.zip", tmp_path / "curve.png"
    results = main([*TINY, "--timesteps", "300", "--instances", "2", "--out", str(out), "--save", str(saved),
                    "--curve", str(curve)])
    assert len(results) == 3 and out.is_file() and SACHA.load(saved).num_timesteps >= 300
    with Image.open(curve) as image:
        assert image.format == "PNG"
    printed = capsys.readouterr().out
    for row in ("SACHA (deterministic)", "SACHA (stochastic)", "greedy baseline", "final state of an episode", str(curve)):
        assert row in printed


def test_unwritable_save_is_refused_before_training(tmp_path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    start = time.perf_counter()
    with pytest.raises(SystemExit):
        main([*TINY, "--timesteps", "100000", "--save", str(blocker / "model.zip")])
    assert time.perf_counter() - start < 10  # refused before any training


def test_a_failing_save_keeps_the_model(tmp_path, capsys, monkeypatch) -> None:
    from sb3_sacha.cli import demo_training

    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=2, map_size=5, density=0.0, max_episode_steps=8)])
    model = SACHA("AttnPolicy", venv, learning_starts=10, buffer_size=100)
    original = model.save

    def fail_once(path, *args, **kwargs):
        if str(path).endswith("wanted.zip"):
            raise PermissionError(13, "Permission denied")
        return original(path, *args, **kwargs)

    monkeypatch.setattr(model, "save", fail_once)
    kept = demo_training.save_or_keep(model, str(tmp_path / "wanted.zip"))
    assert kept.is_file() and str(kept) in capsys.readouterr().out


def test_minutes_budget_is_kept(tmp_path, capsys) -> None:
    start = time.perf_counter()
    main([*TINY, "--minutes", "0.05", "--instances", "2", "--out", str(tmp_path / "m.png"),
          "--curve", str(tmp_path / "c.png")])
    assert time.perf_counter() - start < 60
    printed = capsys.readouterr().out
    assert "0.05 minutes" in printed and "trained" in printed


def test_bad_options_and_the_time_limit(tmp_path) -> None:
    with pytest.raises(SystemExit):
        main(["--train", "--minutes", "0"])
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=2, map_size=5, density=0.0, max_episode_steps=8)])
    model = SACHA("AttnPolicy", venv, learning_starts=10_000, buffer_size=100)
    model.learn(10_000_000, callback=TimeLimitCallback(0.5))  # stops after half a second
    assert 0 < model.num_timesteps < 10_000_000
    with pytest.raises(ValueError, match="positive"):
        TimeLimitCallback(0)
