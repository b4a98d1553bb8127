"""The paper's form of each architecture choice and its named alternative: per-slot memory, the critic's members'
observations, the SACHA(C) decoder, and the defaults recorded in (and restored from) model files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.common.type_aliases import MultiAgentObservation
from sb3_sacha.envs import make_pomapf
from sb3_sacha.sacha.policies import (
    ARCHITECTURE,
    EXTRACTOR_OPTIONS,
    LEGACY_ARCHITECTURE,
    align_slot_memory,
    neighbor_action_onehot,
    slot_identities,
    to_observation,
    with_architecture,
)

#: model files saved by earlier versions (benchmarks/models/README.md)
REFERENCE_MODELS = Path(__file__).resolve().parents[1] / "benchmarks" / "models"
SMALL = {"features_dim": 16, "channels": 4, "num_heads": 2}


def venv(seed: int = 0) -> AgentVecEnv:
    env = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=4, map_size=6, density=0.1, max_episode_steps=16)
                       for _ in range(2)])
    env.seed(seed)
    return env


def model(policy: str = "AttnPolicy", **policy_kwargs) -> SACHA:
    extractor = {**SMALL, **policy_kwargs.pop("features_extractor_kwargs", {})}
    return SACHA(policy, venv(), learning_starts=20, batch_size=16, buffer_size=2000, seed=0,
                 policy_kwargs={"features_extractor_kwargs": extractor, **policy_kwargs})


def crowded_observation(sacha: SACHA) -> MultiAgentObservation:
    """An observation in which some rows have neighbours in their slots."""
    env = sacha.get_env()
    obs = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(20):
        if (obs["neighbor_rows"][:, 1:] >= 0).any():
            break
        obs, *_ = env.step(rng.integers(0, 5, sacha.n_envs))
    observation = to_observation(obs, sacha.device)
    assert (observation.neighbor_rows[:, 1:] >= 0).any()
    return observation


def hand_made(neighbors: list[list[int]]) -> MultiAgentObservation:
    rows = th.tensor(neighbors)
    fov = th.rand(len(neighbors), rows.shape[1], 3, 9, 9, generator=th.Generator().manual_seed(len(neighbors)))
    return MultiAgentObservation(fov, (rows >= 0).float(), rows, th.zeros(len(neighbors), dtype=th.long),
                                 th.zeros(len(neighbors), 2, dtype=th.long))


def test_slot_identities_are_row_offsets_and_zero_for_empty_slots() -> None:
    obs = hand_made([[0, 2, 1], [1, 0, -1], [2, 0, 1]])
    np.testing.assert_array_equal(slot_identities(obs).numpy(), [[0, 2, 1], [0, -1, 0], [0, -2, -1]])
    shifted = hand_made([[5, 7, 6], [6, 5, -1], [7, 5, 6]])  # the same instance renumbered as a whole
    np.testing.assert_array_equal(slot_identities(shifted).numpy(), slot_identities(obs).numpy())


def test_a_slot_memory_follows_its_neighbour_and_a_newcomer_starts_from_zero() -> None:
    memory = th.arange(1.0, 4.0).view(1, 3, 1).expand(1, 3, 2).clone()  # slot k holds k + 1
    previous = th.tensor([[0.0, 1.0, 2.0]])  # self, neighbour +1, neighbour +2
    current = th.tensor([[0.0, 2.0, 3.0]])  # neighbour +2 moved to slot 1, +3 is new in slot 2
    aligned = align_slot_memory(memory, previous, current, th.ones(1, 3))
    np.testing.assert_array_equal(aligned[0, :, 0].numpy(), [1.0, 3.0, 0.0])
    emptied = align_slot_memory(memory, previous, current, th.tensor([[1.0, 0.0, 0.0]]))
    np.testing.assert_array_equal(emptied[0, :, 0].numpy(), [1.0, 0.0, 0.0])


def test_every_slot_runs_the_gru_and_carries_each_memory_with_its_neighbour() -> None:
    shared = {"slot_memory": "every_slot", "slot_memory_weights": "shared"}
    extractor = model(features_extractor_kwargs=shared).policy.actor.extractor
    assert extractor.hidden_size == 3 * (SMALL["features_dim"] + 1)
    first, second = hand_made([[0, 1, 2]]), hand_made([[0, 2, 1]])  # the two neighbours swap slots
    second = second._replace(neighbor_rows=th.tensor([[0, 2, 1]]))
    with th.no_grad():
        _, state = extractor.forward_memory(first, None)
        _, state2 = extractor.forward_memory(second, state)
        dim = SMALL["features_dim"]
        memory = state[:, : 3 * dim].view(1, 3, dim)
        tokens = extractor.encoder(second.fov)[0]
        expected = extractor.memory(tokens, memory[0, [0, 2, 1]])  # slot 1 now holds the neighbour of old slot 2
    np.testing.assert_allclose(state2[0, : 3 * dim].view(3, dim).numpy(), expected.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(state2[0, 3 * dim:].numpy(), [0, 2, 1])


def test_split_slot_memory_runs_the_own_slot_and_the_neighbour_slots_through_their_own_grus() -> None:
    paper = {"slot_memory": "every_slot", "slot_memory_weights": "shared"}
    shared = model(features_extractor_kwargs=paper).policy.actor.extractor
    assert shared.neighbor_memory is None  # the paper's one encoder
    extractor = model().policy.actor.extractor  # the default
    assert (extractor.slot_memory, extractor.slot_memory_weights) == ("every_slot", "split")
    assert extractor.neighbor_memory is not None and extractor.hidden_size == shared.hidden_size
    first, second = hand_made([[0, 1, 2]]), hand_made([[0, 2, 1]])
    second = second._replace(neighbor_rows=th.tensor([[0, 2, 1]]))
    dim = SMALL["features_dim"]
    with th.no_grad():
        _, state = extractor.forward_memory(first, None)
        _, state2 = extractor.forward_memory(second, state)
        memory = state[:, : 3 * dim].view(3, dim)
        tokens = extractor.encoder(second.fov)[0]
        own = extractor.memory(tokens[:1], memory[:1])
        others = extractor.neighbor_memory(tokens[1:], memory[[2, 1]])  # each neighbour's memory followed it
    np.testing.assert_allclose(state2[0, : 3 * dim].view(3, dim).numpy(), th.cat([own, others]).numpy(), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="slot_memory_weights"):
        model(features_extractor_kwargs={"slot_memory": "every_slot", "slot_memory_weights": "each"})


def test_own_slot_memory_is_one_memory_per_agent() -> None:
    extractor = model(features_extractor_kwargs={"slot_memory": "own_slot"}).policy.actor.extractor
    assert extractor.hidden_size == SMALL["features_dim"] and extractor.neighbor_memory is None
    obs = hand_made([[0, 1, 2], [1, 0, -1], [2, 0, -1]])
    with th.no_grad():
        _, state = extractor.forward_memory(obs, None)
        expected = extractor.memory(extractor.encoder(obs.fov)[:, 0], th.zeros(3, SMALL["features_dim"]))
    np.testing.assert_allclose(state.numpy(), expected.numpy(), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="slot_memory"):
        model(features_extractor_kwargs={"slot_memory": "every_agent"})


@pytest.mark.parametrize("slot_memory, weights", [("every_slot", "shared"), ("every_slot", "split"), ("own_slot", "shared")])
def test_learning_runs_and_saves_with_each_memory_layout(slot_memory: str, weights: str, tmp_path) -> None:
    sacha = model(features_extractor_kwargs={"slot_memory": slot_memory, "slot_memory_weights": weights}).learn(60)
    assert sacha.replay_buffer.hidden.shape[-1] == sacha.policy.hidden_size
    assert np.abs(sacha.replay_buffer.hidden[: sacha.replay_buffer.pos]).sum() > 0  # the memory is stored
    sacha.save(tmp_path / "m.zip")
    loaded = SACHA.load(tmp_path / "m.zip")
    assert loaded.policy.actor.extractor.slot_memory == slot_memory
    assert loaded.policy.actor.extractor.slot_memory_weights == weights


@pytest.mark.parametrize("observation", ["own_window", "members"])
def test_the_critic_reads_the_members_own_observations_only_with_members(observation: str) -> None:
    sacha = model(critic_observation=observation)
    obs = crowded_observation(sacha)
    row = int(th.nonzero(obs.neighbor_rows[:, 1] >= 0)[0, 0])
    member = int(obs.neighbor_rows[row, 1])
    actions = th.zeros(obs.fov.shape[0], dtype=th.long)

    def q(fov: th.Tensor) -> th.Tensor:
        changed = obs._replace(fov=fov)
        with th.no_grad():
            return sacha.critic(changed, neighbor_action_onehot(actions, changed))[:, row]

    base = q(obs.fov)
    own_map = obs.fov.clone()
    own_map[member, 0] = th.rand_like(own_map[member, 0])  # the member's own map in its own window
    window = obs.fov.clone()
    window[row, 1] = th.rand_like(window[row, 1])  # the member's map in agent row's window
    assert th.allclose(q(own_map), base) == (observation == "own_window")
    assert th.allclose(q(window), base) == (observation == "members")


def test_the_members_critic_sees_only_the_subgroup() -> None:
    sacha = model(critic_observation="members")
    obs = crowded_observation(sacha)
    actions = th.randint(0, 5, (obs.fov.shape[0],), generator=th.Generator().manual_seed(0))
    with th.no_grad():
        base = sacha.critic(obs, neighbor_action_onehot(actions, obs))
    for row in range(obs.fov.shape[0]):
        outside = [r for r in range(obs.fov.shape[0]) if r not in obs.neighbor_rows[row].tolist()]
        fov = obs.fov.clone()
        fov[outside] = th.rand_like(fov[outside])
        changed = actions.clone()
        changed[outside] = (changed[outside] + 1) % 5
        with th.no_grad():
            q = sacha.critic(obs._replace(fov=fov), neighbor_action_onehot(changed, obs))
        th.testing.assert_close(q[:, row], base[:, row])


@pytest.mark.parametrize("decoder_input", ["both", "communicated"])
def test_the_sacha_c_decoder_reads_what_decoder_input_names(decoder_input: str) -> None:
    actor = model("AttnCommPolicy", decoder_input=decoder_input).policy.actor
    dim = SMALL["features_dim"]
    assert actor.decoder[0].in_features == (2 * dim if decoder_input == "both" else dim)
    obs = crowded_observation(model("AttnCommPolicy"))
    seen: list[th.Tensor] = []
    actor.decoder.register_forward_hook(lambda module, args, output: seen.append(args[0]))
    with th.no_grad():
        features, _ = actor.extractor.forward_memory(obs, None)
        actor(obs, None)
    messages = seen[0] if decoder_input == "communicated" else seen[0][:, dim:]
    assert not th.allclose(messages, features)
    if decoder_input == "both":
        th.testing.assert_close(seen[0][:, :dim], features)


def test_the_defaults_are_written_into_the_model_and_old_files_load_with_the_old_values(tmp_path) -> None:
    sacha = SACHA("AttnPolicy", venv(), buffer_size=1000)
    assert sacha.actor_loss == "counterfactual" and sacha.policy.actor_target is not None
    assert sacha.policy_kwargs["features_extractor_kwargs"] == {key: ARCHITECTURE[key] for key in EXTRACTOR_OPTIONS}
    old = with_architecture({}, LEGACY_ARCHITECTURE)
    legacy = SACHA("AttnPolicy", venv(), buffer_size=1000, policy_kwargs=old)
    legacy.policy_kwargs = {}  # as a file saved before the options were recorded
    legacy.save(tmp_path / "old.zip")
    for trusted in (False, True):
        loaded = SACHA.load(tmp_path / "old.zip", trusted=trusted)
        assert loaded.policy.actor_target is None and loaded.policy.actor.extractor.slot_memory == "own_slot"
        for a, b in zip(loaded.policy.state_dict().values(), legacy.policy.state_dict().values()):
            np.testing.assert_array_equal(a.numpy(), b.numpy())


def test_the_shipped_models_keep_their_architecture() -> None:
    from sb3_sacha import load_pretrained

    sacha, sacha_c = load_pretrained("sacha"), load_pretrained("sacha_c")
    legacy = SACHA.load(REFERENCE_MODELS / "sacha_c_reference.zip")  # saved before the options were recorded
    for model in (sacha, sacha_c, legacy):
        extractor = model.policy.actor.extractor
        assert extractor.slot_memory == "own_slot" and extractor.attention.norm is not None
    for model in (sacha, sacha_c):  # built for SACHA's own loss: a continuation with learn() runs the paper's algorithm
        assert model.policy.actor_target is not None and model.actor_loss == "counterfactual"
    assert legacy.policy.actor_target is None  # the values it was built with


@pytest.mark.parametrize("scope", ["subgroup", "own"])
def test_an_independent_critic_ignores_the_neighbours_and_the_agent_centred_one_reads_them(scope: str) -> None:
    sacha = model(critic_scope=scope)
    obs = crowded_observation(sacha)
    row = int(th.nonzero(obs.neighbor_rows[:, 1] >= 0)[0, 0])
    actions = th.zeros(obs.fov.shape[0], dtype=th.long)

    def q(fov: th.Tensor, actions: th.Tensor) -> th.Tensor:
        changed = obs._replace(fov=fov)
        with th.no_grad():
            return sacha.critic(changed, neighbor_action_onehot(actions, changed))[:, row]

    base = q(obs.fov, actions)
    window = obs.fov.clone()
    window[row, 1] = th.rand_like(window[row, 1])  # the neighbour's map in agent row's window
    moved = actions.clone()
    moved[obs.neighbor_rows[row, 1]] = 3  # the neighbour's action
    own = obs.fov.clone()
    own[row, 0] = th.rand_like(own[row, 0])  # agent row's own map
    assert th.allclose(q(window, actions), base) == (scope == "own")
    assert th.allclose(q(obs.fov, moved), base) == (scope == "own")
    assert not th.allclose(q(own, actions), base)


def test_the_critic_scope_trains_saves_and_loads(tmp_path) -> None:
    sacha = model(critic_scope="own").learn(60)
    sacha.save(tmp_path / "m.zip")
    loaded = SACHA.load(tmp_path / "m.zip")
    assert loaded.policy.critic_scope == "own" and loaded.policy.critic.scope == "own"
    assert loaded.policy.critic_target.scope == "own"
    with pytest.raises(ValueError, match="critic_scope"):
        model(critic_scope="team")
