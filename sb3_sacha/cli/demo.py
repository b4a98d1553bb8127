"""``sb3-sacha demo``: a shipped, trained SACHA model plans for a MovingAI map, beside PIBT and the greedy baseline.

``sb3-sacha demo`` (or ``make demo``, ``python -m sb3_sacha.cli.demo``) loads the shipped ``sacha`` model, runs it on
a few of the shipped scenarios of den312d with 16 agents (none of which it saw in training), alone and with the
CS-PIBT shield, beside PIBT and the greedy baseline; it prints one row per policy (success rate, average step per
agent, collisions per agent-step) and writes a GIF of one SACHA episode. No training; well under 3 minutes on 2 cores.

``sb3-sacha demo --train`` (``make train-demo``) trains SACHA from scratch for a few minutes on small random maps
instead (:mod:`sb3_sacha.cli.demo_training`), compares it with the greedy baseline on unseen instances, and draws the
learning curve and an episode.
"""

from __future__ import annotations

import argparse
import functools
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from sb3_sacha.cli.demo_training import PROG, check_training_demo, training_demo
from sb3_sacha.cli.options import OneLineParser, UsageError, non_negative_int, run_command, write_or_keep
from sb3_sacha.common.atomic import check_writable
from sb3_sacha.envs.maps import MAPS_PATH_ENV, find_scen_files, load_map, read_scen, resolve_data_file
from sb3_sacha.envs.pictures import check_picture_format, check_picture_size, save_episode
from sb3_sacha.envs.pomapf import POMAPFEnv
from sb3_sacha.evaluation.paper import paper_max_steps
from sb3_sacha.evaluation.policies import PolicySource, resolve_policy
from sb3_sacha.evaluation.rollouts import run_episode
from sb3_sacha.evaluation.runner import EnvSettings, Setting, check_settings, run_setting

__all__ = ["DEMO_POLICIES", "demo_setting", "main", "parse_args", "planning_demo"]

#: rows of the planning demo: label -> (policy, shield)
DEMO_POLICIES: dict[str, tuple[str | None, str | None]] = {
    "SACHA": (None, None),  # None: the --model
    "SACHA + shield": (None, "pibt"),
    "PIBT": ("pibt", None),
    "greedy": ("greedy", None),
}


def _positive(args: argparse.Namespace, names: Sequence[str]) -> None:
    for name in names:
        value = getattr(args, name)
        if value is not None and value < 1:
            raise UsageError(f"--{name.replace('_', '-')} must be >= 1, got {value}")


def _check_writable(option: str, path: Path) -> None:
    """A usage error now, not after the training, when ``path`` cannot be written."""
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise UsageError(f"{option} {path}: the folder {parent} does not exist")
    try:
        check_writable(path, option)
    except ValueError as error:
        raise UsageError(str(error)) from None


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The demo's options, checked (a :class:`~sb3_sacha.cli.options.UsageError` names the first bad one)."""
    parser = OneLineParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--train", action="store_true", help="train SACHA from scratch on small maps instead (minutes)")
    plan = parser.add_argument_group("planning demo (the default)")
    plan.add_argument("--model", default="sacha", help="a shipped model name (sacha, sacha_c) or a model zip (default: sacha)")
    plan.add_argument("--map", default="den312d", help="MovingAI map name (default: den312d)")
    plan.add_argument("--scen-dir", type=Path, help="folder of the map's .scen files (default: the shipped scenarios)")
    plan.add_argument("--scen-files", type=int, default=5, help="scenario files, the first K (default: 5)")
    plan.add_argument("--deterministic", action="store_true", help="SACHA takes the argmax action (default: samples, seeded)")
    train = parser.add_argument_group("training demo (--train)")
    train.add_argument("--policy", choices=("sacha", "greedy"), default="sacha",
                       help="with --train: train SACHA and compare it with greedy (default), or roll out greedy only")
    train.add_argument("--minutes", type=float, default=5.0, help="training time budget")
    train.add_argument("--timesteps", type=int, default=None, help="train this many agent-steps instead of --minutes")
    train.add_argument("--size", type=int, default=8, help="side of the square random maps")
    train.add_argument("--density", type=float, default=0.15, help="obstacle density of the maps")
    train.add_argument("--instances", type=int, default=8, help="training instances (of --agents agents each)")
    train.add_argument("--episodes", type=int, default=20, help="unseen evaluation instances")
    train.add_argument("--curve", default="demo_curve.png", help="PNG of the training success rate over agent-steps")
    train.add_argument("--save", default=None, help="save the trained model to this zip")
    parser.add_argument("--agents", type=int, default=None, help="number of agents (default: 16; 4 with --train)")
    parser.add_argument("--max-steps", type=int, default=None,
                        help="episode step limit (default: the paper's, 256 or 512 on warehouse; 64 with --train)")
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="non-negative seed of the sampled actions, the maps and the instances")
    parser.add_argument("--cell-size", type=int, default=None,
                        help="pixels per cell in the picture (default: 6; 16 with --train)")
    parser.add_argument("--out", default=None,
                        help="picture of an episode: GIF of a SACHA episode (default demo_episode.gif; PNG with --train)")
    args = parser.parse_args(argv)
    _positive(args, ("agents", "max_steps", "instances", "episodes", "cell_size", "scen_files", "size", "timesteps"))
    if not args.minutes > 0:
        raise UsageError(f"--minutes must be positive, got {args.minutes}")
    if not 0.0 <= args.density < 1.0:
        raise UsageError(f"--density must lie in [0, 1), got {args.density}")
    if args.save is not None:
        _check_writable("--save", Path(args.save))
    defaults = {"agents": 4, "max_steps": 64, "cell_size": 16, "out": "demo_episode.png"} if args.train else \
        {"agents": 16, "max_steps": None, "cell_size": 6, "out": "demo_episode.gif"}
    for name, value in defaults.items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    _check_writable("--out", Path(args.out))
    if args.train and args.policy == "sacha":
        _check_writable("--curve", Path(args.curve))
    return args


