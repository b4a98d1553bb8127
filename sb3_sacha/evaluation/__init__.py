"""Evaluation: the paper's benchmark protocol (Section VI-C), environment-independent metrics, solution files and
reports beside the paper's Table II. The command lines are ``sb3-sacha benchmark`` and ``sb3-sacha render``."""

from sb3_sacha.evaluation.metrics import EpisodeMetrics, Violation, aggregate, judge_paths, pad_paths, validate_paths
from sb3_sacha.evaluation.paper import PAPER_AGENTS, PAPER_MAPS, PAPER_METHODS, paper_avg_step, paper_max_steps
from sb3_sacha.evaluation.policies import ActiveRowsModel, PolicySource, resolve_policy
from sb3_sacha.evaluation.report import format_table, plot_results
from sb3_sacha.evaluation.runner import (
    EnvSettings,
    Setting,
    check_settings,
    rollout,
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
    "EpisodeMetrics",
    "PolicySource",
    "Setting",
    "Violation",
    "aggregate",
    "check_settings",
    "format_table",
    "judge_paths",
    "make_solution",
    "pad_paths",
    "paper_avg_step",
    "paper_max_steps",
    "plot_results",
    "read_solution",
    "resolve_policy",
    "rollout",
    "run_setting",
    "run_settings",
    "setting_seed",
    "solution_filename",
    "trim_paths",
    "validate_paths",
]
