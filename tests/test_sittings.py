"""The long-run scripts' sitting callback (benchmarks/sittings.py): no finished step is left out of a checkpoint."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from sittings import SittingCallback  # noqa: E402

from sb3_sacha import SACHA, AgentVecEnv  # noqa: E402
from sb3_sacha.envs import make_pomapf  # noqa: E402

SMALL = {"features_dim": 16, "channels": 4, "num_heads": 2}


class Recorder(SittingCallback):
    def __init__(self, *args: float) -> None:
        super().__init__(Path("."), *args)
        self.saved: list[int] = []

    def checkpoint(self, now: float) -> None:
        self.saved.append(self.model.num_timesteps)


def small_model(**kwargs: Any) -> SACHA:
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=2, map_size=6, density=0.1, max_episode_steps=8)])
    return SACHA("AttnPolicy", venv, learning_starts=20, batch_size=8, buffer_size=500, seed=0,
                 policy_kwargs={"features_extractor_kwargs": SMALL}, **kwargs)


@pytest.mark.parametrize("deadline_s", [3600.0, 0.0])
def test_a_sitting_checkpoints_its_last_step_whether_it_ends_by_its_steps_or_by_its_deadline(deadline_s: float) -> None:
    model = small_model()
    recorder = Recorder(3600.0, time.time() + deadline_s, 0.0)
    model.learn(40, callback=recorder)
    assert recorder.saved and recorder.saved[-1] == model.num_timesteps
    assert len(recorder.saved) == len(set(recorder.saved))  # the end is saved once


def test_a_resumed_sitting_retunes_the_target_entropy_and_the_anchor_and_the_saved_model_keeps_them(tmp_path: Path) -> None:
    from types import SimpleNamespace

    from rl_from_clone import retune

    model = small_model()
    retune(model, SimpleNamespace(target_entropy=0.12, anchor_now=0.3, ent_coef_now=0.01))
    assert model._alpha().item() == pytest.approx(0.01)
    assert [model.target_entropy_schedule(progress) for progress in (1.0, 0.0)] == pytest.approx([0.12, 0.12])
    assert model._anchor_weight(0.9) == pytest.approx(0.3) and model._anchor_weight(0.1) == pytest.approx(0.3)
    model.save(tmp_path / "m.zip")
    loaded = SACHA.load(tmp_path / "m.zip")
    assert loaded.target_entropy_schedule(0.7) == pytest.approx(0.12) and loaded.anchor_coef == pytest.approx(0.3)
    assert loaded._alpha().item() == pytest.approx(0.01)
    untouched = small_model()
    retune(untouched, SimpleNamespace(target_entropy=None, anchor_now=None))
    assert untouched.anchor_coef == 0.0 and untouched.target_entropy == "auto"
    with pytest.raises(SystemExit, match="learned temperature"):
        retune(small_model(ent_coef=0.05), SimpleNamespace(target_entropy=None, anchor_now=None, ent_coef_now=0.01))


@pytest.mark.parametrize("flag, value", [("anchor_now", -1.0), ("ent_coef_now", 0.0), ("ent_coef_now", float("nan")),
                                         ("target_entropy", float("inf"))])
def test_a_retune_flag_out_of_range_is_refused_before_any_work(flag: str, value: float, capsys) -> None:
    import argparse

    from rl_from_clone import check_retune

    args = argparse.Namespace(target_entropy=None, ent_coef_now=None, anchor_now=None)
    check_retune(args, argparse.ArgumentParser())  # nothing given: nothing to refuse
    setattr(args, flag, value)
    with pytest.raises(SystemExit):
        check_retune(args, argparse.ArgumentParser())
    assert f"--{flag.replace('_', '-')}" in capsys.readouterr().err


def test_the_first_sittings_ablation_settings_are_kept_by_every_later_sitting(tmp_path: Path) -> None:
    import argparse

    from rl_from_clone import RUN_SETTINGS, run_settings

    parser = argparse.ArgumentParser()
    first = argparse.Namespace(out=tmp_path / "run", actor_loss="expected", critic_scope=None, hurl_lambda=1.0)
    run_settings(first, parser)
    assert (first.actor_loss, first.critic_scope, first.hurl_lambda) == ("expected", RUN_SETTINGS["critic_scope"], 1.0)
    (tmp_path / "run" / "checkpoint.zip").write_bytes(b"")  # the first sitting has saved
    later = argparse.Namespace(out=tmp_path / "run", actor_loss=None, critic_scope=None, hurl_lambda=None)
    run_settings(later, parser)
    assert vars(later) == vars(first)
    with pytest.raises(SystemExit):
        run_settings(argparse.Namespace(out=tmp_path / "run", actor_loss="counterfactual", critic_scope=None,
                                        hurl_lambda=None), parser)
    with pytest.raises(SystemExit):
        run_settings(argparse.Namespace(out=tmp_path / "other", actor_loss=None, critic_scope=None, hurl_lambda=1.5),
                     parser)
    assert not (tmp_path / "other").exists()  # refused before any work


def test_sampling_at_a_temperature_sharpens_or_flattens_the_samples_and_leaves_the_argmax() -> None:
    import torch as th
    from sampling_temperature import tempered

    logits = th.log(th.tensor([[0.6, 0.1, 0.1, 0.1, 0.1]])).expand(4000, 5)
    th.manual_seed(0)
    share = {tau: float((tempered(tau).__func__(logits, False) == 0).float().mean()) for tau in (0.25, 1.0, 4.0)}
    assert share[0.25] > 0.95 and abs(share[1.0] - 0.6) < 0.05 and share[4.0] < 0.35
    assert bool((tempered(0.25).__func__(logits, True) == 0).all())


def test_the_training_pools_are_named_and_a_warehouse_pool_weights_the_warehouse_crowd() -> None:
    from rl_from_clone import warehouse_instances
    from warm_start import POOLS, make_env

    assert set(POOLS) == {"crowd", "warehouse", "rooms", "doorways", "mixed"}
    warehouse_share = {}
    for name, pool in POOLS.items():
        venv, warehouse = make_env(0, pool=name), warehouse_instances(name)
        assert venv.num_envs == sum(agents for _, _, agents, _ in pool)
        assert [venv.envs[index].max_episode_steps for index in warehouse] == [512] * len(warehouse)
        warehouse_share[name] = sum(pool[index][2] for index in warehouse) / venv.num_envs
    assert warehouse_share["warehouse"] > 0.5 > warehouse_share["crowd"]
    assert warehouse_share["mixed"] > warehouse_share["doorways"] and warehouse_share["mixed"] > 0.9 * warehouse_share["rooms"]
    with pytest.raises(ValueError, match="pool 'maze'"):
        make_env(0, pool="maze")


@pytest.mark.parametrize("pool, room_instances", [("rooms", 3), ("doorways", 5), ("mixed", 5)])
def test_the_room_pools_draw_connected_room_maps_that_are_not_counted_as_the_warehouse(pool: str, room_instances: int) -> None:
    from rl_from_clone import warehouse_instances
    from warm_start import POOLS, make_env

    from sb3_sacha.envs import RoomMapSampler, connected_components

    rooms = [index for index, task in enumerate(POOLS[pool]) if isinstance(task[0], RoomMapSampler)]
    assert len(rooms) == room_instances and not set(rooms) & set(warehouse_instances(pool))
    venv = make_env(0, pool=pool)
    venv.reset()
    shapes = set()
    for index in rooms:
        grid = venv.envs[index].instance.grid
        shapes.add(grid.shape)
        assert connected_components(grid).max() == 0 and 0.2 < grid.mean() < 0.8
    assert len(shapes) == len({task[0].map_size for task in POOLS[pool] if isinstance(task[0], RoomMapSampler)})


def test_planted_pairs_start_every_instance_of_the_pool_with_pairs_face_to_face() -> None:
    from warm_start import POOLS, make_env

    from sb3_sacha.envs.jams import narrow_cells

    venv = make_env(0, pool="mixed", planted_pairs=2)
    venv.reset()
    for index in range(len(POOLS["mixed"])):
        instance = venv.envs[index].instance
        starts, narrow = instance.starts, narrow_cells(instance.grid)
        assert all(narrow[tuple(starts[k])] and np.abs(starts[k] - starts[k + 1]).sum() == 1 for k in (0, 2))
    uniform = make_env(0, pool="mixed")
    assert all(uniform.envs[index].instance_sampler is None for index in range(len(POOLS["mixed"])))


def test_a_sitting_may_resume_on_a_pool_of_another_size(tmp_path: Path) -> None:
    model = small_model()
    model.learn(30)
    model.save(tmp_path / "m.zip")
    bigger = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=3, map_size=6, density=0.1, max_episode_steps=8)] * 2)
    resumed = SACHA.load(tmp_path / "m.zip", env=bigger)
    resumed.learn(30, reset_num_timesteps=False)
    assert resumed.n_envs == 6 and resumed.num_timesteps >= 60 and resumed._n_updates > model._n_updates


def test_a_resumed_sitting_refills_the_replay_buffer_with_its_own_rows_before_any_gradient_step(tmp_path: Path) -> None:
    from sittings import RefillFirst
    from stable_baselines3.common.callbacks import BaseCallback

    class Updates(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.seen: list[tuple[int, int]] = []

        def _on_step(self) -> bool:
            self.seen.append((self.model.replay_buffer.size() * self.model.n_envs, self.model._n_updates))
            return True

    model = small_model()
    model.learn(40)
    model.save(tmp_path / "m.zip")
    resumed = SACHA.load(tmp_path / "m.zip", env=model.get_env())
    before, updates = resumed._n_updates, Updates()
    resumed.learn(60, callback=[RefillFirst(30), updates], reset_num_timesteps=False)
    assert all(done == before for rows, done in updates.seen if rows < 30)  # no gradient step on fewer rows
    assert resumed._n_updates > before and resumed.gradient_steps == model.gradient_steps
    untouched = SACHA.load(tmp_path / "m.zip", env=model.get_env())
    untouched.learn(4, callback=RefillFirst(0), reset_num_timesteps=False)
    assert untouched._n_updates > before  # 0 rows: SB3's behaviour, a gradient step at once


def test_a_sittings_heuristic_norm_is_the_given_one_else_the_checkpoints_else_the_starting_models(tmp_path: Path) -> None:
    from sittings import sitting_heuristic_norm

    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=2, map_size=6, density=0.1, max_episode_steps=8,
                                            heuristic_norm="relative_distance")])
    model = SACHA("AttnPolicy", venv, buffer_size=100, seed=0, policy_kwargs={"features_extractor_kwargs": SMALL})
    model.save(tmp_path / "m.zip")
    out = tmp_path / "run"
    out.mkdir()
    assert sitting_heuristic_norm(None, out, None) == "relative"  # a new actor
    assert sitting_heuristic_norm(None, out, tmp_path / "m.zip") == "relative_distance"  # a first sitting from a model
    assert sitting_heuristic_norm("global", out, tmp_path / "m.zip") == "global"  # named: the load then checks it
    small_model().save(out / "checkpoint.zip")  # a resumed sitting: its own checkpoint's (relative) wins
    assert sitting_heuristic_norm(None, out, tmp_path / "m.zip") == "relative"


def test_the_warm_starts_preset_sets_a_new_actors_widths_and_a_continued_model_keeps_its_own(tmp_path: Path) -> None:
    from warm_start import check_preset, new_actor_kwargs

    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=2, map_size=6, density=0.1, max_episode_steps=8)])
    wide = SACHA("AttnPolicy", venv, buffer_size=100, seed=0, policy_kwargs=new_actor_kwargs("paper"))
    narrow = SACHA("AttnPolicy", venv, buffer_size=100, seed=0, policy_kwargs=new_actor_kwargs(None))
    assert (wide.policy.preset, narrow.policy.preset) == ("paper", "compact")
    assert wide.policy.features_extractor_kwargs["channels"] == 128 > narrow.policy.features_extractor_kwargs["channels"]
    assert wide.policy.features_extractor_kwargs["slot_memory"] == "own_slot"  # the shipped models' memory, both widths
    assert sum(p.numel() for p in wide.policy.parameters()) > 4 * sum(p.numel() for p in narrow.policy.parameters())
    narrow.save(tmp_path / "m.zip")
    resumed = SACHA.load(tmp_path / "m.zip", env=venv)
    assert check_preset(None, None, resumed) is None and check_preset("compact", None, resumed) is None
    assert "'compact' widths" in check_preset("paper", None, resumed)
    assert "--init" in check_preset("paper", "sacha", None)
    assert check_preset("paper", None, None) is None  # a new actor takes any preset
