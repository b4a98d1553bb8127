"""Issue #14: finished work is never lost, settings do not depend on each other, models load without running code."""

from __future__ import annotations

import base64
import builtins
import contextlib
import io
import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common import save_util
from torch import nn

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.cli.benchmark import main, progress_path
from sb3_sacha.common.curriculum import Curriculum
from sb3_sacha.envs import make_pomapf
from sb3_sacha.evaluation import rollouts, runner
from sb3_sacha.evaluation.rollouts import run_episode
from sb3_sacha.pretrained import PRETRAINED, pretrained_path
from sb3_sacha.sacha.safe_load import UnsafeModelError, check_model_file, describe_pickle

MAP = "random-32-32-10"
SMALL = {"features_extractor_kwargs": {"features_dim": 16, "channels": 4, "num_heads": 2}}


def tiny_venv(**kwargs) -> AgentVecEnv:
    return AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=3, map_size=8, density=0.1, max_episode_steps=16,
                                            **kwargs) for _ in range(2)])


def tiny_model(path: Path, **kwargs) -> Path:
    SACHA("AttnPolicy", tiny_venv(), buffer_size=100, seed=0, policy_kwargs=SMALL, **kwargs).save(path)
    return path


def bench(args: list[str], maps_dir: Path, scen_dir: Path, capsys) -> tuple[int, str]:
    code = main(["--maps-dir", str(maps_dir), "--scen-dir", str(scen_dir), "--quiet", *args])
    return code, capsys.readouterr().err


def rows_of(path: Path) -> list[tuple]:
    return [(r["map"], r["n_agents"], r["success_rate"], r["avg_step"]) for r in json.loads(path.read_text())["results"]]


GREEDY = ["--policy", "greedy", "--maps", MAP, "--scen-files", "2", "--max-steps", "24"]


# ------------------------------------------------------------------ group 2: never lose finished work
def test_an_interrupted_run_keeps_its_finished_settings_and_resumes(tmp_path, maps_dir, scen_dir, capsys,
                                                                    monkeypatch) -> None:
    full = tmp_path / "full.json"
    assert bench([*GREEDY, "--agents", "4,8,12", "--out", str(full)], maps_dir, scen_dir, capsys)[0] == 0
    assert not progress_path(full).exists()  # removed once --out is written

    out, paths = tmp_path / "run.json", tmp_path / "paths"
    real, calls, interrupt = runner.run_setting, [], [True]

    def interrupted(setting, *args, **kwargs):
        calls.append(setting.n_agents)
        if setting.n_agents == 8 and interrupt[0]:
            raise KeyboardInterrupt
        return real(setting, *args, **kwargs)

    monkeypatch.setattr(runner, "run_setting", interrupted)
    code, err = bench([*GREEDY, "--agents", "4,8,12", "--out", str(out), "--save-paths", str(paths)], maps_dir, scen_dir,
                      capsys)
    assert code == 130 and "1 finished setting(s) kept in" in err and "--resume" in err
    assert not out.exists() and progress_path(out).is_file()
    assert sorted(p.name for p in paths.iterdir()) == [f"{MAP}-dev-{k}-4.json" for k in (1, 2)]  # written as it finished

    code, err = bench([*GREEDY, "--agents", "4,8,12", "--out", str(out), "--save-paths", str(paths)], maps_dir, scen_dir,
                      capsys)
    assert code == 2 and "pass --resume" in err  # not overwritten by mistake

    calls.clear()
    interrupt[0] = False
    code, err = bench([*GREEDY, "--agents", "4,8,12", "--out", str(out), "--save-paths", str(paths), "--resume"], maps_dir,
                      scen_dir, capsys)
    assert code == 0, err
    assert calls == [8, 12]  # the finished setting is not run again
    assert rows_of(out) == rows_of(full)  # and the resumed run gives what an uninterrupted one gives
    assert json.loads(out.read_text())["config"]["resumed"] == 1
    assert not progress_path(out).exists() and len(list(paths.iterdir())) == 6


