"""rl-zoo integration: config checks, a real training run in rl-zoo's layout, one Optuna trial, kill and resume."""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from stable_baselines3.common.save_util import load_from_pkl

from sb3_sacha import SACHA
from sb3_sacha.cli.enjoy import main as enjoy_main
from sb3_sacha.cli.train import main as train_main
from sb3_sacha.common.buffers import MultiAgentReplayBuffer
from sb3_sacha.common.curriculum import CURRICULUM_ENV_ID
from sb3_sacha.zoo import SACHA_ALGOS, SACHAExperimentManager, ZooConfigError, default_config, load_entry, register_zoo

REPO = Path(__file__).resolve().parent.parent
SMALL = "dict(features_extractor_kwargs=dict(features_dim=32, channels=8, num_heads=2))"
TINY = {"policy": "AttnPolicy", "policy_kwargs": SMALL, "learning_starts": 60, "batch_size": 24, "buffer_size": 3000}
TASK = {"num_agents": 3, "map_size": 6, "density": 0.1, "max_episode_steps": 16}
CURRICULUM = {"num_rows": 6, "num_agents": 2, "map_size": 5, "density": 0.0, "max_episode_steps": 8, "epoch_steps": 16}
RULES = {"max_agents": 4, "max_map_size": 10, "max_agent_density": 0.5, "verbose": 1}
THREADS = {"OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def write_config(path: Path, threshold: float = 0.0, window: int = 2, **overrides) -> Path:
    callback = {"sb3_sacha.common.curriculum.CurriculumCallback": {"threshold": threshold, "window": window, **RULES}}
    config = {
        "POMAPF-v0": {**TINY, "n_timesteps": 300, "n_envs": 2, "env_kwargs": TASK},
        CURRICULUM_ENV_ID: {**TINY, "n_timesteps": 300, "env_kwargs": CURRICULUM, "callback": [callback]},
    }
    config["POMAPF-v0"].update(overrides)
    path.write_text(yaml.safe_dump(config))
    return path


def checkpoints(folder: Path) -> list[tuple[int, Path]]:
    found = [(int(m.group(1)), p) for p in folder.glob("rl_model_*_steps.zip") if (m := re.search(r"_(\d+)_steps", p.name))]
    return sorted(found)


@pytest.mark.parametrize("algo", SACHA_ALGOS)
@pytest.mark.parametrize("env_id", ["POMAPF-v0", CURRICULUM_ENV_ID])
def test_shipped_configs_pass_the_checks(algo: str, env_id: str, tmp_path) -> None:
    entry = load_entry(default_config(algo), env_id)
    assert entry["policy"] == ("AttnPolicy" if algo == "sacha" else "AttnCommPolicy")
    register_zoo()
    manager = SACHAExperimentManager(argparse.Namespace(), algo, env_id, str(tmp_path), config=str(default_config(algo)))
    hyperparams, _ = manager.read_hyperparameters()
    processed, _, callbacks, _ = manager._preprocess_hyperparams(hyperparams)  # builds the env and a model: the dry run
    expected_rows = 72 if env_id == CURRICULUM_ENV_ID else 8 * 4
    assert manager.n_envs == expected_rows and "n_timesteps" not in processed
    assert [type(c).__name__ for c in callbacks] == (["CurriculumCallback"] if env_id == CURRICULUM_ENV_ID else [])


@pytest.mark.parametrize(("override", "message"), [
    ({"learning_rat": 0.001}, "unknown key 'learning_rat' (did you mean 'learning_rate'?)"),
    ({"normalize": True}, "'normalize' is not supported"),
    ({"seed": 3}, "comes from the command line"),
    ({"n_timesteps": "1e6"}, "n_timesteps must be a positive whole number"),
    ({"n_envs": 0}, "n_envs must be a positive integer"),
    ({"policy": "MlpPolicy"}, "policy must be one of"),
    ({"actor_loss": "reinforce"}, "actor_loss must be one of"),
    ({"env_kwargs": {"num_agent": 3}}, "unexpected keyword argument 'num_agent'"),
])
def test_config_errors_stop_before_anything_is_built(override, message, tmp_path, capsys) -> None:
    config = write_config(tmp_path / "bad.yml", **override)
    assert train_main(["--env", "POMAPF-v0", "-conf", str(config), "-f", str(tmp_path / "logs")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "logs").exists()


def test_other_errors_are_clear(tmp_path, capsys) -> None:
    logs = str(tmp_path / "logs")
    unknown_id = tmp_path / "ids.yml"
    unknown_id.write_text(yaml.safe_dump({"POMAPF-v1": {"policy": "AttnPolicy", "n_timesteps": 10}}))
    assert train_main(["-conf", str(unknown_id), "-f", logs]) == 2
    assert "unknown environment id 'POMAPF-v1' (did you mean 'POMAPF-v0'?)" in capsys.readouterr().err
    config = write_config(tmp_path / "ok.yml")
    assert train_main(["--algo", "ppo", "-conf", str(config), "-f", logs]) == 2
    assert "the SACHA zoo trains sacha, sacha_c" in capsys.readouterr().err
    assert train_main(["-conf", str(config), "-f", logs, "-params", "tua:0.01"]) == 2  # -params are checked too
    assert "unknown key 'tua' (did you mean 'tau'?)" in capsys.readouterr().err
    assert train_main(["--env", "CartPole-v1", "-conf", str(config), "-f", logs]) == 2
    assert "Hyperparameters not found for sacha-CartPole-v1" in capsys.readouterr().err
    bad_rule = yaml.safe_load(config.read_text())
    bad_rule[CURRICULUM_ENV_ID]["callback"][0]["sb3_sacha.common.curriculum.CurriculumCallback"]["threshold"] = 2.0
    (tmp_path / "rule.yml").write_text(yaml.safe_dump(bad_rule))
    assert train_main(["--env", CURRICULUM_ENV_ID, "-conf", str(tmp_path / "rule.yml"), "-f", logs]) == 2
    assert "threshold must lie in [0, 1]" in capsys.readouterr().err
    with pytest.raises(ZooConfigError, match="not found"):
        load_entry(tmp_path / "missing.yml", "POMAPF-v0")
    assert not (tmp_path / "logs").exists()


def test_zoo_training_writes_rl_zoo_layout_tensorboard_and_enjoys(tmp_path, capsys) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    config, logs, tb = write_config(tmp_path / "tiny.yml"), tmp_path / "logs", tmp_path / "tb"
    assert train_main(["--env", "POMAPF-v0", "-conf", str(config), "-f", str(logs), "--seed", "0", "--eval-freq", "120",
                       "--eval-episodes", "1", "--save-freq", "120", "-tb", str(tb), "-P"]) == 0
    run = logs / "sacha" / "POMAPF-v0_1"
    for name in ("POMAPF-v0.zip", "POMAPF-v0/config.yml", "POMAPF-v0/args.yml", "rl_model_120_steps.zip", "monitor.csv",
                 "evaluations.npz", "best_model.zip"):
        assert (run / name).is_file(), name
    model = SACHA.load(run / "POMAPF-v0.zip")
    assert model.num_timesteps >= 300 and model.n_envs == 6  # 2 instances of 3 agents
    assert "AttnPolicy" in (run / "POMAPF-v0" / "config.yml").read_text()
    events = EventAccumulator(str(next(tb.rglob("events.out.tfevents.*")).parent))
    events.Reload()
    assert {"mapf/success_rate", "mapf/avg_step", "mapf/collisions_per_agent_step", "mapf/episode_reward", "train/entropy",
            "train/ent_coef", "train/actor_loss", "train/critic_loss", "time/fps", "eval/success_rate"} <= set(
        events.Tags()["scalars"])
    capsys.readouterr()
    assert enjoy_main(["-f", str(logs), "-n", "40"]) == 0
    out = capsys.readouterr().out
    assert "Episode Reward" in out and "Success rate" in out and "A" in out  # text rendering of the map


def test_one_optimize_trial(tmp_path) -> None:
    config, logs = write_config(tmp_path / "tiny.yml"), tmp_path / "logs"
    assert train_main(["--env", "POMAPF-v0", "-conf", str(config), "-f", str(logs), "--seed", "0", "-optimize",
                       "--n-trials", "1", "--n-evaluations", "1", "-n", "150", "--sampler", "random", "--pruner", "none",
                       "--eval-episodes", "1", "--no-optim-plots"]) == 0
    reports = list((logs / "sacha").glob("report_POMAPF-v0_1-trials-*.csv"))
    assert len(reports) == 1 and len(reports[0].read_text().splitlines()) == 2  # header and the trial


def test_killed_run_resumes_timesteps_buffer_and_curriculum_stage(tmp_path, capsys) -> None:
    config, logs = write_config(tmp_path / "grow.yml"), tmp_path / "logs"
    run = logs / "sacha" / f"{CURRICULUM_ENV_ID}_1"
    command = [sys.executable, "-m", "sb3_sacha.cli.train", "--env", CURRICULUM_ENV_ID, "-conf", str(config), "-f", str(logs),
               "--seed", "0", "--eval-freq", "-1", "--save-freq", "240", "--save-replay-buffer", "-n", "10000000"]
    with open(tmp_path / "run.log", "w") as log:
        process = subprocess.Popen(command, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, env={**os.environ, **THREADS})
        try:
            deadline = time.monotonic() + 240
            while not checkpoints(run):  # a checkpoint zip exists only once complete (written, then renamed)
                assert process.poll() is None, (tmp_path / "run.log").read_text()
                assert time.monotonic() < deadline, "no checkpoint in time"
                time.sleep(0.05)
        finally:
            process.kill()
            process.wait()
    steps, checkpoint = checkpoints(run)[-1]
    saved = SACHA.load(checkpoint)
    saved_buffer = load_from_pkl(run / f"rl_model_replay_buffer_{steps}_steps.pkl")
    assert isinstance(saved_buffer, MultiAgentReplayBuffer) and saved.num_timesteps == steps and saved.curriculum.stage >= 1

    resume = write_config(tmp_path / "resume.yml", threshold=1.0, window=1000)  # no promotion while resuming
    assert train_main(["--env", CURRICULUM_ENV_ID, "-conf", str(resume), "-f", str(logs), "-i", str(checkpoint), "-n", "60",
                       "--seed", "1", "--eval-freq", "-1", "--save-replay-buffer"]) == 0
    assert f"restored curriculum at stage {saved.curriculum.stage}" in capsys.readouterr().out
    resumed_run = logs / "sacha" / f"{CURRICULUM_ENV_ID}_2"
    final = SACHA.load(resumed_run / f"{CURRICULUM_ENV_ID}.zip")
    assert steps + 60 <= final.num_timesteps < steps + 60 + 6  # the count continued (6 agent rows per step)
    assert final.curriculum.stage == saved.curriculum.stage and final.curriculum.pool == saved.curriculum.pool
    buffer = load_from_pkl(resumed_run / "replay_buffer.pkl")
    assert buffer.pos == saved_buffer.pos + (final.num_timesteps - steps) // 6  # the checkpoint's buffer was loaded
