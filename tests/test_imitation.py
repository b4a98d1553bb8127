"""Planner warm start (SACHA.pretrain): DAgger's mixing, labels, schedule, resumption, and that it learns the expert."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.baselines import GreedyPolicy
from sb3_sacha.envs import make_pomapf
from sb3_sacha.sacha.imitation import DAggerSettings, cloning_loss, make_expert

SMALL = {"features_extractor_kwargs": {"features_dim": 32, "channels": 8, "num_heads": 2}}


def venv(instances: int = 2, agents: int = 3, size: int = 6, density: float = 0.1, seed: int = 0) -> AgentVecEnv:
    env = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=agents, map_size=size, density=density,
                                           max_episode_steps=16) for _ in range(instances)])
    env.seed(seed)
    return env


def model(policy: str = "AttnPolicy", **kwargs) -> SACHA:
    return SACHA(policy, venv(), seed=0, policy_kwargs={**SMALL, **kwargs.pop("policy_kwargs", {})}, **kwargs)


class Recorder:
    """An expert that labels every row with a fixed action and counts its calls."""

    def __init__(self, action: int) -> None:
        self.action, self.calls = action, 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        return np.full(observation["fov"].shape[0], self.action), state


class Actions(BaseCallback):
    """Record the executed actions and the stored labels of every vector step."""

    def __init__(self) -> None:
        super().__init__()
        self.executed: list[np.ndarray] = []

    def _on_step(self) -> bool:
        self.executed.append(np.asarray(self.locals["actions"]).copy())
        return True


def test_settings_are_validated() -> None:
    for bad in ({"beta_start": 1.5}, {"beta_end": -0.1}, {"batch_size": 0}, {"gradient_steps": 1.5},
                {"buffer_size": 0}, {"learning_rate": 0.0}, {"learning_rate": float("nan")}, {"learner_actions": "x"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            DAggerSettings(**bad)
    with pytest.raises(ValueError, match="expert"):
        make_expert("astar", venv(), 0)
    with pytest.raises(TypeError, match="predict"):
        make_expert(object(), venv(), 0)
    assert make_expert("pibt_swap", venv(), 0).swap and not make_expert("pibt", venv(), 0).swap
    with pytest.raises(ValueError, match="total_timesteps"):
        model().pretrain(0)


def test_beta_anneals_linearly_and_stays_at_its_end() -> None:
    settings = DAggerSettings(beta_start=1.0, beta_end=0.2)
    assert settings.beta(0.0) == 1.0 and settings.beta(0.5) == pytest.approx(0.6)
    assert settings.beta(1.0) == pytest.approx(0.2) and settings.beta(3.0) == pytest.approx(0.2)


@pytest.mark.parametrize("beta", [1.0, 0.0])
def test_rows_execute_the_expert_with_probability_beta_and_labels_are_always_the_experts(beta: float) -> None:
    sacha, expert, recorder = model(), Recorder(4), Actions()
    sacha.pretrain(60, expert=expert, settings=DAggerSettings(beta_start=beta, beta_end=beta, batch_size=6),
                   callback=recorder)
    executed = np.concatenate(recorder.executed)
    assert expert.calls == len(recorder.executed) == 10
    if beta == 1.0:
        assert (executed == 4).all()
    else:
        assert (executed != 4).any()  # the learner's own (sampled) actions
    buffer = recorder.locals["self"].buffer
    assert (buffer.actions[: buffer.pos] == 4).all()  # stored labels are the expert's in both cases


def test_the_clone_learns_its_expert_and_the_counter_resumes(tmp_path) -> None:
    th.manual_seed(0)
    # one memory per agent: the layout the figures below were measured with (per-slot memories clone slower this early)
    own_slot = {"features_extractor_kwargs": {**SMALL["features_extractor_kwargs"], "slot_memory": "own_slot"}}
    sacha = SACHA("AttnPolicy", venv(instances=4, agents=2, size=6, density=0.1), seed=0, policy_kwargs=own_slot)
    test_env = venv(instances=16, agents=2, size=6, density=0.1, seed=123)
    obs = test_env.reset()
    labels = GreedyPolicy(test_env).actions()  # deterministic labels: ties by action order

    def agreement() -> float:
        actions, _ = sacha.policy.predict(obs, None, None, deterministic=True)
        return float((actions == labels).mean())

    before = agreement()
    settings = DAggerSettings(batch_size=64, gradient_steps=4, learning_rate=3e-3)
    sacha.pretrain(1_500, expert="greedy", settings=settings, schedule_timesteps=3_000)
    assert sacha.pretrain_timesteps >= 1_500 and sacha.pretrain_total == 3_000
    assert agreement() > max(before + 0.25, 0.5)  # measured: 0.16 -> 0.66
    # a checkpoint keeps the counter and the schedule; a second call continues them
    sacha.save(tmp_path / "clone.zip")
    loaded = SACHA.load(tmp_path / "clone.zip", env=venv(instances=4, agents=2, size=6, density=0.0))
    assert (loaded.pretrain_timesteps, loaded.pretrain_total) == (sacha.pretrain_timesteps, 3_000)
    assert loaded.pretrain_settings["expert"] == "greedy" and loaded.pretrain_settings["batch_size"] == 64
    betas = []

    class Beta(BaseCallback):
        def _on_step(self) -> bool:
            betas.append(self.locals["beta"])
            return True

    loaded.pretrain(40, settings=settings, callback=Beta())
    assert betas[0] == pytest.approx(1.0 - 0.8 * sacha.pretrain_timesteps / 3_000, abs=1e-6)


def test_a_callback_returning_false_stops_and_the_target_actor_follows_the_clone() -> None:
    sacha = model(policy_kwargs={"target_actor": True})

    class StopAtThree(BaseCallback):
        def _on_step(self) -> bool:
            assert self.model.pretrain_settings["expert"] == "pibt"  # recorded for checkpoints taken during the run
            return self.n_calls < 3

    sacha.pretrain(10_000, callback=StopAtThree(), settings=DAggerSettings(batch_size=6))
    assert sacha.pretrain_timesteps == 3 * sacha.n_envs
    for online, target in zip(sacha.actor.parameters(), sacha.actor_target.parameters()):
        assert th.equal(online, target)


def test_communication_policy_clones_too_and_learn_starts_afresh() -> None:
    sacha = model("AttnCommPolicy", learning_starts=10, batch_size=12, buffer_size=500)
    sacha.pretrain(60, settings=DAggerSettings(batch_size=12))
    assert sacha._last_obs is None
    sacha.learn(60)
    assert sacha.num_timesteps >= 60 and sacha._n_updates > 0


def test_cloning_loss_is_cross_entropy_and_accuracy_is_the_argmax_match() -> None:
    logits = th.tensor([[5.0, 0, 0, 0, 0], [0, 0, 0, 0, 5.0]])
    labels = th.tensor([0, 1])
    loss, accuracy = cloning_loss(logits, labels)
    expected = -(th.log_softmax(logits, -1)[0, 0] + th.log_softmax(logits, -1)[1, 1]) / 2
    assert loss.item() == pytest.approx(expected.item()) and accuracy == 0.5
