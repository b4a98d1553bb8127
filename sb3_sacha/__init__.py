"""sb3-sacha: SACHA (Lin & Ma, RA-L 2023) for partially observable MAPF, as a Stable-Baselines3 extension."""

import os

from sb3_sacha.envs import AgentGymVectorEnv, AgentVecEnv, POMAPFEnv, register_envs
from sb3_sacha.pretrained import load_pretrained
from sb3_sacha.sacha import SACHA, AttnCommPolicy, AttnPolicy, HeuristicAttentionExtractor

with open(os.path.join(os.path.dirname(__file__), "version.txt")) as _file_handler:
    __version__ = _file_handler.read().strip()

register_envs()

__all__ = [
    "SACHA",
    "AgentGymVectorEnv",
    "AgentVecEnv",
    "AttnCommPolicy",
    "AttnPolicy",
    "HeuristicAttentionExtractor",
    "POMAPFEnv",
    "__version__",
    "load_pretrained",
]
