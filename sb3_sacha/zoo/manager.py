"""rl_zoo3's ``ExperimentManager`` for SACHA, and the patches that make rl_zoo3's train/enjoy scripts use it."""

from __future__ import annotations

import contextlib
import shutil
import sys
import types
from collections.abc import Iterator
from pathlib import Path
from typing import Any, cast

from gymnasium import spaces
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from sb3_sacha.common.callbacks import EpisodeMetricsCallback, ResumableCheckpointCallback, checkpoint_replay_buffer
from sb3_sacha.envs.registration import CURRICULUM_ENV_ID
from sb3_sacha.sacha import SACHA
from sb3_sacha.sacha.sacha import _heuristic_norm_of, same_row_observation
from sb3_sacha.zoo.config import ZooConfigError, check_hyperparams, read_config
from sb3_sacha.zoo.envs import EVAL_ENV_SEED_OFFSET, create_test_env, make_agent_vec_env, make_train_env
from sb3_sacha.zoo.registry import SACHA_ALGOS, register_zoo

CURRICULUM_CALLBACK = "sb3_sacha.common.callbacks.CurriculumCallback"


def _with_curriculum_callback(callback: Any) -> list[Any]:
    callbacks = [] if callback is None else list(callback) if isinstance(callback, list) else [callback]
    names = [next(iter(c)) if isinstance(c, dict) else c for c in callbacks]
    if not any(isinstance(name, str) and name.endswith("CurriculumCallback") for name in names):
        callbacks.append(CURRICULUM_CALLBACK)
    return callbacks


