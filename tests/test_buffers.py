"""MultiAgentReplayBuffer: n-step returns against a hand-computed sum, episode ends, the write head and the hidden state;
the observation type and its conversion."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_sacha import AgentVecEnv
from sb3_sacha.common.buffers import MultiAgentReplayBuffer
from sb3_sacha.envs import make_pomapf

GAMMA = 0.9


def filled_buffer(n_steps: int, size: int = 64) -> tuple[MultiAgentReplayBuffer, list[dict]]:
    """A buffer over 2 instances x 2 agents; entry t has reward t + 0.1 * row, 'position' = (t, row) as a tag,
    instance 0 terminates at t = 2 and is truncated at t = 6, instance 1 terminates at t = 4."""
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=2, map_size=6, density=0.0) for _ in range(2)])
    buffer = MultiAgentReplayBuffer(size, venv.observation_space, venv.action_space, device="cpu", n_envs=4,
                                    hidden_size=3, n_steps=n_steps, gamma=GAMMA)
    obs = venv.reset()
    entries = []
    for t in range(8):
        next_obs = {key: value.copy() for key, value in obs.items()}
        next_obs["position"] = np.stack([np.full(4, t), np.arange(4)], axis=1)
        done = np.zeros(4, dtype=bool)
        infos: list[dict] = [{} for _ in range(4)]
        if t in (2, 6):
            done[:2] = True
        if t == 6:
            infos[0]["TimeLimit.truncated"] = infos[1]["TimeLimit.truncated"] = True
        if t == 4:
            done[2:] = True
        reward = t + 0.1 * np.arange(4)
        hidden = np.full((4, 3), t, dtype=np.float32) + np.arange(4)[:, None] / 10
        buffer.add(obs, next_obs, np.zeros(4, dtype=np.int64), reward, done, infos, hidden=hidden)
        entries.append({"reward": reward, "done": done})
    return buffer, entries


def expected(entries: list[dict], start: int, row: int, n: int, newest: int) -> tuple[float, int, bool, float]:
    """Hand-computed n-step return, last entry, terminated and discount for one (entry, row)."""
    total, last = 0.0, start
    for k in range(n):
        t = start + k
        if t > newest:
            break
        total += GAMMA**k * entries[t]["reward"][row]
        last = t
        if entries[t]["done"][row]:
            break
    terminated = bool(entries[last]["done"][row]) and not (last == 6 and row < 2)
    return total, last, terminated, GAMMA ** (last - start + 1)


@pytest.mark.parametrize("n_steps", [1, 2, 3, 5])
def test_n_step_returns_match_the_hand_computed_sums(n_steps: int) -> None:
    buffer, entries = filled_buffer(n_steps)
    steps = np.arange(8)
    data = buffer._get_samples(steps)
    rewards, dones = data.rewards.numpy().reshape(8, 4), data.dones.numpy().reshape(8, 4)
    tags = data.next_observations.position.numpy().reshape(8, 4, 2)
    discounts = data.discounts.numpy().reshape(8, 4) if data.discounts is not None else np.full((8, 4), GAMMA)
    for start in steps:
        for row in range(4):
            total, last, terminated, discount = expected(entries, int(start), row, n_steps, newest=7)
            assert rewards[start, row] == pytest.approx(total, rel=1e-5), (start, row)
            assert tags[start, row].tolist() == [last, row]  # bootstraps from the last used entry's next observation
            assert bool(dones[start, row]) == terminated
            assert discounts[start, row] == pytest.approx(discount, rel=1e-5)


def test_n_step_memory_is_the_state_stored_before_the_bootstrap_observation() -> None:
    buffer, _ = filled_buffer(3)
    data = buffer._get_samples(np.array([0, 3, 5, 7]))
    next_hidden = data.next_hidden.numpy().reshape(4, 4, 3)[:, :, 0]
    # entry 0: instance 0 ends at 2 (terminal), instance 1 runs 0..2 and continues -> state stored with entry 3
    assert next_hidden[0, 2] == pytest.approx(3.2, abs=1e-2)
    # entry 3: instance 1 ends at 4 -> its last entry's own state; instance 0 runs 3..5 -> state of entry 6
    assert next_hidden[1, 3] == pytest.approx(4.3, abs=1e-2) and next_hidden[1, 0] == pytest.approx(6.0, abs=1e-2)
    # entry 7 is the newest: nothing after it is written
    assert next_hidden[3, 1] == pytest.approx(7.1, abs=1e-2)


def test_n_step_sums_do_not_cross_the_write_head_of_a_full_buffer() -> None:
    buffer, _ = filled_buffer(3, size=8 * 4)  # exactly full: entry 7 is the newest, entry 0 the oldest
    assert buffer.full and buffer.pos == 0
    data = buffer._get_samples(np.array([6, 7]))
    rewards = data.rewards.numpy().reshape(2, 4)
    assert rewards[1, 2] == pytest.approx(7.2, rel=1e-5)  # only entry 7 itself, not the wrapped entry 0
    assert rewards[0, 2] == pytest.approx(6.2 + GAMMA * 7.2, rel=1e-5)


def test_n_steps_must_be_a_positive_integer() -> None:
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=2, map_size=6)])
    with pytest.raises(ValueError, match="n_steps"):
        MultiAgentReplayBuffer(64, venv.observation_space, venv.action_space, n_envs=2, n_steps=0)


def test_a_pickled_buffer_holds_only_its_filled_entries_and_grows_back() -> None:
    import pickle

    buffer, _ = filled_buffer(2, size=4 * 1000)
    empty_size = len(pickle.dumps(MultiAgentReplayBuffer(4 * 1000, *spaces_of(buffer), device="cpu", n_envs=4,
                                                         hidden_size=3)))
    blob = pickle.dumps(buffer)
    assert len(blob) < buffer.nbytes / 20 and len(blob) > empty_size  # 8 of 1000 entries, not the capacity
    loaded = pickle.loads(blob)
    assert loaded.pos == buffer.pos and loaded.observations.binary.shape == buffer.observations.binary.shape
    steps = np.arange(8)
    for a, b in zip(loaded._get_samples(steps), buffer._get_samples(steps)):
        if hasattr(a, "fov"):
            for x, y in zip(a, b):
                np.testing.assert_array_equal(x.numpy(), y.numpy())
        elif hasattr(a, "numpy"):
            np.testing.assert_array_equal(a.numpy(), b.numpy())
    loaded.add(*last_transition(buffer))  # still writable at full capacity
    assert loaded.pos == 9


def spaces_of(buffer: MultiAgentReplayBuffer) -> tuple:
    return buffer.observation_space, buffer.action_space


def last_transition(buffer: MultiAgentReplayBuffer) -> tuple:
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=2, map_size=6, density=0.0) for _ in range(2)])
    obs = venv.reset()
    return obs, obs, np.zeros(4, dtype=np.int64), np.zeros(4), np.zeros(4, dtype=bool), [{} for _ in range(4)], \
        np.zeros((4, 3), dtype=np.float32)


def test_one_observation_type_and_one_conversion_shared_by_buffer_policy_and_evaluation() -> None:
    from sb3_sacha.common import buffers, type_aliases
    from sb3_sacha.evaluation.policies import pomapf_row_observation
    from sb3_sacha.sacha import policies

    assert buffers.MultiAgentObservation is type_aliases.MultiAgentObservation  # the former import paths still work
    assert buffers.MultiAgentReplaySamples is type_aliases.MultiAgentReplaySamples
    assert policies.to_observation is type_aliases.to_observation
    env = make_pomapf("POMAPF-v0", num_agents=3, map_size=6, density=0.0)
    obs, _ = env.reset(seed=0)
    rows = pomapf_row_observation(obs, env.positions)
    np.testing.assert_array_equal(rows["neighbor_rows"], obs["neighbor_agents"])
    assert rows["instance_start"].shape == (3, 1) and not rows["instance_start"].any()
    converted = type_aliases.to_observation(obs, "cpu", positions=env.positions)
    np.testing.assert_array_equal(converted.position.numpy(), np.asarray(env.positions))
    np.testing.assert_array_equal(converted.slot_mask.numpy(), (obs["neighbor_agents"] >= 0).astype(np.float32))
    assert (type_aliases.to_observation(obs, "cpu").position == -1).all()  # positions unknown
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=2, map_size=6, density=0.0) for _ in range(2)])
    vec_obs = venv.reset()
    passed = type_aliases.row_observation(vec_obs)  # AgentVecEnv rows pass as they are
    assert passed.keys() == vec_obs.keys() and all(passed[key] is vec_obs[key] for key in vec_obs)
    np.testing.assert_array_equal(type_aliases.to_observation(vec_obs, "cpu").instance_start.numpy(),
                                  vec_obs["instance_start"].reshape(-1))
