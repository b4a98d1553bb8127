"""Every row of docs/bad_inputs.md: the bad input, and the one-line message it gets, before anything runs.

Each case runs the command or call of its row and returns the message the user sees (a command must exit with
status 2 and print exactly one line on stderr; a call must raise). The message, with the test's folder written as
``DIR``, must be the row's message, so the table and the code cannot drift apart.
"""

from __future__ import annotations

import base64
import builtins
import json
import math
import os
import pickle
import re
import shutil
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import sb3_sacha
from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.envs import PlantedSwaps, POMAPFEnv, make_pomapf
from sb3_sacha.envs.maps import MAPS_PATH_ENV, SCEN_PATH_ENV, SHIPPED_MAPS_DIR, SHIPPED_SCEN_DIR
from sb3_sacha.evaluation.runner import EnvSettings, Setting, run_settings

REPO = Path(__file__).resolve().parent.parent
PACKAGE = Path(sb3_sacha.__file__).resolve().parent
TABLE = REPO / "docs" / "bad_inputs.md"
MAP = "random-32-32-10"
SMALL = {"features_extractor_kwargs": {"features_dim": 16, "channels": 4, "num_heads": 2}}
ROW = re.compile(r"^\| (?P<id>[a-z0-9-]+) \| .* \| `(?P<message>.*)` \|$")


# ------------------------------------------------------------------ what the cases run on
def tiny_venv(**kwargs) -> AgentVecEnv:
    return AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=3, map_size=8, density=0.1, max_episode_steps=16,
                                            **kwargs) for _ in range(2)])


