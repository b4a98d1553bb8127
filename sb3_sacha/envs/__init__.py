"""Partially observable MAPF environments: maps, instances, the multi-agent env and the agent-row vector envs.

``AgentVecEnv`` is the SB3 ``VecEnv`` and ``AgentGymVectorEnv`` the gymnasium ``VectorEnv`` over the same agent rows
(``RowLayout``); ``InstanceView`` is the live state of one instance that privileged readers (baselines) use.
"""

from sb3_sacha.envs.config import ACTION_NAMES, N_ACTIONS, RewardConfig
from sb3_sacha.envs.curriculum_vec_env import CurriculumVecEnv
from sb3_sacha.envs.engine import GridBatch, Instance, make_instance
from sb3_sacha.envs.episodes import EpisodeRules
from sb3_sacha.envs.gym_vector import AgentGymVectorEnv
from sb3_sacha.envs.heuristics import shortest_path_distances
from sb3_sacha.envs.instances import connected_components, sample_instance, validate_instance
from sb3_sacha.envs.jams import PlantedSwaps, narrow_cells
from sb3_sacha.envs.layout import RowLayout
from sb3_sacha.envs.maps import load_map, load_scen, random_grid, read_scen, sample_density, save_map
from sb3_sacha.envs.pomapf import POMAPFEnv
from sb3_sacha.envs.registration import (
    CURRICULUM_ENV_ID,
    MOVINGAI_ENV_ID,
    RANDOM_ENV_ID,
    make_curriculum_task_env,
    make_mapf_vec_env,
    make_movingai_pomapf,
    make_pomapf,
    make_random_pomapf,
    register_envs,
)
from sb3_sacha.envs.samplers import RandomGridSampler, RoomMapSampler
from sb3_sacha.envs.scenarios import generate_scenarios, save_scen
from sb3_sacha.envs.vec_env import AgentVecEnv
from sb3_sacha.envs.view import InstanceView

__all__ = [
    "ACTION_NAMES",
    "AgentGymVectorEnv",
    "AgentVecEnv",
    "CURRICULUM_ENV_ID",
    "CurriculumVecEnv",
    "EpisodeRules",
    "GridBatch",
    "Instance",
    "InstanceView",
    "MOVINGAI_ENV_ID",
    "N_ACTIONS",
    "POMAPFEnv",
    "PlantedSwaps",
    "RANDOM_ENV_ID",
    "RandomGridSampler",
    "RoomMapSampler",
    "RewardConfig",
    "RowLayout",
    "connected_components",
    "generate_scenarios",
    "load_map",
    "load_scen",
    "make_curriculum_task_env",
    "make_instance",
    "make_mapf_vec_env",
    "make_movingai_pomapf",
    "make_pomapf",
    "make_random_pomapf",
    "narrow_cells",
    "random_grid",
    "read_scen",
    "register_envs",
    "sample_density",
    "sample_instance",
    "save_map",
    "save_scen",
    "shortest_path_distances",
    "validate_instance",
]
