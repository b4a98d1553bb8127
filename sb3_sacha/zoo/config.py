"""rl-zoo hyperparameter files for SACHA: where they live and how an entry is checked before training starts."""

from __future__ import annotations

import difflib
import inspect
from functools import cache
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import yaml

from sb3_sacha.common.validation import check_positive_int
from sb3_sacha.sacha import SACHA

#: the default configs (sacha.yml, sacha_c.yml): the package's own copy, so that they are there after any install,
#: editable or not. The repository's top-level zoo_configs/ holds the same files for reading and for ``-conf``;
#: tests/test_package_data.py checks that the two folders are identical.
CONFIG_DIR = Path(__file__).resolve().parents[1] / "data" / "zoo_configs"
#: rl-zoo's own keys that SACHA supports
ZOO_KEYS = frozenset({"n_timesteps", "n_envs", "policy", "env_kwargs", "callback"})
#: rl-zoo keys that cannot work with an AgentVecEnv, and why
UNSUPPORTED_KEYS = {
    "normalize": "VecNormalize would mix the agent rows' statistics with the instance layout",
    "frame_stack": "the GRU memory of the policy replaces frame stacking",
    "env_wrapper": "AgentVecEnv steps POMAPFEnv instances itself and cannot wrap them",
    "vec_env_wrapper": "the zoo builds the AgentVecEnv itself",
    "monitor_kwargs": "AgentVecEnv writes the episode information itself",
    "noise_type": "SACHA has discrete actions",
    "noise_std": "SACHA has discrete actions",
}
#: SACHA keywords rl-zoo sets from its command line (-tb, --seed, --verbose, --device)
CLI_KEYS = frozenset({"self", "env", "tensorboard_log", "verbose", "seed", "device", "_init_setup_model"})


class ZooConfigError(ValueError):
    """A config entry, env id or command-line choice the SACHA zoo cannot run."""


@cache
def sacha_keys() -> frozenset[str]:
    """Keywords of ``SACHA.__init__`` a config may set."""
    return frozenset(inspect.signature(SACHA.__init__).parameters) - CLI_KEYS


def default_config(algo: str) -> Path:
    """``<algo>.yml`` of the shipped configs (``sb3_sacha/data/zoo_configs``, the same as the top-level ``zoo_configs/``)."""
    return CONFIG_DIR / f"{algo}.yml"


def _suggest(key: str, known: set[str]) -> str:
    close = difflib.get_close_matches(key, sorted(known), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_hyperparams(hyperparams: Any, where: str, n_timesteps_given: bool = False) -> None:
    """Check one raw config entry: its keys against SACHA's signature and rl-zoo's keys, and the zoo keys' values."""
    if not isinstance(hyperparams, dict):
        raise ZooConfigError(f"{where}: an entry must be a mapping of hyperparameters, got {type(hyperparams).__name__}")
    known = set(ZOO_KEYS | sacha_keys())
    for key in hyperparams:
        if key in UNSUPPORTED_KEYS:
            raise ZooConfigError(f"{where}: {key!r} is not supported: {UNSUPPORTED_KEYS[key]}")
        if key in CLI_KEYS:
            raise ZooConfigError(f"{where}: {key!r} comes from the command line, not from the config")
        if key not in known:
            raise ZooConfigError(f"{where}: unknown key {key!r}{_suggest(key, known)}; allowed: {', '.join(sorted(known))}")
    if "policy" not in hyperparams:
        raise ZooConfigError(f"{where}: 'policy' is required ({' or '.join(SACHA.policy_aliases)})")
    policy = hyperparams["policy"]
    if not isinstance(policy, str) or (policy not in SACHA.policy_aliases and "." not in policy):
        raise ZooConfigError(f"{where}: policy must be one of {sorted(SACHA.policy_aliases)} or a dotted class path, "
                             f"got {policy!r}")
    if "n_timesteps" not in hyperparams and not n_timesteps_given:
        raise ZooConfigError(f"{where}: 'n_timesteps' is required (or pass -n)")
    if "n_timesteps" in hyperparams:
        steps = hyperparams["n_timesteps"]
        if isinstance(steps, bool) or not isinstance(steps, (int, float)) or steps <= 0 or int(steps) != steps:
            raise ZooConfigError(f"{where}: n_timesteps must be a positive whole number (YAML: 1000000 or !!float 1e6), "
                                 f"got {steps!r}")
    for key in ("n_envs", "buffer_size", "batch_size", "gradient_steps", "target_update_interval"):
        if key in hyperparams:
            check_positive_int(f"{where}: {key}", hyperparams[key], ZooConfigError)
    if "env_kwargs" in hyperparams and not isinstance(hyperparams["env_kwargs"], dict):
        raise ZooConfigError(f"{where}: env_kwargs must be a mapping, got {hyperparams['env_kwargs']!r}")


def check_env_ids(config: dict[str, Any], path: str | Path) -> None:
    """Every top-level key of a config file must be a registered gymnasium id (or rl-zoo's ``default``)."""
    for env_id in config:
        if env_id != "default" and env_id not in gym.registry:
            mapf = sorted(i for i in gym.registry if i.startswith("POMAPF"))
            raise ZooConfigError(f"{path}: unknown environment id {env_id!r}{_suggest(env_id, set(gym.registry))}; "
                                 f"registered MAPF ids: {', '.join(mapf)}")


def read_config(path: str | Path) -> dict[str, Any]:
    """Load a YAML config file and check its env ids."""
    path = Path(path)
    if not path.is_file():
        raise ZooConfigError(f"config file {path} not found")
    try:
        config = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise ZooConfigError(f"{path}: not valid YAML: {error}") from error
    if not isinstance(config, dict):
        raise ZooConfigError(f"{path}: expected a mapping of environment ids to hyperparameters")
    check_env_ids(config, path)
    return config


def load_entry(path: str | Path, env_id: str) -> dict[str, Any]:
    """The checked hyperparameters of ``env_id`` in the config file ``path``."""
    config = read_config(path)
    if env_id not in config and "default" not in config:
        raise ZooConfigError(f"{path}: no entry for {env_id!r}; entries: {', '.join(config)}")
    entry = config.get(env_id, config.get("default"))
    check_hyperparams(entry, f"{path} [{env_id}]")
    return cast(dict[str, Any], entry)


__all__ = ["CLI_KEYS", "CONFIG_DIR", "UNSUPPORTED_KEYS", "ZOO_KEYS", "ZooConfigError", "check_env_ids", "check_hyperparams",
           "default_config", "load_entry", "read_config", "sacha_keys"]
