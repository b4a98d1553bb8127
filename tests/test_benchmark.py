"""``sb3-sacha benchmark`` end to end on a few small instances, re-judging the saved paths without the environment."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.cli.benchmark import main
from sb3_sacha.envs import POMAPFEnv, load_map, load_scen, make_pomapf
from sb3_sacha.envs.config import ACTION_DELTAS, HEURISTIC_NORMS
from sb3_sacha.evaluation import aggregate, format_table, judge_paths, read_solution, runner, validate_paths
from sb3_sacha.evaluation.policies import ActiveRowsModel

MAP = "random-32-32-10"
SMALL = {"features_dim": 16, "channels": 4, "num_heads": 2}


def tiny_model(tmp_path: Path, policy: str = "AttnPolicy", fov_size: int = 9, heuristic_norm: str = "relative") -> Path:
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=3, map_size=8, density=0.1, max_episode_steps=16,
                                            fov_size=fov_size, heuristic_norm=heuristic_norm) for _ in range(2)])
    model = SACHA(policy, venv, buffer_size=100, seed=0, policy_kwargs={"features_extractor_kwargs": SMALL})
    path = tmp_path / f"{policy}-{fov_size}-{heuristic_norm}.zip"
    model.save(path)
    return path


def run(args: list[str], maps_dir: Path, scen_dir: Path, capsys) -> tuple[int, str, str]:
    code = main(["--maps-dir", str(maps_dir), "--scen-dir", str(scen_dir), "--quiet", *args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def rejudge(paths_dir: Path, maps_dir: Path, scen_dir: Path) -> dict[tuple[str, int], dict]:
    """Metrics of every saved solution from its paths, the map and the scenario alone (no environment)."""
    episodes: dict[tuple[str, int], list] = {}
    for file in sorted(paths_dir.glob("*.json")):
        solution = read_solution(file)
        grid = load_map(maps_dir / f"{solution['map']}.map")
        starts, goals = load_scen(scen_dir / solution["scen"], solution["n_agents"])
        assert validate_paths(grid, solution["paths"], starts, solution["max_steps"]) == [], file
        episodes.setdefault((solution["map"], solution["n_agents"]), []).append(
            judge_paths(solution["paths"], goals, solution["max_steps"]))
    return {key: aggregate(value) for key, value in episodes.items()}


def replay(solution: dict, maps_dir: Path, scen_dir: Path) -> None:
    """Step a fresh environment with the moves of the saved paths: it must follow them exactly."""
    starts, goals = load_scen(scen_dir / solution["scen"], solution["n_agents"])
    env = POMAPFEnv(load_map(maps_dir / f"{solution['map']}.map"), starts, goals, max_episode_steps=solution["max_steps"])
    length = max(len(path) for path in solution["paths"])
    padded = np.stack([np.concatenate([p, np.repeat(p[-1:], length - len(p), axis=0)]) for p in solution["paths"]])
    deltas = {delta: action for action, delta in enumerate(ACTION_DELTAS)}
    env.reset()
    for t in range(1, length):
        actions = [deltas[tuple((padded[i, t] - padded[i, t - 1]).tolist())] for i in range(len(padded))]
        env.step(np.array(actions))
        assert (env.positions == padded[:, t]).all()


def test_greedy_end_to_end_json_paths_and_rejudging(tmp_path, maps_dir, scen_dir, capsys) -> None:
    out, paths_dir, md = tmp_path / "out.json", tmp_path / "paths", tmp_path / "table.md"
    code, stdout, err = run(["--policy", "greedy", "--maps", MAP, "--agents", "4,8", "--scen-files", "2",
                             "--scen-label", "dev", "--max-steps", "64", "--out", str(out), "--save-paths", str(paths_dir),
                             "--markdown", str(md)],
                            maps_dir, scen_dir, capsys)
    assert code == 0, err
    data = json.loads(out.read_text())
    assert data["config"]["policy"] == "greedy" and data["config"]["max_steps"] == {MAP: 64}
    rows = data["results"]
    assert [(row["map"], row["n_agents"], row["instances"]) for row in rows] == [(MAP, 4, 2), (MAP, 8, 2)]
    for row in rows:
        for key in ("success_rate", "avg_step", "runtime_s", "collisions_per_agent_step", "shield"):
            assert key in row
        assert row["violations"] == 0 and row["judge_mismatches"] == 0
        assert row["paper_avg_step"]["SACHA"] > 0
    files = sorted(path.name for path in paths_dir.iterdir())
    assert files == [f"{MAP}-dev-{k}-{n}.json" for k in (1, 2) for n in (4, 8)]
    judged = rejudge(paths_dir, maps_dir, scen_dir)
    for row in rows:
        again = judged[row["map"], row["n_agents"]]
        assert again["instances"] == row["instances"]
        assert again["success_rate"] == pytest.approx(row["success_rate"])
        assert again["avg_step"] == pytest.approx(row["avg_step"])
    for file in paths_dir.iterdir():
        replay(read_solution(file), maps_dir, scen_dir)
    assert "random32" in stdout and "29.93" in stdout  # the paper's SACHA figure beside ours
    assert md.read_text().startswith("| Map | Agents | CBS")


def test_from_json_reports_without_running(tmp_path, maps_dir, scen_dir, capsys) -> None:
    out = tmp_path / "out.json"
    assert run(["--policy", "greedy", "--maps", MAP, "--agents", "4", "--scen-files", "1", "--max-steps", "8",
                "--out", str(out)], maps_dir, scen_dir, capsys)[0] == 0
    md = tmp_path / "again.md"
    code, stdout, _ = run(["--from-json", str(out), "--markdown", str(md)], maps_dir, scen_dir, capsys)
    assert code == 0 and "greedy" in stdout and "avg step" in stdout and "greedy success" in md.read_text()


def test_format_table_marks_settings_the_paper_lacks() -> None:
    row = {"map": "random-32-32-20", "n_agents": 4, "avg_step": 10.0, "success_rate": 1.0, "runtime_s": 0.1}
    text = format_table({"x": [row]})
    assert "random-32-32-20" in text and "—" in text and "100%" in text


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--policy", "greedy", "--maps", "no-such-map", "--agents", "4", "--scen-files", "1"], "no-such-map.map"),
        (["--policy", "greedy", "--maps", MAP, "--agents", "65", "--scen-files", "1"], f"{MAP}-dev-1.scen"),
        (["--policy", "greedy", "--maps", MAP, "--agents", "4", "--scen-files", "999"], "999"),
        (["--policy", "no-such-policy", "--maps", MAP, "--agents", "4", "--scen-files", "1"], "no-such-policy"),
        (["--policy", "greedy", "--maps", MAP, "--agents", "4", "--scen-files", "1", "--scen-label", "even"],
         f"{MAP}-even-*.scen"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, maps_dir, scen_dir, capsys, args, needle) -> None:
    out, paths_dir = tmp_path / "out.json", tmp_path / "paths"
    code, _, err = run([*args, "--out", str(out), "--save-paths", str(paths_dir)], maps_dir, scen_dir, capsys)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and needle in err
    assert list(tmp_path.iterdir()) == []


def test_model_with_another_observation_space_is_refused(tmp_path, maps_dir, scen_dir, capsys) -> None:
    model = tiny_model(tmp_path, fov_size=7)
    out = tmp_path / "out.json"
    code, _, err = run(["--policy", str(model), "--maps", MAP, "--agents", "4", "--scen-files", "1", "--out", str(out)],
                       maps_dir, scen_dir, capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert model.name in err and "observation space" in err and not out.exists()


@pytest.mark.parametrize("policy", ["AttnPolicy", "AttnCommPolicy"])
def test_sacha_model_zip_runs_through_the_benchmark(tmp_path, maps_dir, scen_dir, capsys, policy) -> None:
    model = tiny_model(tmp_path, policy)
    out, paths_dir = tmp_path / "out.json", tmp_path / "paths"
    code, _, err = run(["--policy", str(model), "--maps", MAP, "--agents", "4,8", "--scen-files", "2", "--max-steps", "12",
                        "--stochastic", "--out", str(out), "--save-paths", str(paths_dir)], maps_dir, scen_dir, capsys)
    assert code == 0, err
    rows = json.loads(out.read_text())["results"]
    judged = rejudge(paths_dir, maps_dir, scen_dir)
    for row in rows:
        assert row["violations"] == 0 and row["judge_mismatches"] == 0
        assert judged[row["map"], row["n_agents"]]["avg_step"] == pytest.approx(row["avg_step"])


@pytest.mark.parametrize("rule", ["lowest_index", "cancel_all"])
def test_vertex_conflict_rule_reaches_the_benchmark_environments(tmp_path, maps_dir, scen_dir, capsys, record_envs,
                                                                 rule) -> None:
    built = record_envs(runner)
    out = tmp_path / "out.json"
    code, _, err = run(["--policy", "greedy", "--maps", MAP, "--agents", "4", "--scen-files", "2", "--max-steps", "8",
                        "--vertex-conflicts", rule, "--out", str(out)], maps_dir, scen_dir, capsys)
    assert code == 0, err
    assert [env.vertex_conflicts for env in built] == [rule, rule]  # one environment per scenario file
    assert json.loads(out.read_text())["config"]["vertex_conflicts"] == rule


@pytest.mark.parametrize("norm", HEURISTIC_NORMS)
def test_the_environments_take_the_heuristic_norm_the_model_records(tmp_path, maps_dir, scen_dir, capsys, record_envs,
                                                                     norm) -> None:
    built = record_envs(runner)
    model, out = tiny_model(tmp_path, heuristic_norm=norm), tmp_path / "out.json"
    code, _, err = run(["--policy", str(model), "--maps", MAP, "--agents", "4",
                        "--scen-files", "2", "--max-steps", "4", "--out", str(out)], maps_dir, scen_dir, capsys)
    assert code == 0, err
    assert [env.heuristic_norm for env in built] == [norm, norm]
    assert json.loads(out.read_text())["config"]["heuristic_norm"] == norm
    other = next(name for name in HEURISTIC_NORMS if name != norm)  # a named norm the model was not trained on
    code, _, err = run(["--policy", str(model), "--maps", MAP, "--agents", "4", "--heuristic-norm", other,
                        "--out", str(tmp_path / "other.json")], maps_dir, scen_dir, capsys)
    assert code == 2 and f"heuristic_norm={norm!r}" in err and not (tmp_path / "other.json").exists()


def test_workers_split_settings_and_give_the_same_results(tmp_path, maps_dir, scen_dir, capsys) -> None:
    base = ["--policy", "greedy", "--maps", MAP, "--agents", "4,8", "--scen-files", "2", "--max-steps", "32"]
    results = []
    for workers in ("1", "2"):
        out = tmp_path / f"out{workers}.json"
        assert run([*base, "--workers", workers, "--out", str(out)], maps_dir, scen_dir, capsys)[0] == 0
        results.append([(r["n_agents"], r["success_rate"], r["avg_step"]) for r in json.loads(out.read_text())["results"]])
    assert results[0] == results[1]


def test_active_rows_model_matches_the_full_batch(tmp_path) -> None:
    model = SACHA.load(tiny_model(tmp_path, "AttnCommPolicy"))
    venv = AgentVecEnv([lambda n=n: make_pomapf("POMAPF-v0", num_agents=n, map_size=10, density=0.1) for n in (3, 4, 2)])
    venv.seed(1)
    obs = venv.reset()
    full, full_state = model.predict(obs, None, None, deterministic=True)
    active = ActiveRowsModel(model)
    active.active = venv.agent_instance != 1  # instance 1 finished
    part, part_state = active.predict(obs, None, None, deterministic=True)
    keep = active.active
    assert (part[keep] == full[keep]).all() and (part[~keep] == 4).all()
    assert np.allclose(part_state[keep], full_state[keep], atol=1e-5) and (part_state[~keep] == 0).all()


@pytest.mark.parametrize("policy", ["greedy", "model"])
def test_pibt_shield_makes_the_run_collision_free(tmp_path, maps_dir, scen_dir, capsys, policy) -> None:
    spec = str(tiny_model(tmp_path, "AttnCommPolicy")) if policy == "model" else policy
    out, paths_dir = tmp_path / "out.json", tmp_path / "paths"
    code, stdout, err = run(["--policy", spec, "--shield", "pibt", "--maps", MAP, "--agents", "8", "--scen-files", "2",
                             "--max-steps", "16", "--out", str(out), "--save-paths", str(paths_dir)], maps_dir, scen_dir,
                            capsys)
    assert code == 0, err
    (row,) = json.loads(out.read_text())["results"]
    assert row["shield"] == "pibt" and row["collisions"] == 0 and row["violations"] == 0
    assert "+pibt" in stdout
    assert rejudge(paths_dir, maps_dir, scen_dir)[MAP, 8]["avg_step"] == pytest.approx(row["avg_step"])


def test_active_rows_probabilities_match_the_full_batch(tmp_path) -> None:
    model = SACHA.load(tiny_model(tmp_path, "AttnCommPolicy"))
    venv = AgentVecEnv([lambda n=n: make_pomapf("POMAPF-v0", num_agents=n, map_size=10, density=0.1) for n in (3, 4, 2)])
    venv.seed(2)
    obs = venv.reset()
    active = ActiveRowsModel(model)
    full, _ = active.action_probabilities(obs)
    active.active = venv.agent_instance != 0
    part, _ = active.action_probabilities(obs)
    keep = active.active
    assert np.allclose(part[keep], full[keep], atol=1e-6) and (part[~keep] == np.eye(5)[4]).all()


def test_models_sample_by_default_reproducibly_and_baselines_keep_their_rule(tmp_path, maps_dir, scen_dir, capsys) -> None:
    model = tiny_model(tmp_path)
    base = ["--maps", MAP, "--agents", "4", "--scen-files", "2", "--max-steps", "12"]
    runs = {}
    for name, extra in (("a", []), ("b", []), ("argmax", ["--deterministic"]), ("greedy", None)):
        out, paths = tmp_path / f"{name}.json", tmp_path / f"paths-{name}"
        policy = ["--policy", "greedy"] if extra is None else ["--policy", str(model), *extra]
        code, _, err = run([*policy, *base, "--out", str(out), "--save-paths", str(paths)], maps_dir, scen_dir, capsys)
        assert code == 0, err
        solutions = [[np.asarray(p).tolist() for p in read_solution(file)["paths"]] for file in sorted(paths.glob("*.json"))]
        runs[name] = (json.loads(out.read_text())["config"]["deterministic"], solutions)
    assert runs["a"][0] is False and runs["argmax"][0] is True and runs["greedy"][0] is True
    assert runs["a"][1] == runs["b"][1]  # the same seed gives the same sampled paths
    assert runs["a"][1] != runs["argmax"][1]
