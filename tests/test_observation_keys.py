"""The observation keys ``instance_start`` and ``neighbor_agents``, formerly ``group`` and ``neighbors``: model files
saved with the former names load on every path with today's names, and predict on today's observations."""

from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.save_util import data_to_json

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.common.buffers import _ObservationStore
from sb3_sacha.common.type_aliases import LEGACY_OBSERVATION_KEYS, rename_legacy_observation_keys
from sb3_sacha.envs import make_pomapf
from sb3_sacha.pretrained import pretrained_path
from sb3_sacha.sacha.safe_load import check_model_file

SMALL = {"features_extractor_kwargs": {"features_dim": 16, "channels": 4, "num_heads": 2}}
NEW_KEYS = {"fov", "instance_start", "neighbor_agents", "neighbor_rows", "position", "slot_mask"}


def tiny_venv(num_envs: int = 2, **kwargs) -> AgentVecEnv:
    return AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=3, map_size=8, density=0.1, max_episode_steps=16,
                                            **kwargs) for _ in range(num_envs)])


def with_former_keys(space: spaces.Dict) -> spaces.Dict:
    """``space`` as a file saved before the rename holds it."""
    today = {new: old for old, new in LEGACY_OBSERVATION_KEYS.items()}
    return spaces.Dict({today.get(key, key): value for key, value in space.spaces.items()})


@pytest.fixture(scope="module")
def old_file(tmp_path_factory) -> tuple[Path, SACHA]:
    """A small model saved, then given the former key names in its ``data`` (JSON text and pickle alike)."""
    root = tmp_path_factory.mktemp("old-keys")
    model = SACHA("AttnPolicy", tiny_venv(), buffer_size=100, seed=0, policy_kwargs=SMALL)
    model.save(root / "new.zip")
    with zipfile.ZipFile(root / "new.zip") as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    data["observation_space"] = json.loads(data_to_json({"observation_space": with_former_keys(model.observation_space)}))[
        "observation_space"]
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(root / "old.zip", "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    assert "'group'" in data["observation_space"]["spaces"] and "'neighbors'" in data["observation_space"]["spaces"]
    return root / "old.zip", model


def test_the_renaming_maps_the_former_keys_and_leaves_other_spaces_alone() -> None:
    space = tiny_venv().observation_space
    assert set(space.spaces) == NEW_KEYS
    renamed = rename_legacy_observation_keys(with_former_keys(space))
    assert renamed == space and list(renamed.spaces) == list(space.spaces)
    assert rename_legacy_observation_keys(space) is space
    box = spaces.Box(0, 1, shape=(2,))
    assert rename_legacy_observation_keys(box) is box and rename_legacy_observation_keys(None) is None


@pytest.mark.parametrize("trusted", [False, True])
@pytest.mark.parametrize("with_env", [False, True])
def test_a_file_with_the_former_keys_loads_and_predicts_on_todays_observations(old_file, trusted: bool,
                                                                               with_env: bool) -> None:
    path, original = old_file
    venv = tiny_venv(num_envs=3)
    model = SACHA.load(path, env=venv if with_env else None, trusted=trusted)
    assert set(model.observation_space.spaces) == NEW_KEYS
    if with_env:
        assert model.observation_space is venv.observation_space
    obs = venv.reset()
    actions, state = model.predict(obs, deterministic=True)
    expected, _ = original.predict(obs, deterministic=True)
    assert actions.shape == (9,) and state.shape[0] == 9
    np.testing.assert_array_equal(actions, expected)


def test_the_file_check_reads_the_former_keys_as_todays(old_file) -> None:
    path, _ = old_file
    assert set(check_model_file(path).observation_space.spaces) == NEW_KEYS


@pytest.mark.parametrize("name", ["sacha", "sacha_c"])
@pytest.mark.parametrize("trusted", [False, True])
def test_the_shipped_models_load_with_todays_keys(name: str, trusted: bool) -> None:
    venv = tiny_venv(heuristic_norm=SACHA.load(pretrained_path(name)).heuristic_norm)
    for env in (None, venv):
        model = SACHA.load(pretrained_path(name), env=env, trusted=trusted)
        assert set(model.observation_space.spaces) == NEW_KEYS
        actions, _ = model.predict(venv.reset(), deterministic=True)
        assert actions.shape == (6,)


def test_an_observation_with_a_former_key_is_refused_naming_the_missing_one(old_file) -> None:
    _, model = old_file
    venv = tiny_venv()
    obs = venv.reset()
    old = {("group" if key == "instance_start" else key): value for key, value in obs.items()}
    with pytest.raises(ValueError, match=r"observation lacks key\(s\) 'instance_start': expected fov, neighbor_rows, "
                                         r"instance_start, position .* \('group' is 'instance_start''s former name\)"):
        model.predict(old)
    agents = {key: obs[key][:3] for key in ("fov", "slot_mask")} | {"neighbors": obs["neighbor_agents"][:3]}
    with pytest.raises(ValueError, match=r"lacks key\(s\) 'neighbor_agents'.*'neighbors' is 'neighbor_agents''s former"):
        model.predict(agents)


def test_a_replay_store_pickled_before_the_rename_unpickles_with_todays_name() -> None:
    store = _ObservationStore(4, 3, 3, 5)
    store.instance_start[:] = 7
    store.__dict__["group"] = store.__dict__.pop("instance_start")
    restored = pickle.loads(pickle.dumps(store))
    assert "group" not in vars(restored) and (restored.instance_start == 7).all()