def test_a_failing_setting_keeps_the_others_and_says_resume(tmp_path, maps_dir, scen_dir, capsys, monkeypatch) -> None:
    real = runner.run_setting

    def fails_on_8(setting, *args, **kwargs):
        if setting.n_agents == 8:
            raise ValueError("disk trouble")
        return real(setting, *args, **kwargs)

    monkeypatch.setattr(runner, "run_setting", fails_on_8)
    out = tmp_path / "run.json"
    code, err = bench([*GREEDY, "--agents", "4,8", "--out", str(out)], maps_dir, scen_dir, capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "disk trouble" in err and "1 finished setting(s) kept in" in err and "--resume" in err
    lines = progress_path(out).read_text().splitlines()
    assert len(lines) == 2 and json.loads(lines[1])["row"]["n_agents"] == 4


def test_a_final_write_that_fails_keeps_the_results_in_a_temporary_file(tmp_path, maps_dir, scen_dir, capsys,
                                                                        monkeypatch) -> None:
    from sb3_sacha.cli import benchmark

    out = tmp_path / "run.json"
    real = benchmark._write_results

    def refuse_next_to_out(target: Path, document: dict) -> None:
        if Path(target).parent == out.parent:
            raise PermissionError(13, "Permission denied")
        real(target, document)

    monkeypatch.setattr(benchmark, "_write_results", refuse_next_to_out)
    code, err = bench([*GREEDY, "--agents", "4", "--out", str(out)], maps_dir, scen_dir, capsys)
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert f"cannot write {out}: Permission denied" in err and ".tmp" not in err  # the user's file, not a temporary one
    kept = Path(err.strip().rsplit("kept in ", 1)[1])
    assert json.loads(kept.read_text())["results"][0]["n_agents"] == 4
    assert progress_path(out).is_file()  # --resume can still finish the job
    kept.unlink()


def test_a_failed_save_leaves_the_model_before_untouched(tmp_path, monkeypatch) -> None:
    path = tiny_model(tmp_path / "m.zip")
    before = path.read_bytes()
    model = SACHA.load(path)

    def broken(*args, **kwargs):
        raise RuntimeError("the disk filled up")

    monkeypatch.setattr(save_util, "data_to_json", broken)  # fails after SB3 has opened its output
    with pytest.raises(RuntimeError, match="disk filled"):
        model.save(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.zip"], "no partial zip is left"


def test_save_names_a_place_it_cannot_write_and_adds_the_suffix(tmp_path) -> None:
    model = SACHA.load(tiny_model(tmp_path / "m.zip"))
    with pytest.raises(OSError, match="cannot write /proc/x.zip"):  # SB3's own save recursed until RecursionError
        model.save("/proc/x.zip")
    (tmp_path / "folder.zip").mkdir()
    with pytest.raises(OSError, match="folder.zip: it is a folder"):  # SB3 would write folder.zip_2 instead
        model.save(tmp_path / "folder.zip")
    model.save(tmp_path / "plain")
    assert SACHA.load(tmp_path / "plain.zip").num_timesteps == model.num_timesteps
    buffer = io.BytesIO()
    model.save(buffer)
    assert zipfile.is_zipfile(io.BytesIO(buffer.getvalue()))


# ------------------------------------------------------------------ group 3: duplicate and order-dependent settings
def test_duplicate_settings_are_one_setting_also_with_workers(tmp_path, maps_dir, scen_dir, capsys) -> None:
    once, twice = tmp_path / "once.json", tmp_path / "twice.json"
    assert bench([*GREEDY, "--agents", "4,8", "--out", str(once)], maps_dir, scen_dir, capsys)[0] == 0
    code, err = bench(["--policy", "greedy", "--maps", f"{MAP},{MAP}.map", "--scen-files", "2", "--max-steps", "24",
                       "--agents", "4,4,8", "--workers", "2", "--out", str(twice)], maps_dir, scen_dir, capsys)
    assert code == 0, err
    assert rows_of(twice) == rows_of(once)


def test_a_settings_results_do_not_depend_on_the_others(tmp_path, maps_dir, scen_dir, capsys) -> None:
    model = tiny_model(tmp_path / "m.zip")
    base = ["--policy", str(model), "--maps", MAP, "--scen-files", "2", "--max-steps", "12"]  # sampled actions
    results = {}
    for name, agents in (("alone", "4"), ("after", "3,4"), ("before", "4,3")):
        out = tmp_path / f"{name}.json"
        assert bench([*base, "--agents", agents, "--out", str(out)], maps_dir, scen_dir, capsys)[0] == 0
        results[name] = next(row for row in rows_of(out) if row[1] == 4)
    assert results["alone"] == results["after"] == results["before"]


def test_setting_seeds_come_from_the_setting() -> None:
    setting = runner.Setting(MAP, Path("m.map"), 4, (), 8, index=0)
    moved = runner.Setting(MAP, Path("m.map"), 4, (), 8, index=7)
    assert runner.setting_seed(setting, 0) == runner.setting_seed(moved, 0)
    assert runner.setting_seed(setting, 0) != runner.setting_seed(runner.Setting(MAP, Path("m.map"), 8, (), 8), 0)
    assert runner.setting_seed(setting, 1) != runner.setting_seed(setting, 0)
    assert runner.setting_seed(setting, None) is None


# ------------------------------------------------------------------ a step limit costs only the steps taken
class RandomRecorder:
    """Random moves, the rows' positions recorded at each call (what the rollout's paths must hold)."""

    def __init__(self, seed: int) -> None:
        self.rng, self.seen = np.random.default_rng(seed), []

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.seen.append(np.asarray(obs["position"]).copy())
        return self.rng.integers(0, 5, size=len(obs["position"])), state


def test_a_huge_step_limit_runs_in_the_memory_of_the_steps_taken() -> None:
    env = make_pomapf("POMAPF-v0", num_agents=3, map_size=8, density=0.0, max_episode_steps=10**13)
    episode = run_episode("pibt", env, seed=0)  # the whole limit as one buffer would be 2.4 * 10^14 bytes
    assert episode.env_metrics["success"]
    assert episode.paths.shape[1] == episode.env_metrics["steps"] + 1


def test_paths_past_the_first_buffer_keep_every_step() -> None:
    env = make_pomapf("POMAPF-v0", num_agents=3, map_size=8, density=0.1, max_episode_steps=2600)
    recorder = RandomRecorder(0)
    episode = run_episode(recorder, env, seed=0)
    steps = episode.paths.shape[1] - 1
    assert steps > rollouts._FIRST_CHUNK * 2, "the random walk must outlast two buffers"
    recorded = np.stack(recorder.seen)  # the positions before each step: steps 0 .. steps - 1
    assert np.array_equal(episode.paths[:, :steps].transpose(1, 0, 2), recorded[:steps])


# ------------------------------------------------------------------ group 4: loading without running code
@pytest.mark.parametrize("name", sorted(PRETRAINED))
def test_shipped_models_load_by_the_safe_path_as_sb3_loads_them(name: str) -> None:
    path = pretrained_path(name)
    check_model_file(path)  # every pickled field has a safe recipe
    safe, trusted = SACHA.load(path, device="cpu"), SACHA.load(path, device="cpu", trusted=True)
    assert type(safe.policy) is type(trusted.policy)
    for (key, value), (other, expected) in zip(safe.policy.state_dict().items(), trusted.policy.state_dict().items()):
        assert key == other and th.equal(value, expected)
    assert str(safe.observation_space) == str(trusted.observation_space) and safe.action_space == trusted.action_space
    assert (safe.train_freq, safe.replay_buffer_class, list(safe.ep_info_buffer or [])) == \
        (trusted.train_freq, trusted.replay_buffer_class, list(trusted.ep_info_buffer or []))
    assert safe.lr_schedule(0.5) == pytest.approx(trusted.lr_schedule(0.5))


class Payload:
    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):
        return builtins.open, (str(self.path), "w")


def plant(source: Path, target: Path, key: str, value: object) -> Path:
    with zipfile.ZipFile(source) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    data[key] = {":type:": "<class 'object'>", ":serialized:": base64.b64encode(pickle.dumps(value)).decode()}
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(target, "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    return target


@pytest.mark.parametrize("key", ["learning_rate", "policy_class", "observation_space", "curriculum", "_last_obs_extra"])
def test_a_pickle_payload_is_refused_and_does_not_run(tmp_path, key: str) -> None:
    marker = tmp_path / "created-by-the-payload"
    evil = plant(tiny_model(tmp_path / "m.zip"), tmp_path / "evil.zip", key, Payload(marker))
    with pytest.raises(ValueError, match="evil.zip") as raised:
        SACHA.load(evil)
    assert not marker.exists()
    if key != "observation_space":  # a space is read from its JSON text, never from the pickle
        assert isinstance(raised.value, UnsafeModelError) or "not a SACHA" in str(raised.value)
    if key == "learning_rate":
        assert "io.open" in str(raised.value) and "trusted=True" in str(raised.value)
        with contextlib.suppress(Exception):  # SB3's own unpickling: the payload really runs
            SACHA.load(evil, trusted=True)
        assert marker.exists()


def test_the_pickle_reader_only_describes(tmp_path) -> None:
    marker = tmp_path / "x"
    node = describe_pickle(pickle.dumps(Payload(marker)))
    assert str(node.func) == "io.open" and node.args == (str(marker), "w") and not marker.exists()


def test_classes_schedules_and_the_curriculum_are_rebuilt(tmp_path) -> None:
    kwargs = {**SMALL, "gcn_activation": nn.ReLU, "optimizer_class": th.optim.AdamW}
    model = SACHA("AttnCommPolicy", tiny_venv(), buffer_size=100, policy_kwargs=kwargs, train_freq=(2, "step"),
                  target_entropy=0.4)
    model.curriculum = Curriculum([(2, 10), (3, 10)], threshold=0.5, window=4)
    model.curriculum.record(model.curriculum.pool[0], True)
    path = tmp_path / "m.zip"
    model.save(path)
    loaded = SACHA.load(path)
    assert loaded.policy.gcn_activation is nn.ReLU and isinstance(loaded.policy.actor.optimizer, th.optim.AdamW)
    assert tuple(loaded.train_freq) == tuple(model.train_freq) and loaded.target_entropy == 0.4
    assert loaded.curriculum.state_dict() == model.curriculum.state_dict()
    assert loaded.curriculum.rules == model.curriculum.rules


def test_a_function_schedule_needs_custom_objects_or_trust(tmp_path) -> None:
    path = tmp_path / "m.zip"
    SACHA("AttnPolicy", tiny_venv(), buffer_size=100, policy_kwargs=SMALL, learning_rate=lambda p: 1e-3 * p).save(path)
    with pytest.raises(UnsafeModelError, match="'learning_rate'"):
        SACHA.load(path)
    assert SACHA.load(path, custom_objects={"learning_rate": 1e-4}).learning_rate == 1e-4
    assert SACHA.load(path, trusted=True).lr_schedule(0.5) == pytest.approx(5e-4)


def test_the_heuristic_normalisation_is_recorded_and_checked(tmp_path) -> None:
    path = tmp_path / "g.zip"
    SACHA("AttnPolicy", tiny_venv(heuristic_norm="global"), buffer_size=100, policy_kwargs=SMALL).save(path)
    assert SACHA.load(path).heuristic_norm == "global"
    assert SACHA.load(path, env=tiny_venv(heuristic_norm="global")).heuristic_norm == "global"
    with pytest.raises(ValueError, match="heuristic_norm='global'"):
        SACHA.load(path, env=tiny_venv())
    legacy = Path(__file__).resolve().parents[1] / "benchmarks" / "models" / "sacha_c_reference.zip"
    assert SACHA.load(legacy, env=tiny_venv()).heuristic_norm is None  # saved before the record


def test_a_safely_loaded_model_trains_and_predicts_on_more_rows(tmp_path) -> None:
    path = tiny_model(tmp_path / "m.zip", learning_starts=10)
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=3, map_size=8, density=0.1, max_episode_steps=16)
                        for _ in range(3)])
    model = SACHA.load(path, env=venv)
    model.learn(30, reset_num_timesteps=False)
    actions, state = model.predict(venv.reset(), deterministic=True)
    assert actions.shape == (9,) and state.shape == (9, model.policy.hidden_size) and np.isfinite(state).all()