# ------------------------------------------------------------------ the planning demo (default)
def demo_setting(args: argparse.Namespace) -> Setting:
    """The demo's setting: the first ``--scen-files`` scenarios of ``--map`` with ``--agents`` agents (checked now)."""
    map_path = resolve_data_file(args.map, ".map", MAPS_PATH_ENV)
    name = map_path.stem
    found = find_scen_files(name, args.scen_dir)
    if len(found) < args.scen_files:
        where = f" in {args.scen_dir}" if args.scen_dir else ""
        raise ValueError(f"map {name!r}: {len(found)} scenario file(s){where}, --scen-files asks for {args.scen_files}")
    scen_paths = found[: args.scen_files]
    setting = Setting(name, map_path, args.agents, tuple(scen_paths), args.max_steps or paper_max_steps(name))
    check_settings([setting])  # every instance valid before the first episode
    return setting


def planning_demo(args: argparse.Namespace, setting: Setting, model: PolicySource) -> dict[str, dict[str, Any]]:
    """Run the four demo policies on the demo setting, print the table and draw one SACHA episode.

    :param args: the demo's options
    :param setting: the setting (:func:`demo_setting`)
    :param model: the SACHA model (``--model``)
    :return: the result row of every policy, by label
    """
    mode = "argmax" if args.deterministic else f"sampled, seed {args.seed}"
    print(f"{setting.map_name}, {setting.n_agents} agents, {len(setting.scen_paths)} scenario files "
          f"({setting.scen_paths[0].parent}), {setting.max_steps} steps; SACHA = {args.model} ({mode})", flush=True)
    print(f"{'policy':<16} {'success':>7} {'avg step':>9} {'collisions':>11} {'s/instance':>11}   (collisions per agent-step)")
    table: dict[str, dict[str, Any]] = {}
    norm = model.settle_heuristic_norm(None)  # the environment observes what the model was trained on
    for label, (spec, shield) in DEMO_POLICIES.items():
        source = resolve_policy(spec, shield) if spec else PolicySource(model.spec, model.kind, shield, model.model)
        row = run_setting(setting, source, EnvSettings(heuristic_norm=norm), seed=args.seed,
                          deterministic=args.deterministic or spec is not None)
        table[label] = row
        print(f"{label:<16} {row['success_rate']:>7.2f} {row['avg_step']:>9.1f} {row['collisions_per_agent_step']:>11.4f} "
              f"{row['runtime_s']:>11.2f}", flush=True)
    scenario = read_scen(setting.scen_paths[0])
    n = setting.n_agents
    env = POMAPFEnv(load_map(setting.map_path), scenario.starts[:n], scenario.goals[:n], max_episode_steps=setting.max_steps,
                    heuristic_norm=norm)
    episode = run_episode(model, env, seed=args.seed, deterministic=args.deterministic)
    inst = episode.instance
    kept = write_or_keep(PROG, "--out", Path(args.out),
                         lambda target: save_episode(target, inst.grid, inst.goals, episode.paths, args.cell_size))
    result = "solved" if episode.env_metrics["success"] else "not solved"
    steps = episode.paths.shape[1] - 1
    print(f"\nwrote {kept or args.out}: SACHA on {setting.scen_paths[0].name} ({result} in {steps} steps)")
    return table


def _prepare(argv: Sequence[str] | None) -> Callable[[], Any]:
    """The options, and what the chosen demo needs, checked before it runs or trains; the demo to run."""
    args = parse_args(argv)
    if args.train:
        check_picture_size((args.size, args.size), args.cell_size, "--cell-size")
        check_training_demo(args)
        return functools.partial(training_demo, args)
    check_picture_format(args.out)
    setting = demo_setting(args)
    check_picture_size(load_map(setting.map_path).shape, args.cell_size, "--cell-size")
    model = resolve_policy(args.model)  # the environment takes the model's recorded heuristic normalisation
    return functools.partial(planning_demo, args, setting, model)


def main(argv: Sequence[str] | None = None) -> Any:
    """Run the demo.

    Bad input ends it before any episode or training with one line on stderr and ``SystemExit(2)``.

    :param argv: the options (default: ``sys.argv[1:]``)
    :return: the planning table (label -> result row), or with ``--train`` the training demo's evaluation metrics
    """
    return run_command(PROG, lambda: _prepare(argv), exit_on_error=True)


if __name__ == "__main__":
    main()
