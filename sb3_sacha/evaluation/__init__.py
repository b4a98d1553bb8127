"""Evaluation: the paper's benchmark protocol (Section VI-C), environment-independent metrics, solution files and
reports beside the paper's Table II, and the one rollout loop (:mod:`~sb3_sacha.evaluation.rollouts`) that the
benchmark, the demo and the renderer play their episodes with. The command lines are ``sb3-sacha benchmark`` and
``sb3-sacha render`` (:mod:`sb3_sacha.cli`)."""

from sb3_sacha.evaluation.metrics import EpisodeMetrics, Violation, aggregate, judge_paths, pad_paths, validate_paths
from sb3_sacha.evaluation.paper import PAPER_AGENTS, PAPER_MAPS, PAPER_METHODS, paper_avg_step, paper_max_steps
from sb3_sacha.evaluation.policies import ActiveRowsModel, PolicySource, resolve_policy
from sb3_sacha.evaluation.report import format_table, plot_results
from sb3_sacha.evaluation.rollouts import Episode, bind_policy, render_episode, rollout, run_episode
from sb3_sacha.evaluation.runner import (
    EnvSettings,
    Setting,
    check_settings,
    run_setting,
    run_settings,
    setting_seed,
)
from sb3_sacha.evaluation.solutions import make_solution, read_solution, solution_filename, trim_paths

__all__ = [
    "PAPER_AGENTS",
    "PAPER_MAPS",
    "PAPER_METHODS",
    "ActiveRowsModel",
    "EnvSettings",
    "Episode",
    "EpisodeMetrics",
    "PolicySource",
    "Setting",
    "Violation",
    "aggregate",
    "bind_policy",
    "check_settings",
    "format_table",
    "judge_paths",
    "make_solution",
    "pad_paths",
    "paper_avg_step",
    "paper_max_steps",
    "plot_results",
    "read_solution",
    "render_episode",
    "resolve_policy",
    "rollout",
    "run_episode",
    "run_setting",
    "run_settings",
    "setting_seed",
    "solution_filename",
    "trim_paths",
    "validate_paths",
]