class SACHAExperimentManager(ExperimentManager):
    """rl_zoo3's ExperimentManager with SACHA's environments.

    * ``n_envs`` of a config is the number of MAPF instances; the VecEnv is an AgentVecEnv (a CurriculumVecEnv for
      ``POMAPF-Curriculum-v0``, whose rows come from ``env_kwargs.num_rows``) and rl-zoo's per-step frequencies
      (``--save-freq``, ``--eval-freq``, Optuna's evaluations) are divided by its rows, the agents.
    * Config entries are checked before anything is built (:class:`ZooConfigError`), by key and by a dry
      construction of the model.
    * Checkpoints (:class:`~sb3_sacha.common.callbacks.ResumableCheckpointCallback`: complete or absent, the newest
      replay buffer kept) hold the replay buffer with ``--save-replay-buffer``; ``-i`` from a checkpoint loads its
      buffer and continues ``num_timesteps`` (and, through the saved model, the curriculum).
    * :class:`~sb3_sacha.common.callbacks.EpisodeMetricsCallback` records the MAPF metrics.
    """

    def __init__(self, args: Any, algo: str, env_id: str, *more: Any, **kwargs: Any) -> None:
        if algo not in SACHA_ALGOS:
            raise ZooConfigError(f"--algo {algo!r}: the SACHA zoo trains {', '.join(SACHA_ALGOS)}")
        super().__init__(args, algo, env_id, *more, **kwargs)
        self.n_instances = 1

    @property
    def env_id(self) -> str:
        return self.env_name.gym_id

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        if self.config.endswith((".yml", ".yaml")):
            read_config(self.config)
        try:
            return super().read_hyperparameters()
        except ValueError as error:
            raise ZooConfigError(str(error)) from error

    def _preprocess_hyperparams(self, hyperparams: dict[str, Any]) -> tuple[dict[str, Any], None, list[BaseCallback], None]:
        where = f"{self.config} [{self.env_id}]"
        check_hyperparams(hyperparams, where, n_timesteps_given=self.n_timesteps > 0)
        if self.env_id == CURRICULUM_ENV_ID:
            if hyperparams.get("n_envs", 1) != 1:
                raise ZooConfigError(f"{where}: n_envs must be 1: the curriculum sets its rows with env_kwargs.num_rows")
            hyperparams["callback"] = _with_curriculum_callback(hyperparams.get("callback"))
        try:
            processed, _, callbacks, _ = super()._preprocess_hyperparams(hyperparams)
        except (TypeError, ValueError, ImportError, AttributeError) as error:
            raise ZooConfigError(f"{where}: {error}") from error
        self.n_instances = self.n_envs
        if self._eval_env_kwargs_args is None:  # evaluate on the training task (rl-zoo would use the id's defaults)
            self.eval_env_kwargs = self.env_kwargs
        env = make_train_env(self.env_id, self.n_instances, self.env_kwargs, seed=None)
        try:
            SACHA(env=env, device="cpu", **{**processed, "buffer_size": 2 * env.num_envs})
        except (TypeError, ValueError, KeyError) as error:
            raise ZooConfigError(f"{where}: {error}") from error
        else:
            if self.continue_training:  # rl-zoo passes these to load, except the policy and its keywords
                self._check_trained_agent(env, [key for key in processed if key not in ("policy", "policy_kwargs")])
        finally:
            env.close()
        self.n_envs = env.num_envs
        return processed, None, callbacks, None

    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        """Training: the config's ``n_envs`` instances (``n_envs`` here is rl-zoo's row count); eval: ``n_envs``."""
        if eval_env:
            seed = None if self.seed is None else self.seed + EVAL_ENV_SEED_OFFSET
            return VecMonitor(make_agent_vec_env(self.env_id, n_envs, self.eval_env_kwargs, seed))
        env = make_train_env(self.env_id, self.n_instances, self.env_kwargs, self.seed)
        if self.env_id == CURRICULUM_ENV_ID:
            return env  # a monitor would count the episodes cut between layouts
        return VecMonitor(env, None if no_log else self.save_path)

    def create_callbacks(self) -> None:
        super().create_callbacks()
        for k, callback in enumerate(self.callbacks):
            if type(callback) is CheckpointCallback:  # rl-zoo's --save-freq one
                self.callbacks[k] = ResumableCheckpointCallback(callback.save_freq, callback.save_path, callback.name_prefix,
                                                                self.save_replay_buffer, verbose=callback.verbose)
        self.callbacks.append(EpisodeMetricsCallback())

    def _check_trained_agent(self, env: VecEnv, hyperparams: list[str]) -> None:
        """``-i``: a SACHA zip the safe loader can load, on this environment; checked before rl-zoo makes the run's
        folder (ZooConfigError naming the file otherwise). The config's hyperparameters replace their fields."""
        from sb3_sacha.sacha.safe_load import ModelFileError, check_model_file

        try:
            info = check_model_file(self.trained_agent, provided=hyperparams)
        except ModelFileError as error:
            raise ZooConfigError(f"-i: {error}") from None
        stored = info.observation_space
        if not same_row_observation(stored, env.observation_space):
            stored_fov = stored["fov"] if isinstance(stored, spaces.Dict) and "fov" in stored.spaces else stored
            raise ZooConfigError(f"-i {self.trained_agent}: the model's observation ({stored_fov}) differs from the "
                                 f"environment's ({cast(spaces.Dict, env.observation_space)['fov']})")
        trained = info.data.get("heuristic_norm")
        given = _heuristic_norm_of(env)
        if trained is not None and given is not None and trained != given:
            raise ZooConfigError(f"-i {self.trained_agent}: the model was trained with heuristic_norm={trained!r}, the "
                                 f"environment uses {given!r}")

    def _discard_empty_run(self) -> None:
        """Remove the run's folder when it holds no model yet (a failed -i leaves nothing that enjoy would pick)."""
        folder = Path(getattr(self, "save_path", "") or "")
        if str(folder) and folder.is_dir() and not any(folder.rglob("*.zip")):
            shutil.rmtree(folder, ignore_errors=True)

    def _load_pretrained_agent(self, hyperparams: dict[str, Any], env: VecEnv) -> BaseAlgorithm:
        try:
            model = super()._load_pretrained_agent(hyperparams, env)
        except (ValueError, KeyError, RuntimeError, OSError) as error:
            self._discard_empty_run()
            message = str(error).splitlines()[0] if str(error) else type(error).__name__
            raise ZooConfigError(f"-i {self.trained_agent}: cannot continue from this model ({message})") from None
        buffer = checkpoint_replay_buffer(self.trained_agent)
        if buffer is not None:
            print(f"Loading the checkpoint's replay buffer {buffer}")
            model.load_replay_buffer(buffer)  # type: ignore[attr-defined]
        return model

    def learn(self, model: BaseAlgorithm) -> None:
        """As rl_zoo3's, but continuing ``num_timesteps`` when training continues from ``-i``."""
        kwargs: dict[str, Any] = {}
        if self.log_interval > -1:
            kwargs["log_interval"] = self.log_interval
        elif self.log_interval < -1:
            kwargs["log_interval"] = None
        if self.callbacks:
            kwargs["callback"] = self.callbacks
        try:
            model.learn(self.n_timesteps, reset_num_timesteps=not self.continue_training, **kwargs)
        except KeyboardInterrupt:
            pass
        finally:
            if self.callbacks:
                self.callbacks[0].on_training_end()
            if model.env is not None:
                model.env.close()


