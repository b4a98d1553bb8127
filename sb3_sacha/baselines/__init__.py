"""Scripted baselines: policies with an SB3-style ``predict`` that a learned policy must beat."""

from sb3_sacha.baselines.greedy import GreedyPolicy, greedy_actions

__all__ = ["GreedyPolicy", "greedy_actions"]
