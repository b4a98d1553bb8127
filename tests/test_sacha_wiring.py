"""Wiring of SACHA's update: what each network sees, which networks make the target, how targets and memory move.

Each test names the mistake it catches; each fails when that mistake is made in ``sacha/sacha.py``,
``sacha/policies.py`` or ``common/buffers.py`` (checked by hand-applied mutations).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.utils import ConstantSchedule
from torch.nn import functional as F

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.envs import make_pomapf

SMALL = {"features_dim": 32, "channels": 8, "num_heads": 2}
LOGS = ("actor_loss", "critic_loss", "ent_coef", "entropy")


def venv(counts: tuple[int, ...] = (3, 3), steps: tuple[int, ...] | None = None, seed: int = 0) -> AgentVecEnv:
    steps = steps or (16,) * len(counts)
    env = AgentVecEnv([lambda n=n, t=t: make_pomapf("POMAPF-v0", num_agents=n, map_size=6, density=0.1, max_episode_steps=t)
                       for n, t in zip(counts, steps)])
    env.seed(seed)
    return env


def model(env: AgentVecEnv | None = None, target_actor: bool = False, **kwargs) -> SACHA:
    kwargs = {"learning_starts": 30, "batch_size": 24, "buffer_size": 3000, "seed": 0, **kwargs}
    return SACHA("AttnPolicy", env or venv(), policy_kwargs={"features_extractor_kwargs": SMALL, "target_actor": target_actor},
                 **kwargs)


def logs() -> dict[str, list[float]]:
    return {key: [] for key in LOGS}


def test_the_critics_neighbour_input_holds_the_neighbours_actions_never_the_agents_own() -> None:
    sacha = model().learn(60)
    seen: list[th.Tensor] = []
    original = sacha.critic.forward
    sacha.critic.forward = lambda obs, actions, *rest: seen.append(actions) or original(obs, actions, *rest)
    data = sacha.replay_buffer.sample(24)
    sacha._gradient_step(data, logs())
    given = seen[0].numpy()
    rows = data.observations.neighbor_rows.numpy()
    mask = data.observations.slot_mask.numpy() > 0
    actions = data.actions.numpy()
    assert (given[:, 0] == 0).all()  # slot 0 is the agent itself
    assert mask[:, 1:].any()
    for row, slot in zip(*np.nonzero(mask[:, 1:])):
        expected = np.eye(5)[actions[rows[row, slot + 1]]]  # the action of the neighbour in that slot
        np.testing.assert_array_equal(given[row, slot + 1], expected)
    assert (given[:, 1:][~mask[:, 1:]] == 0).all()


@pytest.mark.parametrize("target_actor", [False, True])
def test_the_target_networks_follow_the_online_ones_by_polyak_averaging(target_actor: bool) -> None:
    sacha = model(target_actor=target_actor, tau=0.3).learn(60)
    pairs = [(sacha.critic, sacha.critic_target)] + ([(sacha.actor, sacha.actor_target)] if target_actor else [])
    before = [[p.detach().clone() for p in target.parameters()] for _, target in pairs]
    sacha.train(gradient_steps=1, batch_size=24)
    for (online, target), old in zip(pairs, before):
        for o, t, b in zip(online.parameters(), target.parameters(), old):
            th.testing.assert_close(t, 0.7 * b + 0.3 * o.detach())
        assert any(not th.equal(t, b) for t, b in zip(target.parameters(), old))


@pytest.mark.parametrize("target_actor", [False, True])
def test_the_td_target_comes_from_the_target_networks(target_actor: bool) -> None:
    sacha = model(target_actor=target_actor).learn(60)
    data = sacha.replay_buffer.sample(24)
    next_fov = data.next_observations.fov
    calls: dict[str, list[bool]] = {"actor": [], "actor_target": [], "critic": [], "critic_target": []}

    def spy(name: str):
        return lambda module, args, output: calls[name].append(args[0].fov is next_fov)

    handles = [getattr(sacha, name).register_forward_hook(spy(name)) for name in calls if getattr(sacha, name) is not None]
    sacha._gradient_step(data, logs())
    for handle in handles:
        handle.remove()
    assert calls["critic_target"] == [True]  # the target critic evaluates o' only
    assert True not in calls["critic"]  # the online critic never sees o'
    if target_actor:
        assert calls["actor_target"] == [True] and True not in calls["actor"]
    else:
        assert calls["actor"].count(True) == 1


def test_the_td_target_changes_with_the_target_critic_only() -> None:
    """Shift the target critic's output: the critic's regression target moves by gamma times the shift."""
    sacha = model(gamma=0.9).learn(60)
    data = sacha.replay_buffer.sample(24)
    targets: list[th.Tensor] = []
    from sb3_sacha.sacha import losses

    original = losses.critic_loss

    def recording(q_taken, target, weights):
        targets.append(target.detach().clone())
        return original(q_taken, target, weights)

    losses.critic_loss = recording
    try:
        state = {k: v.clone() for k, v in sacha.policy.state_dict().items()}
        log_alpha = sacha.log_ent_coef.detach().clone()
        th.manual_seed(0)
        sacha._gradient_step(data, logs())
        sacha.policy.load_state_dict(state)
        sacha.log_ent_coef.data.copy_(log_alpha)
        for decoder in sacha.critic_target.decoders:
            decoder[-1].bias.data += 10.0
        th.manual_seed(0)
        sacha._gradient_step(data, logs())
    finally:
        losses.critic_loss = original
    not_done = 1.0 - data.dones
    th.testing.assert_close(targets[1] - targets[0], 0.9 * 10.0 * not_done, atol=1e-3, rtol=1e-4)


def test_buffer_weights_are_one_over_the_agents_of_each_experience() -> None:
    sacha = model(venv(counts=(2, 3, 5))).learn(60)
    data = sacha.replay_buffer.sample(10 * 10)
    instance_start = data.observations.instance_start.numpy()
    sizes = {0: 2, 2: 3, 5: 5}  # first row of each instance -> its agents
    inverse = np.array([1.0 / sizes[int(g) % 10] for g in instance_start])  # first row within the batch
    np.testing.assert_allclose(data.weights.numpy(), inverse / inverse.mean(), rtol=1e-6)


@pytest.mark.parametrize(("target_entropy", "direction"), [(10.0, 1), (-10.0, -1)])
def test_the_temperature_rises_below_the_target_entropy_and_falls_above_it(target_entropy: float, direction: int) -> None:
    sacha = model().learn(60)
    sacha.target_entropy_schedule = ConstantSchedule(target_entropy)
    before = float(sacha.log_ent_coef.item())
    sacha._gradient_step(sacha.replay_buffer.sample(24), logs())
    assert np.sign(float(sacha.log_ent_coef.item()) - before) == direction


def test_the_memory_restarts_at_each_episode_start_inside_a_batch_of_rows() -> None:
    sacha = model(venv(counts=(3, 3), steps=(4, 16)), learning_starts=10)
    sacha.learn(3 * 6 * 12)
    buffer = sacha.replay_buffer
    hidden = buffer.hidden[: buffer.pos].astype(np.float32)
    ends = np.flatnonzero(buffer.dones[: buffer.pos - 1, 0])  # instance 0 (rows 0-2) ends every 4 steps
    assert len(ends) >= 3
    for t in ends:
        assert (hidden[t + 1, :3] == 0).all()  # a new episode of instance 0: zero memory
        if not buffer.dones[t, 3]:
            assert (np.abs(hidden[t + 1, 3:]).sum(axis=-1) > 0).all()  # instance 1 keeps its memory


def test_a_second_learn_that_resets_the_env_starts_with_a_fresh_memory() -> None:
    sacha = model().learn(60)
    sacha._last_hidden = np.ones_like(sacha._last_hidden)
    start = sacha.replay_buffer.pos
    sacha.learn(6)  # reset_num_timesteps=True: SB3 resets the environment
    assert (sacha.replay_buffer.hidden[start] == 0).all()
    sacha._last_hidden = np.ones_like(sacha._last_hidden)
    start = sacha.replay_buffer.pos
    sacha.learn(6, reset_num_timesteps=False)  # the episodes go on: so does the memory
    assert (sacha.replay_buffer.hidden[start] == 1).all()


def test_the_memory_runs_during_the_warm_up() -> None:
    sacha = model(learning_starts=10_000).learn(30)
    hidden = sacha.replay_buffer.hidden[: sacha.replay_buffer.pos].astype(np.float32)
    assert (hidden[0] == 0).all() and (np.abs(hidden[1:]).sum(axis=-1) > 0).all()
    obs = sacha.replay_buffer.observations.read(np.array([1]), sacha.device)
    logits, _ = sacha.actor(obs, th.as_tensor(hidden[1]))
    assert th.isfinite(F.log_softmax(logits, dim=-1)).all()