class Payload:
    """Unpickled, it creates the file ``path`` (what a malicious model zip could do with any code)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):
        return builtins.open, (str(self.path), "w")


def with_data(source: Path, target: Path, change: Callable[[dict], None]) -> Path:
    """A copy of the model zip ``source`` whose ``data`` JSON is changed by ``change``."""
    with zipfile.ZipFile(source) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    change(data)
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(target, "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    return target


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """Models, maps and scenarios the cases use (built once)."""
    root = tmp_path_factory.mktemp("bad-inputs-data")
    out: dict[str, Path] = {"root": root}
    model = SACHA("AttnPolicy", tiny_venv(), buffer_size=100, seed=0, policy_kwargs=SMALL)
    out["model"] = root / "model.zip"
    model.save(out["model"])
    SACHA("AttnPolicy", tiny_venv(fov_size=7), buffer_size=100, policy_kwargs=SMALL).save(root / "fov7.zip")
    SACHA("AttnPolicy", tiny_venv(heuristic_norm="global"), buffer_size=100, policy_kwargs=SMALL).save(root / "global.zip")
    from stable_baselines3 import DQN

    DQN("MultiInputPolicy", tiny_venv(), buffer_size=100, learning_starts=0).save(root / "dqn.zip")
    (root / "text.zip").write_text("not a zip\n")
    with zipfile.ZipFile(root / "nodata.zip", "w") as archive:
        archive.writestr("policy.pth", b"")
    marker = root / "payload-ran"
    out["marker"] = marker

    def plant(data: dict) -> None:
        data["learning_rate"] = {":type:": "<class 'function'>",
                                 ":serialized:": base64.b64encode(pickle.dumps(Payload(marker))).decode()}

    with_data(out["model"], root / "payload.zip", plant)
    # maps and scenarios: the shipped random32 map and its first scenario, plus broken files for the last map
    maps, scens = root / "maps", root / "scen"
    maps.mkdir()
    scens.mkdir()
    shutil.copy(SHIPPED_MAPS_DIR / f"{MAP}.map", maps)
    shutil.copy(SHIPPED_SCEN_DIR / f"{MAP}-dev-1.scen", scens)
    header = "type octile\nheight 4\nwidth 4\nmap\n"
    (maps / "broken.map").write_text(header + "....\n..x.\n....\n....\n")
    (scens / "broken-1.scen").write_text("version 1\n0\tbroken.map\t4\t4\t0\t0\t3\t3\t6\n")
    (maps / "blocked.map").write_text(header + "@...\n....\n....\n....\n")
    (scens / "blocked-1.scen").write_text("version 1\n0\tblocked.map\t4\t4\t0\t0\t3\t3\t6\n")
    (maps / "walled.map").write_text(header + "..@.\n..@.\n..@.\n..@.\n")
    (scens / "walled-1.scen").write_text("version 1\n0\twalled.map\t4\t4\t0\t0\t3\t0\t3\n")
    (maps / "small.map").write_text(header + "....\n....\n....\n....\n")
    (scens / "small-1.scen").write_text("version 1\n0\tsmall.map\t5\t5\t0\t0\t3\t3\t6\n")
    (scens / "short-1.scen").write_text("version 1\n0\tshort.map\t4\t4\t0\t0\t3\t3\n")
    shutil.copy(maps / "small.map", maps / "short.map")
    out["maps"], out["scens"] = maps, scens
    out["file"] = root / "a-file"
    out["file"].write_text("")
    return out


@dataclass
class Ctx:
    tmp: Path
    files: dict[str, Path]
    capsys: pytest.CaptureFixture

    def f(self, name: str) -> str:
        return str(self.files[name]) if name in self.files else str(self.files["root"] / name)


def one_line(code: int, err: str, expected_code: int = 2) -> str:
    lines = err.strip().splitlines()
    assert code == expected_code, err
    assert len(lines) == 1, err
    return lines[0]


def cli(main: Callable, args: list[str], ctx: Ctx) -> str:
    try:
        code = main(args)
    except SystemExit as exit_:
        code = exit_.code if isinstance(exit_.code, int) else 1
    return one_line(code, ctx.capsys.readouterr().err)


def bench(ctx: Ctx, *args: str, data: bool = False) -> str:
    from sb3_sacha.cli.benchmark import main

    folders = ["--maps-dir", ctx.f("maps"), "--scen-dir", ctx.f("scens")] if data else []
    message = cli(main, [*folders, "--quiet", *args], ctx)
    assert not (ctx.tmp / "out.json").exists() and not (ctx.tmp / "out.progress.jsonl").exists()
    return message


def bench_model(ctx: Ctx, policy: str, *args: str) -> str:
    return bench(ctx, "--policy", policy, "--maps", MAP, "--agents", "4", "--scen-files", "1", "--out",
                 str(ctx.tmp / "out.json"), *args)


def greedy(ctx: Ctx, *args: str, data: bool = False) -> str:
    return bench(ctx, "--policy", "greedy", "--scen-files", "1", "--max-steps", "8", *args, data=data)


def render(ctx: Ctx, *args: str) -> str:
    from sb3_sacha.cli.render import main

    message = cli(main, ["--policy", "greedy", "--map", MAP, "--max-steps", "8", *args], ctx)
    return message


def demo(ctx: Ctx, *args: str) -> str:
    from sb3_sacha.cli.demo import main

    return cli(main, [*args], ctx)


def train(ctx: Ctx, *args: str) -> str:
    from sb3_sacha.cli.train import main

    logs = ctx.tmp / "logs"
    message = cli(main, ["-f", str(logs), *args], ctx)
    assert not logs.exists()  # nothing made, so enjoy finds no empty run folder
    return message


def raises(call: Callable[[], object], kind: type[BaseException] = ValueError) -> str:
    with pytest.raises(kind) as raised:
        call()
    message = str(raised.value)
    assert "\n" not in message, message
    return message


def predict(obs_change: Callable[[dict], dict], **kwargs) -> Callable[[], object]:
    def call() -> object:
        venv = tiny_venv()
        model = SACHA("AttnPolicy", venv, buffer_size=100, policy_kwargs=SMALL)
        return model.predict(obs_change(venv.reset()), **kwargs)
    return call


def sacha(**kwargs) -> Callable[[], object]:
    return lambda: SACHA("AttnPolicy", tiny_venv(), policy_kwargs=SMALL, **{"buffer_size": 100, **kwargs})


def pomapf(**kwargs) -> Callable[[], object]:
    return lambda: POMAPFEnv(np.zeros((4, 4), dtype=bool), **{"num_agents": 2, **kwargs})


def payload_refused(ctx: Ctx, message: str) -> str:
    assert not ctx.files["marker"].exists()  # the payload did not run
    return message


def write_progress(ctx: Ctx, policy: str, corrupt: bool) -> None:
    row = json.dumps({"row": {"map": MAP, "n_agents": 8}})
    lines = [json.dumps({"run": {"policy": policy}}), *(["{broken"] if corrupt else []), row]
    (ctx.tmp / "out.progress.jsonl").write_text("\n".join(lines) + "\n")


def resume_case(ctx: Ctx, *args: str, policy: str = "pibt", corrupt: bool = False) -> str:
    from sb3_sacha.cli.benchmark import main

    write_progress(ctx, policy, corrupt)
    message = cli(main, ["--quiet", "--policy", "greedy", "--maps", MAP, "--agents", "4", "--scen-files", "1",
                         "--out", str(ctx.tmp / "out.json"), *args], ctx)
    assert not (ctx.tmp / "out.json").exists()
    return message


# ------------------------------------------------------------------ the table
@dataclass(frozen=True)
class Case:
    id: str
    input: str
    command: str
    run: Callable[[Ctx], str]


CASES = [
    # benchmark: files and values, checked before the first episode
    Case("bench-map-missing", "a map that does not exist", "`benchmark --policy greedy --maps nowhere`",
         lambda c: greedy(c, "--maps", "nowhere", "--agents", "4")),
    Case("bench-too-many-agents", "more agents than a scenario holds", "`benchmark --maps random-32-32-10 --agents 65`",
         lambda c: greedy(c, "--maps", MAP, "--agents", "65", data=True)),
    Case("bench-too-few-files", "more scenario files than exist", "`benchmark --scen-files 999`",
         lambda c: bench(c, "--policy", "greedy", "--maps", MAP, "--agents", "4", "--scen-files", "999", data=True)),
    Case("bench-label", "a scenario label with no files", "`benchmark --scen-label even`",
         lambda c: greedy(c, "--maps", MAP, "--agents", "4", "--scen-label", "even", data=True)),
    Case("bench-last-map-broken", "a malformed map, last of the run", "`benchmark --maps random-32-32-10,broken`",
         lambda c: greedy(c, "--maps", f"{MAP},broken", "--agents", "1", "--out", str(c.tmp / "out.json"), data=True)),
    Case("bench-start-on-obstacle", "a start on an obstacle, last map", "`benchmark --maps random-32-32-10,blocked`",
         lambda c: greedy(c, "--maps", f"{MAP},blocked", "--agents", "1", "--out", str(c.tmp / "out.json"), data=True)),
    Case("bench-unreachable-goal", "a goal behind a wall, last map", "`benchmark --maps random-32-32-10,walled`",
         lambda c: greedy(c, "--maps", f"{MAP},walled", "--agents", "1", data=True)),
    Case("bench-scen-size", "a scenario for a map of another size", "`benchmark --maps small`",
         lambda c: greedy(c, "--maps", "small", "--agents", "1", data=True)),
    Case("bench-scen-line", "a scenario line with a missing field", "`benchmark --maps short`",
         lambda c: greedy(c, "--maps", "short", "--agents", "1", data=True)),
    Case("bench-agents-zero", "zero agents", "`benchmark --agents 0`", lambda c: greedy(c, "--maps", MAP, "--agents", "0")),
    Case("bench-agents-text", "agents not a number", "`benchmark --agents four`",
         lambda c: greedy(c, "--maps", MAP, "--agents", "four")),
    Case("bench-empty-maps", "an empty map list", "`benchmark --maps ,`", lambda c: greedy(c, "--maps", ",", "--agents", "4")),
    Case("bench-workers-zero", "zero workers", "`benchmark --workers 0`",
         lambda c: greedy(c, "--maps", MAP, "--agents", "4", "--workers", "0")),
    Case("bench-max-steps-negative", "a negative step limit", "`benchmark --max-steps -3`",
         lambda c: bench(c, "--policy", "greedy", "--maps", MAP, "--agents", "4", "--max-steps", "-3")),
    Case("bench-fov-even", "an even field of view", "`benchmark --fov-size 8`",
         lambda c: greedy(c, "--maps", MAP, "--agents", "4", "--fov-size", "8")),
    Case("bench-no-policy", "no --policy", "`benchmark --maps random-32-32-10`",
         lambda c: bench(c, "--maps", MAP, "--agents", "4")),
    Case("bench-unknown-policy", "an unknown policy name", "`benchmark --policy no-such-policy`",
         lambda c: bench_model(c, "no-such-policy")),
    Case("bench-policy-folder", "a folder as the policy", "`benchmark --policy DIR`", lambda c: bench_model(c, str(c.tmp))),
    Case("bench-policy-text", "a text file named .zip", "`benchmark --policy text.zip`",
         lambda c: bench_model(c, c.f("text.zip"))),
    Case("bench-policy-dqn", "a DQN model zip", "`benchmark --policy dqn.zip`", lambda c: bench_model(c, c.f("dqn.zip"))),
    Case("bench-policy-fov", "a model trained with another field of view", "`benchmark --policy fov7.zip`",
         lambda c: bench_model(c, c.f("fov7.zip"))),
    Case("bench-policy-norm", "a model trained with heuristic_norm global, another asked for",
         "`benchmark --policy global.zip --heuristic-norm relative`",
         lambda c: bench_model(c, c.f("global.zip"), "--heuristic-norm", "relative")),
    Case("bench-policy-payload", "a model whose data runs code when unpickled", "`benchmark --policy payload.zip`",
         lambda c: payload_refused(c, bench_model(c, c.f("payload.zip")))),
    Case("bench-shield", "an unknown shield", "`benchmark --shield cbs`",
         lambda c: greedy(c, "--maps", MAP, "--agents", "4", "--shield", "cbs")),
    Case("bench-seed-negative", "a negative seed", "`benchmark --seed -1`",
         lambda c: greedy(c, "--maps", MAP, "--agents", "4", "--seed", "-1")),
    # benchmark: outputs, checked before the first episode
    Case("bench-out-proc", "--out on a file system that takes no files", "`benchmark --out /proc/x.json`",
         lambda c: greedy(c, "--maps", MAP, "--agents", "4", "--out", "/proc/x.json")),
    Case("bench-out-under-file", "--out below a file", "`benchmark --out a-file/x.json`",
         lambda c: greedy(c, "--maps", MAP, "--agents", "4", "--out", c.f("file") + "/x.json")),
    Case("bench-out-folder", "--out is a folder", "`benchmark --out DIR`",
         lambda c: greedy(c, "--maps", MAP, "--agents", "4", "--out", str(c.tmp))),
    Case("bench-markdown-proc", "--markdown that cannot be written", "`benchmark --markdown /proc/x.md`",
         lambda c: greedy(c, "--maps", MAP, "--agents", "4", "--markdown", "/proc/x.md")),
    Case("bench-figure-under-file", "--figure below a file", "`benchmark --figure a-file/f.png`",
         lambda c: greedy(c, "--maps", MAP, "--agents", "4", "--figure", c.f("file") + "/f.png")),
    Case("bench-save-paths-file", "--save-paths is a file", "`benchmark --save-paths a-file`",
         lambda c: greedy(c, "--maps", MAP, "--agents", "4", "--save-paths", c.f("file"))),
    Case("bench-resume-no-out", "--resume without --out", "`benchmark --resume`",
         lambda c: greedy(c, "--maps", MAP, "--agents", "4", "--resume")),
    Case("bench-progress-no-resume", "a progress file of an interrupted run, no --resume", "`benchmark --out out.json`",
         lambda c: resume_case(c)),
    Case("bench-resume-other-run", "--resume onto another run's progress file", "`benchmark --out out.json --resume`",
         lambda c: resume_case(c, "--resume")),
    Case("bench-resume-corrupt", "a progress file with a corrupt line", "`benchmark --out out.json --resume`",
         lambda c: resume_case(c, "--resume", policy="greedy", corrupt=True)),
    Case("bench-from-json-missing", "--from-json of a missing file", "`benchmark --from-json nothing.json`",
         lambda c: bench(c, "--from-json", str(c.tmp / "nothing.json"))),
    Case("bench-from-json-other", "--from-json of a JSON that is no results file", "`benchmark --from-json x.json`",
         lambda c: (c.tmp.joinpath("x.json").write_text("[1]"), bench(c, "--from-json", str(c.tmp / "x.json")))[1]),
    Case("bench-from-json-resume", "--from-json with --resume", "`benchmark --from-json x.json --resume`",
         lambda c: bench(c, "--from-json", str(c.tmp / "x.json"), "--resume")),
    # render
    Case("render-fps-zero", "zero frames per second", "`render --fps 0`",
         lambda c: render(c, "--agents", "4", "--out", str(c.tmp / "e.gif"), "--fps", "0")),
    Case("render-fps-nan", "NaN frames per second", "`render --fps nan`",
         lambda c: render(c, "--agents", "4", "--out", str(c.tmp / "e.gif"), "--fps", "nan")),
    Case("render-format", "an unknown picture format", "`render --out e.bmp`",
         lambda c: render(c, "--agents", "4", "--out", str(c.tmp / "e.bmp"))),
    Case("render-out-proc", "a picture that cannot be written", "`render --out /proc/e.gif`",
         lambda c: render(c, "--agents", "4", "--out", "/proc/e.gif")),
    Case("render-agents-zero", "zero agents", "`render --agents 0`",
         lambda c: render(c, "--agents", "0", "--out", str(c.tmp / "e.gif"))),
    Case("render-crowded", "more agents than the map's free cells", "`render --map random-32-32-10 --agents 5000`",
         lambda c: render(c, "--agents", "5000", "--out", str(c.tmp / "e.gif"))),
    Case("render-seed-negative", "a negative seed", "`render --seed -1`",
         lambda c: render(c, "--agents", "4", "--seed", "-1", "--out", str(c.tmp / "e.gif"))),
    Case("render-fov-range", "a field of view of an agent that does not exist", "`render --agents 4 --fov 9`",
         lambda c: render(c, "--agents", "4", "--fov", "9", "--out", str(c.tmp / "e.gif"))),
    Case("render-cell-size", "a zero cell size", "`render --cell-size 0`",
         lambda c: render(c, "--agents", "4", "--cell-size", "0", "--out", str(c.tmp / "e.gif"))),
    Case("render-cell-size-huge", "a picture too large to draw", "`render --map random-32-32-10 --cell-size 100000`",
         lambda c: render(c, "--agents", "4", "--cell-size", "100000", "--out", str(c.tmp / "e.gif"))),
    Case("render-no-agents", "no --agents and no --scen", "`render --map random-32-32-10`",
         lambda c: render(c, "--out", str(c.tmp / "e.gif"))),
    Case("render-scen-agents", "more agents than the scenario holds", "`render --scen random-32-32-10-dev-1 --agents 65`",
         lambda c: render(c, "--scen", f"{MAP}-dev-1", "--agents", "65", "--out", str(c.tmp / "e.gif"))),
    Case("render-policy-dqn", "a DQN model zip", "`render --policy dqn.zip`",
         lambda c: render(c, "--agents", "4", "--policy", c.f("dqn.zip"), "--out", str(c.tmp / "e.gif"))),
    # demo
    Case("demo-model", "an unknown model", "`demo --model nonexistent`",
         lambda c: demo(c, "--model", "nonexistent", "--out", str(c.tmp / "e.gif"))),
    Case("demo-agents", "more agents than the scenarios hold", "`demo --agents 65`",
         lambda c: demo(c, "--agents", "65", "--out", str(c.tmp / "e.gif"))),
    Case("demo-scen-files", "zero scenario files", "`demo --scen-files 0`",
         lambda c: demo(c, "--scen-files", "0", "--out", str(c.tmp / "e.gif"))),
    Case("demo-scen-files-many", "more scenario files than the map has", "`demo --scen-files 26`",
         lambda c: demo(c, "--scen-files", "26", "--out", str(c.tmp / "e.gif"))),
    Case("demo-cell-size-huge", "a picture too large to draw, before any episode", "`demo --cell-size 100000`",
         lambda c: demo(c, "--cell-size", "100000", "--out", str(c.tmp / "e.gif"))),
    Case("demo-seed-negative", "a negative seed", "`demo --seed -1`",
         lambda c: demo(c, "--seed", "-1", "--out", str(c.tmp / "e.gif"))),
    Case("demo-out-proc", "a picture that cannot be written", "`demo --out /proc/e.gif`",
         lambda c: demo(c, "--out", "/proc/e.gif")),
    Case("demo-save-under-file", "--save below a file, before training", "`demo --train --save a-file/m.zip`",
         lambda c: demo(c, "--train", "--timesteps", "100000", "--save", c.f("file") + "/m.zip")),
    Case("demo-curve-proc", "a learning curve that cannot be written", "`demo --train --curve /proc/c.png`",
         lambda c: demo(c, "--train", "--curve", "/proc/c.png", "--out", str(c.tmp / "e.png"))),
    Case("demo-crowded", "more agents than a map's free cells, before training", "`demo --train --size 2 --agents 10`",
         lambda c: demo(c, "--train", "--size", "2", "--agents", "10", "--out", str(c.tmp / "e.png"),
                        "--curve", str(c.tmp / "c.png"))),
    Case("demo-minutes", "a zero time budget", "`demo --train --minutes 0`", lambda c: demo(c, "--train", "--minutes", "0")),
    Case("demo-density", "an obstacle density above 1", "`demo --train --density 1.5`",
         lambda c: demo(c, "--train", "--density", "1.5")),
    # train (rl-zoo)
    Case("train-n-negative", "a negative budget", "`train -n -5`", lambda c: train(c, "-n", "-5")),
    Case("train-params-name", "a hyperparameter value that is no literal", "`train -params gamma:abc`",
         lambda c: train(c, "-params", "gamma:abc")),
    Case("train-params-colon", "a hyperparameter without a value", "`train -params gamma`",
         lambda c: train(c, "-params", "gamma")),
    Case("train-env-kwargs", "an environment keyword value that is no literal", "`train --env-kwargs num_agents:four`",
         lambda c: train(c, "--env-kwargs", "num_agents:four")),
    Case("train-gamma", "a discount above 1", "`train -params gamma:1.5`", lambda c: train(c, "-params", "gamma:1.5")),
    Case("train-tau", "a negative Polyak rate", "`train -params tau:-1`", lambda c: train(c, "-params", "tau:-1")),
    Case("train-batch", "a zero batch size", "`train -params batch_size:0`", lambda c: train(c, "-params", "batch_size:0")),
    Case("train-i-missing", "continuing from a missing zip", "`train -i nonexist.zip`",
         lambda c: train(c, "-i", str(c.tmp / "nonexist.zip"))),
    Case("train-i-text", "continuing from a text file named .zip", "`train -i text.zip`",
         lambda c: train(c, "-i", c.f("text.zip"))),
    Case("train-i-no-suffix", "continuing from a path without .zip", "`train -i model`",
         lambda c: train(c, "-i", c.f("model.zip")[: -len(".zip")])),
    Case("train-i-dqn", "continuing from a DQN zip", "`train -i dqn.zip`", lambda c: train(c, "-i", c.f("dqn.zip"))),
    Case("train-i-payload", "continuing from a zip whose data runs code", "`train -i payload.zip`",
         lambda c: payload_refused(c, train(c, "-i", c.f("payload.zip")))),
    Case("enjoy-no-run", "enjoy on a folder without runs", "`enjoy -f DIR/nologs`",
         lambda c: cli(__import__("sb3_sacha.cli.enjoy", fromlist=["main"]).main, ["-f", str(c.tmp / "nologs")], c)),
    Case("enjoy-no-model", "enjoy on a run folder without a model", "`enjoy -f DIR/logs` (an empty `sacha/POMAPF-v0_1`)",
         lambda c: (c.tmp.joinpath("logs", "sacha", "POMAPF-v0_1").mkdir(parents=True),
                    cli(__import__("sb3_sacha.cli.enjoy", fromlist=["main"]).main, ["-f", str(c.tmp / "logs")], c))[1]),
    # the Python API: SACHA and POMAPFEnv arguments
    Case("api-env-not-mapf", "an environment that is no MAPF one", "`SACHA('AttnPolicy', gym.make('CartPole-v1').unwrapped)`",
         lambda c: raises(lambda: SACHA("AttnPolicy", gym.make("CartPole-v1").unwrapped))),
    Case("api-learn-negative", "a negative training budget", "`model.learn(-5)`",
         lambda c: raises(lambda: sacha()().learn(-5))),
    Case("api-learn-text", "a training budget that is no number", "`model.learn('1e5')`",
         lambda c: raises(lambda: sacha()().learn("1e5"))),
    Case("api-gamma", "a discount above 1", "`SACHA(..., gamma=1.5)`", lambda c: raises(sacha(gamma=1.5))),
    Case("api-tau", "a negative Polyak rate", "`SACHA(..., tau=-1)`", lambda c: raises(sacha(tau=-1))),
    Case("api-ent-coef", "a negative temperature", "`SACHA(..., ent_coef=-1)`", lambda c: raises(sacha(ent_coef=-1))),
    Case("api-ent-coef-text", "a temperature that is no number", "`SACHA(..., ent_coef='auto_x')`",
         lambda c: raises(sacha(ent_coef="auto_x"))),
    Case("api-buffer-huge", "a buffer beyond any memory", "`SACHA(..., buffer_size=10**12)`",
         lambda c: raises(sacha(buffer_size=10**12), MemoryError)),
    Case("api-batch", "a zero batch", "`SACHA(..., batch_size=0)`", lambda c: raises(sacha(batch_size=0))),
    Case("api-buffer", "a zero buffer", "`SACHA(..., buffer_size=0)`", lambda c: raises(sacha(buffer_size=0))),
    Case("api-lr-nan", "a NaN learning rate", "`SACHA(..., learning_rate=nan)`",
         lambda c: raises(sacha(learning_rate=math.nan))),
    Case("api-train-freq", "a zero training frequency", "`SACHA(..., train_freq=0)`", lambda c: raises(sacha(train_freq=0))),
    Case("api-n-steps", "zero-step returns", "`SACHA(..., n_steps=0)`", lambda c: raises(sacha(n_steps=0))),
    Case("api-rewards-nan", "a NaN reward", "`POMAPFEnv(..., rewards={'goal': nan})`",
         lambda c: raises(pomapf(rewards={"goal": math.nan}))),
    Case("api-num-agents-float", "a fractional number of agents", "`POMAPFEnv(..., num_agents=2.7)`",
         lambda c: raises(pomapf(num_agents=2.7))),
    Case("api-fov-float", "a float field of view", "`POMAPFEnv(..., fov_size=9.0)`", lambda c: raises(pomapf(fov_size=9.0))),
    Case("api-map-size-float", "a fractional map side", "`make_pomapf('POMAPF-v0', map_size=8.5)`",
         lambda c: raises(lambda: make_pomapf("POMAPF-v0", num_agents=2, map_size=8.5))),
    Case("api-env-gamma-nan", "a NaN shaping discount", "`POMAPFEnv(..., gamma=nan)`",
         lambda c: raises(pomapf(gamma=math.nan))),
    Case("api-instance-sampler", "an instance sampler that is no callable", "`POMAPFEnv(..., instance_sampler=4)`",
         lambda c: raises(pomapf(instance_sampler=4))),
    Case("api-planted-pairs", "a negative number of planted pairs", "`PlantedSwaps(pairs=-1)`",
         lambda c: raises(lambda: PlantedSwaps(pairs=-1))),
    Case("api-env-settings", "an even field of view in the evaluation settings", "`EnvSettings(fov_size=8)`",
         lambda c: raises(lambda: EnvSettings(fov_size=8))),
    Case("api-same-env-twice", "one environment object given twice", "`AgentVecEnv([lambda: env, lambda: env])`",
         lambda c: raises(lambda: (env := make_pomapf("POMAPF-v0", num_agents=2, map_size=5)) and
                          AgentVecEnv([lambda: env, lambda: env]))),
    Case("api-duplicate-settings", "one setting twice", "`run_settings([s, s], ...)`",
         lambda c: raises(lambda: run_settings([Setting(MAP, Path("m"), 4, (), 8, 0), Setting(MAP, Path("m"), 4, (), 8, 1)],
                                               None, EnvSettings(), 0, True, False))),
    Case("api-render-cell-size", "a picture too large to draw", "`render_episode(..., cell_size=10**5)`",
         lambda c: raises(lambda: __import__("sb3_sacha.evaluation", fromlist=["x"]).render_episode(
             "greedy", POMAPFEnv(np.zeros((4, 4), dtype=bool), num_agents=2), c.tmp / "e.gif", cell_size=10**5))),
    Case("api-render-fps", "zero frames per second", "`render_episode(..., fps=0)`",
         lambda c: raises(lambda: __import__("sb3_sacha.evaluation", fromlist=["x"]).render_episode(
             "greedy", POMAPFEnv(np.zeros((4, 4), dtype=bool), num_agents=2), c.tmp / "e.gif", fps=0))),
    # the Python API: predict
    Case("api-predict-k", "an observation with K=2 slots for a K=3 model", "`model.predict(obs with fov[:, :2])`",
         lambda c: raises(predict(lambda o: {**o, "fov": o["fov"][:, :2], "neighbor_rows": o["neighbor_rows"][:, :2]}))),
    Case("api-predict-nan", "a NaN field of view", "`model.predict(obs with fov NaN)`",
         lambda c: raises(predict(lambda o: {**o, "fov": np.full_like(o["fov"], np.nan)}))),
    Case("api-predict-fov7", "a 7 x 7 field of view for a 9 x 9 model", "`model.predict(obs with fov[..., 1:-1, 1:-1])`",
         lambda c: raises(predict(lambda o: {**o, "fov": o["fov"][..., 1:-1, 1:-1]}))),
    Case("api-predict-key", "an observation without its neighbour rows", "`model.predict(obs without 'instance_start')`",
         lambda c: raises(predict(lambda o: {k: v for k, v in o.items() if k != "instance_start"}))),
    Case("api-predict-unbatched", "one agent's observation, no row axis", "`model.predict(obs of row 0)`",
         lambda c: raises(predict(lambda o: {k: v[0] for k, v in o.items()}))),
    Case("api-predict-empty", "an observation of no rows", "`model.predict(obs of rows [:0])`",
         lambda c: raises(predict(lambda o: {k: v[:0] for k, v in o.items()}))),
    Case("api-predict-list", "an observation that is no dict", "`model.predict([obs])`",
         lambda c: raises(predict(lambda o: [o]))),
    Case("api-predict-state", "a memory of the wrong shape", "`model.predict(obs, state=np.zeros((6, 7)))`",
         lambda c: raises(predict(lambda o: o, state=np.zeros((6, 7))))),
    Case("api-predict-start", "episode_start of the wrong length", "`model.predict(obs, state, episode_start=[True])`",
         lambda c: raises(predict(lambda o: o, state=np.zeros((6, 51)), episode_start=np.ones(1, dtype=bool)))),
    Case("api-predict-rows", "neighbour rows outside the batch", "`model.predict(obs with every neighbor_rows 12)`",
         lambda c: raises(predict(lambda o: {**o, "neighbor_rows": np.full_like(o["neighbor_rows"], 12)}))),
    # the Python API: loading
    Case("api-load-missing", "a missing model file", "`SACHA.load('nonexist.zip')`",
         lambda c: raises(lambda: SACHA.load(c.tmp / "nonexist.zip"), FileNotFoundError)),
    Case("api-load-missing-stem", "a missing model without .zip", "`SACHA.load('nonexist')`",
         lambda c: raises(lambda: SACHA.load(c.tmp / "nonexist"), FileNotFoundError)),
    Case("api-load-folder", "a folder", "`SACHA.load(DIR)`", lambda c: raises(lambda: SACHA.load(c.tmp))),
    Case("api-load-text", "a text file named .zip", "`SACHA.load('text.zip')`",
         lambda c: raises(lambda: SACHA.load(c.f("text.zip")))),
    Case("api-load-nodata", "a zip without 'data'", "`SACHA.load('nodata.zip')`",
         lambda c: raises(lambda: SACHA.load(c.f("nodata.zip")))),
    Case("api-load-dqn", "a DQN model zip", "`SACHA.load('dqn.zip')`", lambda c: raises(lambda: SACHA.load(c.f("dqn.zip")))),
    Case("api-load-payload", "a zip whose data runs code when unpickled", "`SACHA.load('payload.zip')`",
         lambda c: payload_refused(c, raises(lambda: SACHA.load(c.f("payload.zip"))))),
    Case("api-load-norm", "an environment with another heuristic normalisation", "`SACHA.load('global.zip', env=venv)`",
         lambda c: raises(lambda: SACHA.load(c.f("global.zip"), env=tiny_venv()))),
    Case("api-load-fov", "an environment with another field of view", "`SACHA.load('fov7.zip', env=venv)`",
         lambda c: raises(lambda: SACHA.load(c.f("fov7.zip"), env=tiny_venv()))),
]


def normalise(message: str, ctx: Ctx) -> str:
    message = message.replace(str(ctx.tmp), "DIR").replace(str(ctx.files["root"]), "DATA")
    message = message.replace(str(SHIPPED_SCEN_DIR), "SHIPPED").replace(str(SHIPPED_MAPS_DIR), "SHIPPED")
    message = message.replace(str(PACKAGE), "PACKAGE")
    message = re.sub(r" at 0x[0-9a-f]+", "", message)
    return message.replace("|", "\\|")


def table_rows() -> dict[str, str]:
    rows = {}
    for line in TABLE.read_text().splitlines():
        match = ROW.match(line)
        if match:
            rows[match["id"]] = match["message"]
    return rows


def test_the_table_lists_every_case_once_and_has_at_least_60_rows() -> None:
    ids = [case.id for case in CASES]
    assert len(ids) == len(set(ids)) >= 60
    assert set(table_rows()) == set(ids)


@pytest.mark.parametrize("case", CASES, ids=lambda case: case.id)
def test_bad_input_gets_its_one_line_message(case: Case, tmp_path: Path, files, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    for variable in (MAPS_PATH_ENV, SCEN_PATH_ENV):  # the messages name the folders searched: the shipped ones only
        monkeypatch.delenv(variable, raising=False)
    ctx = Ctx(tmp_path, files, capsys)
    message = normalise(case.run(ctx), ctx)
    record = os.environ.get("SB3_SACHA_RECORD_BAD_INPUTS")
    if record:  # pragma: no cover - how the table's messages were written: one JSON line per case
        with open(record, "a") as handle:
            handle.write(json.dumps([case.id, case.input, case.command, message]) + "\n")
        return
    assert message == table_rows().get(case.id), message
