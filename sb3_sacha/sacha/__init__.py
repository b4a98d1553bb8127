"""SACHA and SACHA(C): the algorithm and its policies."""

from sb3_sacha.sacha.policies import AttnCommPolicy, AttnPolicy, HeuristicAttentionExtractor, SACHAPolicy
from sb3_sacha.sacha.sacha import SACHA
from sb3_sacha.sacha.safe_load import ModelFileError, ModelNotFoundError, UnsafeModelError

__all__ = ["SACHA", "AttnCommPolicy", "AttnPolicy", "HeuristicAttentionExtractor", "ModelFileError", "ModelNotFoundError",
           "SACHAPolicy", "UnsafeModelError"]
