"""Register SACHA with rl_zoo3: its ``ALGOS`` table and its Optuna hyperparameter sampler / converter."""

from __future__ import annotations

from typing import Any

import optuna

from sb3_sacha.envs.registration import register_envs
from sb3_sacha.sacha import SACHA

#: rl-zoo algorithm names: SACHA ("AttnPolicy") and SACHA(C) ("AttnCommPolicy", set by its config)
SACHA_ALGOS = ("sacha", "sacha_c")


def sample_sacha_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """Optuna search space of SACHA (rl-zoo's sampler signature); ``batch_size`` counts agent rows."""
    params: dict[str, Any] = {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 1e-3, log=True),
        "batch_size_pow": trial.suggest_int("batch_size_pow", 7, 10),
        "tau": trial.suggest_float("tau", 0.001, 0.02, log=True),
        "gradient_steps": trial.suggest_int("gradient_steps", 1, 2),
        "ent_coef_init": trial.suggest_float("ent_coef_init", 0.01, 0.2, log=True),
        "actor_loss": trial.suggest_categorical("actor_loss", ["expected", "counterfactual", "forward_kl"]),
    }
    trial.set_user_attr("batch_size", 2 ** params["batch_size_pow"])
    return convert_sacha_params(params)


def convert_sacha_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """Trial parameters -> SACHA keywords (rl-zoo's converter signature, used by ``--trial-id``)."""
    hyperparams = dict(sampled_params)
    if "batch_size_pow" in hyperparams:
        hyperparams["batch_size"] = 2 ** hyperparams.pop("batch_size_pow")
    if "ent_coef_init" in hyperparams:
        hyperparams["ent_coef"] = f"auto_{hyperparams.pop('ent_coef_init')}"
    return hyperparams


def register_zoo() -> None:
    """Add ``sacha`` and ``sacha_c`` to rl_zoo3's algorithms and hyperparameter samplers (idempotent)."""
    from rl_zoo3 import hyperparams_opt, utils

    register_envs()  # POMAPF-v0, POMAPF-MovingAI-v0 and POMAPF-Curriculum-v0 (done on import of sb3_sacha too)
    for name in SACHA_ALGOS:
        utils.ALGOS[name] = SACHA
        hyperparams_opt.HYPERPARAMS_SAMPLER[name] = sample_sacha_params
        hyperparams_opt.HYPERPARAMS_CONVERTER[name] = convert_sacha_params


__all__ = ["SACHA_ALGOS", "convert_sacha_params", "register_zoo", "sample_sacha_params"]