def _import_enjoy() -> Any:
    """``rl_zoo3.enjoy``; without ``requests`` (needed only to download agents from the hub) its hub module is
    replaced by one whose ``download_from_hub`` explains that."""
    try:
        import rl_zoo3.load_from_hub  # noqa: F401
    except ModuleNotFoundError as error:
        missing = error.name

        def download_from_hub(*args: Any, **kwargs: Any) -> None:
            raise ZooConfigError(f"downloading agents from the Hugging Face hub needs the {missing!r} package; "
                                 "pass -f with the folder of your trained agents")

        stub = types.ModuleType("rl_zoo3.load_from_hub")
        stub.download_from_hub = download_from_hub  # type: ignore[attr-defined]
        sys.modules["rl_zoo3.load_from_hub"] = stub
    import rl_zoo3.enjoy

    return rl_zoo3.enjoy


@contextlib.contextmanager
def _patched(module: Any, name: str, value: Any) -> Iterator[None]:
    saved = getattr(module, name)
    setattr(module, name, value)
    try:
        yield
    finally:
        setattr(module, name, saved)


@contextlib.contextmanager
def train_patches() -> Iterator[Any]:
    """Register SACHA with rl_zoo3 and make ``rl_zoo3.train.train`` use :class:`SACHAExperimentManager`."""
    import rl_zoo3.train

    register_zoo()
    with _patched(rl_zoo3.train, "ExperimentManager", SACHAExperimentManager):
        yield rl_zoo3.train.train


def _checked_model_path(get_model_path: Any) -> Any:
    """rl-zoo's ``get_model_path`` whose failures (no such run folder, no model in it) are ZooConfigErrors."""

    def model_path(*args: Any, **kwargs: Any) -> Any:
        try:
            return get_model_path(*args, **kwargs)
        except (AssertionError, ValueError) as error:
            raise ZooConfigError(str(error).splitlines()[0] if str(error) else "no model found") from None

    return model_path


@contextlib.contextmanager
def enjoy_patches() -> Iterator[Any]:
    """Register SACHA with rl_zoo3 and make ``rl_zoo3.enjoy.enjoy`` build MAPF envs (and report a missing run or model
    in one line)."""
    enjoy = _import_enjoy()
    register_zoo()
    with _patched(enjoy, "create_test_env", create_test_env), \
            _patched(enjoy, "get_model_path", _checked_model_path(enjoy.get_model_path)):
        yield enjoy.enjoy


__all__ = ["SACHAExperimentManager", "enjoy_patches", "train_patches"]
