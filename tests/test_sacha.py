"""SACHA inside SB3: construction, learning smoke tests, save/load, determinism, locality and equivariance."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.common.buffers import MultiAgentReplayBuffer
from sb3_sacha.common.type_aliases import MultiAgentObservation
from sb3_sacha.envs import make_pomapf
from sb3_sacha.sacha.policies import PRESETS, neighbor_action_onehot, to_observation

SMALL = {"features_dim": 32, "channels": 8, "num_heads": 2}
POLICIES = ["AttnPolicy", "AttnCommPolicy"]


def small_venv(instances: int = 2, agents: int = 3, seed: int = 0) -> AgentVecEnv:
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=agents, map_size=6, density=0.1, max_episode_steps=16)
                        for _ in range(instances)])
    venv.seed(seed)
    return venv


def small_model(policy: str = "AttnPolicy", seed: int = 0, **kwargs) -> SACHA:
    kwargs.setdefault("policy_kwargs", {"features_extractor_kwargs": SMALL})
    return SACHA(policy, small_venv(seed=seed), learning_starts=30, batch_size=24, buffer_size=3000, seed=seed, **kwargs)


@pytest.mark.parametrize("policy", POLICIES)
@pytest.mark.parametrize("actor_loss", ["expected", "counterfactual", "forward_kl"])
def test_learn_runs_and_updates(policy: str, actor_loss: str) -> None:
    model = small_model(policy, actor_loss=actor_loss).learn(120)
    assert model.num_timesteps >= 120 and model._n_updates > 0
    assert model.replay_buffer.pos > 0


def test_n_step_returns_train_and_bootstrap_with_gamma_to_the_length() -> None:
    model = small_model(n_steps=3, gamma=0.9).learn(120)
    assert model._n_updates > 0 and model.replay_buffer.n_steps == 3
    data = model.replay_buffer.sample(24)
    assert data.discounts is not None and data.next_hidden is not None
    assert np.all(np.isclose(data.discounts.numpy()[:, None], [0.9, 0.81, 0.729], atol=1e-5).any(axis=1))
    with pytest.raises(ValueError, match="n_steps"):
        small_model(n_steps=0)


def test_greedy_rollouts_act_by_the_argmax_on_their_instances_only() -> None:
    model = small_model(greedy_rollouts=0.5)
    model._setup_learn(30)
    mask = model._greedy_rows()
    assert mask.tolist() == [True] * 3 + [False] * 3  # 2 instances of 3 agents: the first instance acts greedily
    obs = model._last_obs
    greedy, _ = model.policy.predict(obs, deterministic=True)
    for _ in range(5):
        actions, _ = model.policy.predict(obs, deterministic=mask)
        np.testing.assert_array_equal(actions[mask], greedy[mask])
    model.learn(60)
    assert model._n_updates > 0
    assert small_model(greedy_rollouts=0.0)._greedy_rows() is False
    assert small_model()._greedy_rows() is False  # the default 0.25 of 2 instances rounds to none
    default = SACHA("AttnPolicy", small_venv(instances=8, agents=2), policy_kwargs={"features_extractor_kwargs": SMALL})
    default._setup_learn(30)
    assert default._greedy_rows().tolist() == [True] * 4 + [False] * 12  # 8 instances: the first 2 act greedily
    with pytest.raises(ValueError, match="greedy_rollouts"):
        small_model(greedy_rollouts=1.5)


def test_curriculum_id_gives_the_curriculum_vec_env() -> None:
    from sb3_sacha.common.curriculum import CurriculumVecEnv

    model = SACHA("AttnPolicy", "POMAPF-Curriculum-v0", policy_kwargs={"features_extractor_kwargs": SMALL},
                  buffer_size=1000)
    assert isinstance(model.env, CurriculumVecEnv) and model.n_envs == 64


def test_env_as_registered_id_and_as_single_env() -> None:
    model = SACHA("AttnPolicy", "POMAPF-v0", learning_starts=10, batch_size=8,
                  policy_kwargs={"features_extractor_kwargs": SMALL}, buffer_size=500)
    assert isinstance(model.get_env(), AgentVecEnv) and model.n_envs == 4  # the id's default: 4 agents
    model.learn(40)
    env = make_pomapf("POMAPF-v0", num_agents=2, map_size=5)
    model = SACHA("AttnPolicy", env, learning_starts=10, batch_size=8, policy_kwargs={"features_extractor_kwargs": SMALL})
    assert model.n_envs == 2


def test_bad_arguments_raise() -> None:
    with pytest.raises(ValueError, match="actor_loss"):
        small_model(actor_loss="reinforce")
    with pytest.raises(ValueError, match="preset"):
        small_model(policy_kwargs={"preset": "huge"})
    with pytest.raises(ValueError, match="ent_coef"):
        small_model(ent_coef="learned")
    with pytest.raises(ValueError, match="actor_neighbor_actions"):
        small_model(actor_neighbor_actions="buffer")


@pytest.mark.parametrize("source", ["replay", "policy"])
def test_the_actor_is_trained_on_critic_values_with_the_chosen_neighbour_actions(source: str) -> None:
    model = small_model(actor_neighbor_actions=source, actor_loss="expected")
    model.learn(60)  # random actions until learning_starts fill the buffer
    with th.no_grad():  # the current policy now always chooses action 2
        model.actor.decoder[-1].weight.zero_()
        model.actor.decoder[-1].bias.copy_(th.tensor([0.0, 0.0, 50.0, 0.0, 0.0]))
    calls: list[th.Tensor] = []
    original = model.critic.forward
    model.critic.forward = lambda obs, actions, *rest: calls.append(actions) or original(obs, actions, *rest)
    data = model.replay_buffer.sample(24)
    model._gradient_step(data, {"actor_loss": [], "critic_loss": [], "ent_coef": [], "entropy": []})
    replayed = neighbor_action_onehot(data.actions, data.observations)
    present = data.observations.slot_mask[:, 1:] > 0
    assert present.any() and not (data.actions == 2).all()
    th.testing.assert_close(calls[0], replayed)  # the critic's own loss always uses the stored actions
    if source == "replay":
        assert len(calls) == 1
    else:
        assert len(calls) == 2
        chosen = calls[1][:, 1:].argmax(dim=-1)
        assert bool((chosen[present] == 2).all()) and bool((calls[1][:, 1:][~present] == 0).all())


def test_paper_preset_has_the_authors_widths() -> None:
    model = SACHA("AttnPolicy", small_venv(), policy_kwargs={"preset": "paper"}, buffer_size=1000)
    encoder = model.policy.actor.extractor.encoder
    assert encoder.cnn[0].out_channels == PRESETS["paper"]["channels"] == 128
    assert sum(1 for m in encoder.cnn if m.__class__.__name__ == "ResidualBlock") == 3
    assert model.policy.actor.extractor.memory.hidden_size == 256  # the GRU width


def test_the_former_preset_name_builds_the_compact_network_and_saves_its_new_name() -> None:
    old = SACHA("AttnPolicy", small_venv(), policy_kwargs={"preset": "cpu"}, buffer_size=1000)
    new = SACHA("AttnPolicy", small_venv(), buffer_size=1000)
    assert old.policy.preset == new.policy.preset == "compact"
    assert old.policy.actor.extractor.memory.hidden_size == PRESETS["compact"]["features_dim"]
    shapes = [p.shape for p in old.policy.parameters()]
    assert shapes == [p.shape for p in new.policy.parameters()]


def test_same_seed_gives_the_same_weights() -> None:
    weights = []
    for _ in range(2):
        model = small_model(seed=3).learn(90)
        weights.append(th.cat([p.detach().flatten() for p in model.policy.parameters()]))
    th.testing.assert_close(weights[0], weights[1])
    other = small_model(seed=4).learn(90)
    assert not th.allclose(weights[0], th.cat([p.detach().flatten() for p in other.policy.parameters()]))


@pytest.mark.parametrize("policy", POLICIES)
def test_save_load_gives_identical_actions_and_training_continues(policy: str, tmp_path) -> None:
    model = small_model(policy, ent_coef="auto_0.1").learn(90)
    obs = model.get_env().reset()
    state = np.random.default_rng(0).normal(size=(model.n_envs, model.policy.hidden_size)).astype(np.float32)
    actions, next_state = model.predict(obs, state, deterministic=True)
    model.save(tmp_path / "model.zip")
    loaded = SACHA.load(tmp_path / "model.zip", env=small_venv())
    again, again_state = loaded.predict(obs, state, deterministic=True)
    np.testing.assert_array_equal(actions, again)
    np.testing.assert_allclose(next_state, again_state, rtol=1e-6)
    assert th.allclose(loaded.log_ent_coef, model.log_ent_coef)
    assert loaded.policy.communication == (policy == "AttnCommPolicy")
    loaded.learning_starts = 0
    loaded.learn(30, reset_num_timesteps=False)
    assert loaded.num_timesteps > model.num_timesteps


def test_replay_buffer_and_policy_round_trips(tmp_path) -> None:
    model = small_model().learn(60)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    other = small_model()
    other.load_replay_buffer(tmp_path / "buffer.pkl")
    assert isinstance(other.replay_buffer, MultiAgentReplayBuffer)
    assert other.replay_buffer.pos == model.replay_buffer.pos
    np.testing.assert_array_equal(other.replay_buffer.actions, model.replay_buffer.actions)
    model.policy.save(tmp_path / "policy.pth")
    policy = type(model.policy).load(tmp_path / "policy.pth")
    obs = model.get_env().reset()
    np.testing.assert_array_equal(policy.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_callbacks_and_predict_with_episode_start() -> None:
    calls = []

    class Counter(BaseCallback):
        def _on_step(self) -> bool:
            calls.append(self.num_timesteps)
            return True

    model = small_model().learn(60, callback=Counter())
    assert calls and calls[-1] >= 60
    obs = model.get_env().reset()
    state = np.ones((model.n_envs, model.policy.hidden_size), dtype=np.float32)
    starts = np.ones(model.n_envs, dtype=bool)
    with_reset = model.predict(obs, state, starts, deterministic=True)
    from_zero = model.predict(obs, None, None, deterministic=True)
    np.testing.assert_allclose(with_reset[1], from_zero[1])


def test_train_and_eval_modes() -> None:
    model = small_model()
    model.policy.set_training_mode(True)
    assert model.policy.actor.training and model.policy.critic.training
    model.predict(model.get_env().reset())
    assert not model.policy.actor.training


def test_replay_buffer_stores_compactly() -> None:
    model = small_model()
    buffer = model.replay_buffer
    assert buffer.observations.binary.dtype == np.uint8 and buffer.observations.heuristic.dtype == np.float16
    # one (K=3, 9 x 9) observation: 2 binary channels as bytes, 1 heuristic channel as float16
    assert buffer.bytes_per_transition < 2 * (3 * 81 * 2 + 3 * 81 * 2 + 64) + 2 * 32 + 64


# ---------------------------------------------------------------------------- network properties
def batch_from_env(seed: int = 0) -> tuple[SACHA, MultiAgentObservation]:
    model = small_model(seed=seed)
    obs = model.get_env().reset()
    for _ in range(3):
        obs, *_ = model.get_env().step(np.random.default_rng(seed).integers(0, 5, model.n_envs))
    return model, to_observation(obs, model.device)


def critic_q(model: SACHA, obs: MultiAgentObservation, actions: th.Tensor) -> th.Tensor:
    with th.no_grad():
        return model.critic(obs, neighbor_action_onehot(actions, obs))


def test_critic_memory_option_reads_only_the_agents_own_memory(tmp_path) -> None:
    model = small_model(policy_kwargs={"features_extractor_kwargs": SMALL, "critic_memory": True})
    model.learn(60)
    obs = to_observation(model.get_env().reset(), model.device)
    rows = obs.fov.shape[0]
    actions = th.randint(0, 5, (rows,))
    memory = th.randn(rows, model.policy.actor.extractor.features_dim)  # the agent's own-slot memory
    with th.no_grad():
        base = model.critic(obs, neighbor_action_onehot(actions, obs), memory)
        changed = memory.clone()
        changed[0] += 1.0
        q = model.critic(obs, neighbor_action_onehot(actions, obs), changed)
    assert not th.allclose(q[:, 0], base[:, 0])
    # each row's critic reads its own memory only: row 0's memory changes row 0's Q and nothing else
    th.testing.assert_close(q[:, 1:], base[:, 1:])
    with pytest.raises(ValueError, match="memory"):
        model.critic(obs, neighbor_action_onehot(actions, obs))
    model.save(tmp_path / "m.zip")
    assert SACHA.load(tmp_path / "m.zip").policy.critic_memory


def test_critic_memory_weights_load_from_their_former_key(tmp_path) -> None:
    """Files whose critics store the hidden-state projection under ``memory`` load it into ``hidden_projection``."""
    import zipfile

    model = small_model(policy_kwargs={"features_extractor_kwargs": SMALL, "critic_memory": True}).learn(60)
    model.save(tmp_path / "new.zip")
    state = model.policy.state_dict()
    renamed = {key.replace(".hidden_projection.", ".memory."): value for key, value in state.items()}
    assert sum(".memory." in key for key in renamed) > sum(".memory." in key for key in state)
    with zipfile.ZipFile(tmp_path / "new.zip") as source, zipfile.ZipFile(tmp_path / "old.zip", "w") as target:
        for item in source.infolist():
            if item.filename == "policy.pth":
                buffer = io.BytesIO()
                th.save(renamed, buffer)
                target.writestr(item, buffer.getvalue())
            else:
                target.writestr(item, source.read(item))
    loaded = SACHA.load(tmp_path / "old.zip", env=small_venv())
    for key, value in loaded.policy.state_dict().items():
        assert th.equal(value, state[key]), key
    loaded.learning_starts = 0
    loaded.learn(30, reset_num_timesteps=False)  # the optimizers' states fit the parameters


def test_critic_sees_only_the_subgroup() -> None:
    model, obs = batch_from_env()
    actions = th.randint(0, 5, (obs.fov.shape[0],))
    base = critic_q(model, obs, actions)
    for row in range(obs.fov.shape[0]):
        outside = [r for r in range(obs.fov.shape[0]) if r not in obs.neighbor_rows[row].tolist()]
        if not outside:
            continue
        changed_actions = actions.clone()
        changed_actions[outside] = (changed_actions[outside] + 1) % 5
        fov = obs.fov.clone()
        fov[outside] = th.rand_like(fov[outside])
        q = critic_q(model, obs._replace(fov=fov), changed_actions)
        th.testing.assert_close(q[:, row], base[:, row])
        member = obs.neighbor_rows[row, 1]
        if member >= 0:  # a neighbour's action does change Q_i
            changed = actions.clone()
            changed[member] = (changed[member] + 1) % 5
            assert not th.allclose(critic_q(model, obs, changed)[:, row], base[:, row])


@pytest.mark.parametrize("policy", POLICIES)
def test_padding_slots_do_not_change_outputs(policy: str) -> None:
    model = small_model(policy)
    _, obs = batch_from_env()
    obs = obs._replace(fov=obs.fov.clone())
    empty = obs.slot_mask < 0.5
    with th.no_grad():
        logits, _ = model.actor(obs, None)
        noisy = obs.fov.clone()
        noisy[empty] = th.rand_like(noisy[empty])
        logits2, _ = model.actor(obs._replace(fov=noisy), None)
    assert empty.any()
    th.testing.assert_close(logits, logits2)
    actions = th.randint(0, 5, (obs.fov.shape[0],))
    th.testing.assert_close(critic_q(model, obs, actions), critic_q(model, obs._replace(fov=noisy), actions))


@pytest.mark.parametrize("policy", POLICIES)
def test_permuting_agents_permutes_outputs(policy: str) -> None:
    model = small_model(policy)
    _, obs = batch_from_env()
    n = obs.fov.shape[0]
    perm = th.randperm(n, generator=th.Generator().manual_seed(0))
    inverse = th.argsort(perm)
    remapped = th.where(obs.neighbor_rows >= 0, inverse[obs.neighbor_rows.clamp(min=0)], obs.neighbor_rows)
    permuted = MultiAgentObservation(obs.fov[perm], obs.slot_mask[perm], remapped[perm], obs.instance_start[perm],
                                     obs.position[perm])
    with th.no_grad():  # two steps, so that the second one reads the memory the first one left
        _, hidden = model.actor(obs, None)
        _, hidden_p = model.actor(permuted, None)
        logits, memory = model.actor(obs, hidden)
        logits_p, memory_p = model.actor(permuted, hidden_p)
    th.testing.assert_close(logits_p, logits[perm], rtol=1e-5, atol=1e-5)
    # with a memory per slot, the slot identities that end the state depend on the numbering
    every_slot = model.policy.actor.extractor.slot_memory == "every_slot"
    slot_memories = slice(0, model.policy.hidden_size - (obs.fov.shape[1] if every_slot else 0))
    th.testing.assert_close(memory_p[:, slot_memories], memory[perm][:, slot_memories], rtol=1e-5, atol=1e-5)
    actions = th.randint(0, 5, (n,))
    expected = critic_q(model, obs, actions)[:, perm]
    th.testing.assert_close(critic_q(model, permuted, actions[perm]), expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("policy", POLICIES)
def test_gradients_reach_every_trainable_parameter(policy: str) -> None:
    model = small_model(policy)
    model.learn(60)
    data = model.replay_buffer.sample(24)
    for net in (model.actor, model.critic):
        net.optimizer.zero_grad()
    logs = {"actor_loss": [], "critic_loss": [], "ent_coef": [], "entropy": []}
    # capture the gradients of one update by hooking the optimizers' step
    grads: dict[str, th.Tensor] = {}
    for name, net in (("actor", model.actor), ("critic", model.critic)):
        original = net.optimizer.step

        def step(closure=None, _net=net, _name=name, _original=original):
            for pname, param in _net.named_parameters():
                grads[f"{_name}.{pname}"] = None if param.grad is None else param.grad.clone()
            return _original(closure)

        net.optimizer.step = step
    model._gradient_step(data, logs)
    missing = [name for name, grad in grads.items() if grad is None or not grad.abs().sum() > 0]
    assert not missing, missing


def test_critic_can_share_the_actors_encoder_detached() -> None:
    model = small_model(policy_kwargs={"features_extractor_kwargs": SMALL, "share_features_extractor": True})
    critic_names = [name for name, _ in model.critic.named_parameters()]
    assert critic_names and not any(name.startswith("encoder") for name in critic_names)
    before = [p.detach().clone() for p in model.actor.extractor.encoder.parameters()]
    model.learning_starts = 0
    model.learn(60)
    data = model.replay_buffer.sample(24)
    model.actor.optimizer.zero_grad()
    obs = data.observations
    q = model.critic(obs, neighbor_action_onehot(data.actions, obs))
    q.sum().backward()  # the critic's loss does not reach the shared encoder
    assert all(p.grad is None or not p.grad.abs().sum() > 0 for p in model.actor.extractor.encoder.parameters())
    assert any(not th.equal(a, b.detach()) for a, b in zip(before, model.actor.extractor.encoder.parameters()))


def test_learn_logs_the_mapf_episode_metrics_by_default() -> None:
    from sb3_sacha.common.callbacks import EpisodeMetricsCallback
    from sb3_sacha.sacha.sacha import with_episode_metrics

    class Probe(BaseCallback):
        seen: list[float] = []

        def _on_step(self) -> bool:
            if any("episode_metrics" in info for info in self.locals["infos"]):
                self.seen.append(self.logger.name_to_value["mapf/success_rate"])
            return True

    small_model().learn(200, callback=Probe())
    assert Probe.seen and all(0.0 <= value <= 1.0 for value in Probe.seen)
    own = EpisodeMetricsCallback()
    assert with_episode_metrics([own]) == [own]  # not added twice
    assert isinstance(with_episode_metrics(None)[0], EpisodeMetricsCallback)


def test_tensorboard_progress_bar_and_set_env(tmp_path) -> None:
    model = small_model(tensorboard_log=str(tmp_path))
    model.learn(60, progress_bar=True, tb_log_name="run")
    assert any(path.name.startswith("events.out.tfevents") for path in tmp_path.rglob("*"))
    model.set_env(small_venv(seed=5))
    model.learn(30, reset_num_timesteps=False)
    with pytest.raises(AssertionError, match="number of environments"):  # SB3's own check
        model.set_env(small_venv(instances=3))  # a different number of rows does not fit the buffer


def test_target_actor_is_a_polyak_copy_used_for_the_td_target(tmp_path) -> None:
    model = small_model(policy_kwargs={"features_extractor_kwargs": SMALL, "target_actor": True}, tau=0.5)
    target = model.policy.actor_target
    assert target is not None and not any(p.requires_grad for p in target.parameters())
    before = [p.detach().clone() for p in target.parameters()]
    model.learn(120)
    online = list(model.policy.actor.parameters())
    moved = [not th.equal(b, p) for b, p in zip(before, target.parameters())]
    assert any(moved)  # the target follows the online actor ...
    assert any(not th.equal(t, o) for t, o in zip(target.parameters(), online))  # ... but lags behind it
    model.save(tmp_path / "m.zip")
    loaded = SACHA.load(tmp_path / "m.zip")
    for a, b in zip(loaded.policy.actor_target.parameters(), target.parameters()):
        np.testing.assert_array_equal(a.detach().numpy(), b.detach().numpy())
    assert small_model(policy_kwargs={"features_extractor_kwargs": SMALL, "target_actor": False}).policy.actor_target is None


def test_attention_residual_option_removes_the_residual_and_layernorm_from_actor_and_critic(tmp_path) -> None:
    from sb3_sacha.common.layers import SlotAttention

    layer = SlotAttention(8, 2, residual=False)
    tokens, mask = th.randn(4, 3, 8), th.tensor([[1.0, 1, 0], [1, 0, 0], [1, 1, 1], [1, 0, 1]])
    attended, _ = layer.attention(tokens, tokens, tokens, key_padding_mask=mask < 0.5, need_weights=False)
    th.testing.assert_close(layer(tokens, mask), (attended * mask.unsqueeze(-1)).sum(dim=1))
    plain = small_model(policy_kwargs={"features_extractor_kwargs": {**SMALL, "attention_residual": False}})
    names = [name for name, _ in plain.policy.named_parameters()]
    assert not any(".norm." in name for name in names)
    assert any(".norm." in name for name, _ in small_model().policy.named_parameters())  # on by default
    plain.learn(60)
    plain.save(tmp_path / "plain.zip")
    assert not any(".norm." in name for name, _ in SACHA.load(tmp_path / "plain.zip").policy.named_parameters())


def test_actor_delay_trains_only_the_critic_first() -> None:
    delayed = small_model(actor_delay=10_000)
    start = [p.detach().clone() for p in delayed.actor.parameters()]
    critic = [p.detach().clone() for p in delayed.critic.parameters()]
    delayed.learn(90)
    assert delayed._n_updates > 0
    assert all(th.equal(a, b) for a, b in zip(start, delayed.actor.parameters()))
    assert any(not th.equal(a, b) for a, b in zip(critic, delayed.critic.parameters()))
    delayed.actor_delay = delayed._n_updates  # from now on the actor learns too
    delayed.learn(60, reset_num_timesteps=False)
    assert any(not th.equal(a, b) for a, b in zip(start, delayed.actor.parameters()))
    with pytest.raises(ValueError, match="actor_delay"):
        small_model(actor_delay=-1)
    with pytest.raises(ValueError, match="anchor_coef"):
        small_model(anchor_coef=-0.5)


def test_actor_lr_scale_sets_the_actors_rate_only_and_is_saved(tmp_path) -> None:
    sacha = small_model(actor_lr_scale=4.0, learning_rate=1e-3).learn(90)
    assert sacha._n_updates > 0
    assert [group["lr"] for group in sacha.actor.optimizer.param_groups] == [pytest.approx(4e-3)]
    assert [group["lr"] for group in sacha.critic.optimizer.param_groups] == [pytest.approx(1e-3)]
    assert [group["lr"] for group in sacha.ent_coef_optimizer.param_groups] == [pytest.approx(1e-3)]
    sacha.save(tmp_path / "scaled.zip")
    assert SACHA.load(tmp_path / "scaled.zip").actor_lr_scale == 4.0
    plain = small_model(learning_rate=1e-3).learn(90)
    assert [group["lr"] for group in plain.actor.optimizer.param_groups] == [pytest.approx(1e-3)]
    for bad in (0.0, -1.0, float("nan"), "2"):
        with pytest.raises(ValueError, match="actor_lr_scale"):
            small_model(actor_lr_scale=bad)


def test_actor_samples_draws_that_many_actions_per_row_and_is_saved(tmp_path, monkeypatch) -> None:
    from sb3_sacha.sacha import losses

    shapes = []
    original = losses.counterfactual_actor_loss

    def recording(q_values, log_probs, actions, alpha, weights):
        shapes.append((tuple(actions.shape), q_values.shape[0]))
        return original(q_values, log_probs, actions, alpha, weights)

    monkeypatch.setattr(losses, "counterfactual_actor_loss", recording)
    sacha = small_model(actor_samples=6).learn(90)
    assert shapes and all(shape == (6, rows) for shape, rows in shapes)
    shapes.clear()
    small_model().learn(90)
    assert shapes and all(shape == (rows,) for shape, rows in shapes)
    sacha.save(tmp_path / "draws.zip")
    assert SACHA.load(tmp_path / "draws.zip").actor_samples == 6
    for bad in (0, -2, 1.5, "3"):
        with pytest.raises(ValueError, match="actor_samples"):
            small_model(actor_samples=bad)


def test_anchor_kl_is_the_kl_from_the_anchor_and_keeps_the_actor_near_it(tmp_path) -> None:
    from sb3_sacha.sacha import losses

    anchor = th.log_softmax(th.tensor([[2.0, 0, 0, 0, 0], [0, 1.0, 0, 0, 0]]), dim=-1)
    policy = th.log_softmax(th.tensor([[0.0, 0, 0, 0, 0], [0, 1.0, 0, 0, 0]]), dim=-1)
    expected = (anchor[0].exp() * (anchor[0] - policy[0])).sum() / 2  # the second row agrees: KL 0
    assert losses.anchor_kl(anchor, policy, th.ones(2)).item() == pytest.approx(expected.item())

    def drift(coef: float) -> float:
        sacha = small_model(anchor_coef=coef, policy_kwargs={"features_extractor_kwargs": SMALL}, learning_rate=3e-3)
        sacha.learn(150)
        data = sacha.replay_buffer.sample(48)
        with th.no_grad():
            reference = th.log_softmax(small_model().actor(data.observations, data.hidden)[0], dim=-1)
            now = th.log_softmax(sacha.actor(data.observations, data.hidden)[0], dim=-1)
        return float(losses.anchor_kl(reference, now, th.ones(len(now))))

    assert drift(50.0) < 0.5 * drift(0.0)  # same seed: both start from the same actor
    sacha = small_model(anchor_coef=1.0).learn(60)
    assert sacha.policy.actor_anchor is not None and sacha.policy_kwargs["anchor_actor"]
    sacha.save(tmp_path / "anchored.zip")
    loaded = SACHA.load(tmp_path / "anchored.zip")
    for a, b in zip(loaded.policy.actor_anchor.parameters(), sacha.policy.actor_anchor.parameters()):
        assert th.equal(a, b)
    plain = small_model().learn(60)
    plain.save(tmp_path / "plain.zip")
    continued = SACHA.load(tmp_path / "plain.zip", env=small_venv(), anchor_coef=1.0)
    assert continued.policy.actor_anchor is None
    continued.learn(30)
    assert continued.policy.actor_anchor is not None


def test_replay_buffer_class_is_honoured_and_must_sample_whole_steps() -> None:
    class CountingBuffer(MultiAgentReplayBuffer):
        samples = 0

        def sample(self, *args, **kwargs):
            CountingBuffer.samples += 1
            return super().sample(*args, **kwargs)

    model = small_model(replay_buffer_class=CountingBuffer).learn(60)
    assert isinstance(model.replay_buffer, CountingBuffer) and CountingBuffer.samples > 0
    from stable_baselines3.common.buffers import ReplayBuffer

    with pytest.raises(ValueError, match="replay_buffer_class must be a MultiAgentReplayBuffer subclass"):
        small_model(replay_buffer_class=ReplayBuffer)