# ------------------------------------------------------------------ train -i leaves nothing behind
def test_train_from_a_bad_zip_makes_no_run_folder(tmp_path, capsys) -> None:
    from sb3_sacha.cli.train import main as train_main

    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"PK\x05\x06" + b"\x00" * 18)  # an empty zip: no 'data'
    logs = tmp_path / "logs"
    assert train_main(["-f", str(logs), "-i", str(bad), "-n", "100"]) == 2
    assert "no 'data' entry" in capsys.readouterr().err and not logs.exists()


def test_render_keeps_a_picture_it_cannot_write(tmp_path, capsys, monkeypatch) -> None:
    from sb3_sacha.cli import render

    out = tmp_path / "episode.png"
    real = render.save_episode

    def refuse_out(target: Path, *args) -> None:
        if Path(target) == out:
            raise PermissionError(13, "Permission denied")
        real(target, *args)

    monkeypatch.setattr(render, "save_episode", refuse_out)
    code = render.main(["--policy", "greedy", "--map", MAP, "--agents", "4", "--max-steps", "8", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1 and len(err.strip().splitlines()) == 1 and str(out) in err
    kept = Path(err.strip().rsplit("kept in ", 1)[1])
    assert kept.suffix == ".png" and kept.stat().st_size > 0 and not out.exists()
    kept.unlink()
