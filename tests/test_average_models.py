"""benchmarks/average_models.py: a model soup is the weighted mean of two policies' weights, and nothing else."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch as th
from hypothesis import given, settings
from hypothesis import strategies as st

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))
from average_models import average_state  # noqa: E402

from sb3_sacha import SACHA, AgentVecEnv  # noqa: E402
from sb3_sacha.envs import make_pomapf  # noqa: E402

SMALL = {"features_dim": 16, "channels": 4, "num_heads": 2}


def small_model(seed: int) -> SACHA:
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=2, map_size=6, density=0.1, max_episode_steps=8)])
    return SACHA("AttnPolicy", venv, buffer_size=100, seed=seed, policy_kwargs={"features_extractor_kwargs": SMALL})


@settings(max_examples=25, deadline=None)
@given(weight=st.floats(0.0, 1.0))
def test_every_float_tensor_is_the_weighted_mean_and_counters_are_the_first(weight: float) -> None:
    first = {"w": th.tensor([1.0, -2.0]), "steps": th.tensor(3)}
    second = {"w": th.tensor([3.0, 2.0]), "steps": th.tensor(7)}
    averaged = average_state(first, second, weight)
    assert th.allclose(averaged["w"], (1 - weight) * first["w"] + weight * second["w"])
    assert int(averaged["steps"]) == 3


def test_mismatched_policies_and_weights_are_refused() -> None:
    one = {"w": th.zeros(2)}
    with pytest.raises(ValueError, match="differ in their parameters"):
        average_state(one, {"v": th.zeros(2)}, 0.5)
    with pytest.raises(ValueError, match="parameter 'w': shapes"):
        average_state(one, {"w": th.zeros(3)}, 0.5)
    with pytest.raises(ValueError, match=r"weight must lie in \[0, 1\]"):
        average_state(one, one, 1.5)


def test_the_script_saves_a_loadable_model_between_the_two(tmp_path: Path) -> None:
    first, second = small_model(0), small_model(1)
    first.save(tmp_path / "first.zip")
    second.save(tmp_path / "second.zip")
    out = tmp_path / "soup.zip"
    command = [sys.executable, str(BENCHMARKS / "average_models.py"), "--first", str(tmp_path / "first.zip"),
               "--second", str(tmp_path / "second.zip"), "--weight", "0.25", "--out", str(out)]
    subprocess.run(command, check=True, capture_output=True)
    soup = SACHA.load(out, device="cpu")
    for key, tensor in soup.policy.state_dict().items():
        if tensor.is_floating_point():
            expected = 0.75 * first.policy.state_dict()[key] + 0.25 * second.policy.state_dict()[key]
            assert th.allclose(tensor, expected, atol=1e-6), key
