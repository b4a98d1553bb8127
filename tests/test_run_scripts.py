"""The long-run shell scripts of benchmarks/runs: they parse, their settings are the library's, bad input stops them."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from sb3_sacha.sacha.policies import CRITIC_SCOPES
from sb3_sacha.sacha.sacha import ACTOR_LOSSES

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "benchmarks" / "runs"
SCRIPTS = sorted(RUNS.rglob("*.sh"))
ABLATIONS = ("base", "expected", "independent_critic", "no_hurl")


def bash(script: str, *args: str) -> subprocess.CompletedProcess[str]:
    """``script`` run by bash in the repository root (where the scripts expect to run)."""
    return subprocess.run(["bash", "-c", script, "bash", *args], cwd=ROOT, capture_output=True, text=True, timeout=60)


def ablation_flags(name: str) -> subprocess.CompletedProcess[str]:
    """The flags that benchmarks/runs/ablations/settings.sh sets for the ablation ``name``, one per line."""
    return bash('source benchmarks/runs/ablations/settings.sh "$1" && printf "%s\\n" "${flags[@]}"', name)


def test_there_are_run_scripts() -> None:
    assert len(SCRIPTS) >= 4, SCRIPTS


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda path: str(path.relative_to(RUNS)))
def test_every_run_script_parses(script: Path) -> None:
    result = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr


def test_each_ablation_changes_one_setting_the_training_script_accepts() -> None:
    flags = {name: ablation_flags(name).stdout.split() for name in ABLATIONS}
    assert flags["base"] == []
    assert flags["expected"][0] == "--actor-loss" and flags["expected"][1] in ACTOR_LOSSES
    assert flags["independent_critic"][0] == "--critic-scope" and flags["independent_critic"][1] in CRITIC_SCOPES
    assert flags["no_hurl"] == ["--hurl-lambda", "1.0"]
    changed = [name for name, values in flags.items() if values]
    assert all(len(flags[name]) == 2 for name in changed), flags


def test_an_unknown_ablation_is_refused_by_name() -> None:
    result = ablation_flags("no_such_arm")
    assert result.returncode == 2
    assert "no_such_arm" in result.stderr


@pytest.mark.parametrize("args", [("no_such_arm",), ("base", "1", "one"), ("base", "1", "-1")])
def test_the_anchored_ablation_runner_refuses_bad_input_before_any_work(args: tuple[str, ...]) -> None:
    before = set((RUNS / "ablations_anchored").iterdir())
    result = bash('bash benchmarks/runs/ablations_anchored/run.sh "$@"', *args)
    assert result.returncode == 2, result.stdout + result.stderr
    assert args[-1] in result.stderr
    assert set((RUNS / "ablations_anchored").iterdir()) == before
