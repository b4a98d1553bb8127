"""SACHA in rl-baselines3-zoo: ``python -m sb3_sacha.cli.train`` / ``sb3_sacha.cli.enjoy`` run rl_zoo3's own scripts.

``register_zoo()`` adds ``sacha`` and ``sacha_c`` to rl_zoo3's ``ALGOS`` and Optuna samplers;
:class:`SACHAExperimentManager` builds AgentVecEnvs (or the curriculum env) where rl-zoo would call
``make_vec_env``, checks configs first and makes checkpoints resumable. See docs/training.md.
"""

from sb3_sacha.zoo.config import CONFIG_DIR, ZooConfigError, check_hyperparams, default_config, load_entry, read_config
from sb3_sacha.zoo.envs import EnjoyVecEnv, create_test_env, make_agent_vec_env, make_train_env
from sb3_sacha.zoo.manager import SACHAExperimentManager, enjoy_patches, train_patches
from sb3_sacha.zoo.registry import SACHA_ALGOS, convert_sacha_params, register_zoo, sample_sacha_params

__all__ = [
    "CONFIG_DIR",
    "EnjoyVecEnv",
    "SACHAExperimentManager",
    "SACHA_ALGOS",
    "ZooConfigError",
    "check_hyperparams",
    "convert_sacha_params",
    "create_test_env",
    "default_config",
    "enjoy_patches",
    "load_entry",
    "make_agent_vec_env",
    "make_train_env",
    "read_config",
    "register_zoo",
    "sample_sacha_params",
    "train_patches",
]
