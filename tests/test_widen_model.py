"""benchmarks/widen_model.py: a widened model computes what the model did, and its new channels can learn."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th
from hypothesis import given, settings
from hypothesis import strategies as st

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))
from widen_model import widen_model, widen_state  # noqa: E402

from sb3_sacha import SACHA, AgentVecEnv  # noqa: E402
from sb3_sacha.common.layers import SlotEncoder  # noqa: E402
from sb3_sacha.common.type_aliases import to_observation  # noqa: E402
from sb3_sacha.envs import make_pomapf  # noqa: E402

SMALL = {"features_dim": 16, "channels": 4, "num_heads": 2}


def small_venv() -> AgentVecEnv:
    return AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=5, map_size=8, density=0.15, max_episode_steps=16)])


def small_model(policy: str = "AttnPolicy") -> SACHA:
    return SACHA(policy, small_venv(), buffer_size=100, seed=3, policy_kwargs={"features_extractor_kwargs": SMALL})


def rollout_logits(model: SACHA, steps: int = 6) -> list[th.Tensor]:
    """The actor's logits along a rollout of its own argmax actions, the hidden state carried."""
    venv = small_venv()
    venv.seed(11)
    obs, hidden, logits = venv.reset(), None, []
    for _ in range(steps):
        step_logits, hidden = model.policy.action_logits(obs, hidden)  # no gradient
        logits.append(step_logits)
        obs, *_ = venv.step(step_logits.argmax(-1).numpy())
    return logits


@settings(max_examples=20, deadline=None)
@given(channels=st.integers(1, 6), extra=st.integers(1, 5), blocks=st.integers(0, 1), seed=st.integers(0, 2**16))
def test_a_widened_encoder_gives_the_same_features(channels: int, extra: int, blocks: int, seed: int) -> None:
    th.manual_seed(seed)
    narrow = th.nn.ModuleDict({"encoder": SlotEncoder(5, channels, blocks, 8)})
    wide = th.nn.ModuleDict({"encoder": SlotEncoder(5, channels + extra, blocks, 8)})
    wide.load_state_dict(widen_state(narrow.state_dict(), wide.state_dict()))
    fov = th.rand(3, 2, 3, 5, 5)
    assert th.allclose(narrow["encoder"](fov), wide["encoder"](fov), atol=1e-6)


@pytest.mark.parametrize("policy", ["AttnPolicy", "AttnCommPolicy"])
def test_a_widened_model_acts_as_the_model_did(policy: str) -> None:
    model = small_model(policy)
    before = rollout_logits(model)
    wide = widen_model(copy.deepcopy(model), 9)
    assert wide.policy.actor.extractor.encoder.cnn[0].out_channels == 9
    assert wide.critic is wide.policy.critic and wide.policy.critic.encoder.cnn[0].out_channels == 9
    for narrow_logits, wide_logits in zip(before, rollout_logits(wide)):
        assert th.allclose(narrow_logits, wide_logits, atol=1e-5)


def test_the_new_channels_learn() -> None:
    """The weights from the new channels start at zero and move with the first gradient step."""
    wide = widen_model(small_model(), 9)
    linear = wide.policy.actor.extractor.encoder.linear[0]
    reduced = linear.in_features // 9
    new_columns = slice(4 * reduced, None)
    assert float(linear.weight.detach()[:, new_columns].abs().max()) == 0.0
    logits, _ = wide.actor(to_observation(small_venv().reset(), wide.device), None)
    loss = th.nn.functional.cross_entropy(logits, th.zeros(logits.shape[0], dtype=th.long))
    wide.policy.actor.optimizer.zero_grad()
    loss.backward()
    wide.policy.actor.optimizer.step()
    assert float(linear.weight.detach()[:, new_columns].abs().max()) > 0.0


def test_narrowing_and_other_shapes_are_refused() -> None:
    with pytest.raises(ValueError, match="channels must be at least the model's 4, got 2"):
        widen_model(small_model(), 2)
    with pytest.raises(ValueError, match="cannot widen"):
        widen_state({"head.weight": th.zeros(2, 3)}, {"head.weight": th.zeros(2, 4)})
    with pytest.raises(ValueError, match="cannot widen"):
        widen_state({"encoder.w": th.zeros(4, 3)}, {"encoder.w": th.zeros(2, 3)})
    with pytest.raises(ValueError, match="differ in their parameters"):
        widen_state({"a": th.zeros(1)}, {"b": th.zeros(1)})


def test_the_script_saves_a_loadable_wider_model(tmp_path: Path) -> None:
    model = small_model()
    model.save(tmp_path / "narrow.zip")
    out = tmp_path / "wide.zip"
    command = [sys.executable, str(BENCHMARKS / "widen_model.py"), "--model", str(tmp_path / "narrow.zip"),
               "--channels", "6", "--out", str(out)]
    subprocess.run(command, check=True, capture_output=True)
    wide = SACHA.load(out, device="cpu")
    assert wide.policy.features_extractor_kwargs["channels"] == 6
    for narrow_logits, wide_logits in zip(rollout_logits(model), rollout_logits(wide)):
        np.testing.assert_allclose(narrow_logits.numpy(), wide_logits.numpy(), atol=1e-5)


def test_the_script_refuses_a_narrower_width_before_writing(tmp_path: Path) -> None:
    small_model().save(tmp_path / "narrow.zip")
    out = tmp_path / "wide.zip"
    command = [sys.executable, str(BENCHMARKS / "widen_model.py"), "--model", str(tmp_path / "narrow.zip"),
               "--channels", "2", "--out", str(out)]
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode == 2
    assert "--channels 2: channels must be at least the model's 4, got 2" in result.stderr
    assert "Traceback" not in result.stderr and not out.exists()
