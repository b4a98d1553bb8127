"""``sb3-sacha render``: draw one episode of a policy as a GIF (every step), PNG or SVG (the final state).

Drawn like the paper's Fig. 1 (:mod:`sb3_sacha.envs.pictures`): the grid, the agents and their goals in matching
colours, their trails, and optionally one agent's field of view. From Python:
:func:`sb3_sacha.evaluation.render_episode`.
"""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, cast

from sb3_sacha.cli.options import (
    EXIT_OUTPUT_KEPT,
    OneLineParser,
    add_env_options,
    add_policy_options,
    agent_index,
    positive_float,
    positive_int,
    run_command,
    write_or_keep,
)
from sb3_sacha.common.atomic import check_writable
from sb3_sacha.envs.maps import load_map, read_scen
from sb3_sacha.envs.pictures import check_picture_format, check_picture_size, save_episode
from sb3_sacha.envs.pomapf import POMAPFEnv
from sb3_sacha.evaluation.paper import paper_max_steps
from sb3_sacha.evaluation.policies import execution_mode_default, resolve_policy
from sb3_sacha.evaluation.rollouts import run_episode

__all__ = ["build_parser", "main"]

PROG = "sb3-sacha render"


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog=PROG, description=__doc__.splitlines()[0],
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True, help="a SACHA / SACHA(C) model zip, or a baseline name")
    parser.add_argument("--map", required=True, help="a .map file, or a map name looked up in $SB3_SACHA_MAPS")
    parser.add_argument("--scen", help="a .scen file or name (default: a random instance on the map)")
    parser.add_argument("--agents", type=positive_int, help="number of agents (the first n of --scen; default all of it)")
    parser.add_argument("--out", type=Path, required=True, help="episode.gif, .png or .svg")
    parser.add_argument("--fov", type=agent_index, metavar="AGENT", help="highlight this agent's field of view")
    parser.add_argument("--cell-size", type=positive_int, default=12, help="pixels per cell (default: 12)")
    parser.add_argument("--fps", type=positive_float, default=4.0, help="GIF frames per second (default: 4)")
    parser.add_argument("--no-trails", dest="trails", action="store_false", help="do not draw the agents' trails")
    add_policy_options(parser, "non-negative seed of the random instance and stochastic policies (default: 0)")
    add_env_options(parser)
    return parser


def _make_env(args: argparse.Namespace) -> POMAPFEnv:
    grid = load_map(args.map)
    name = Path(args.map).stem
    max_steps = args.max_steps if args.max_steps is not None else paper_max_steps(name)
    settings = {"max_episode_steps": max_steps, "fov_size": args.fov_size, "num_neighbors": args.num_neighbors,
                "heuristic_norm": args.heuristic_norm, "vertex_conflicts": args.vertex_conflicts}
    if args.scen is None:
        if args.agents is None:
            raise ValueError("--agents is required without --scen")
        return POMAPFEnv(grid, num_agents=args.agents, seed=args.seed, **settings)
    scenario = read_scen(args.scen)
    n = scenario.n_agents if args.agents is None else args.agents
    if n > scenario.n_agents:
        raise ValueError(f"{args.scen}: holds {scenario.n_agents} agents, --agents asks for {n}")
    if (scenario.height, scenario.width) != grid.shape:
        raise ValueError(f"{args.scen}: scenario for a {scenario.width}x{scenario.height} map, {args.map} is "
                         f"{grid.shape[1]}x{grid.shape[0]}")
    return POMAPFEnv(grid, scenario.starts[:n], scenario.goals[:n], **settings)


def _prepare(argv: Sequence[str] | None) -> Callable[[], int]:
    """Everything checked before the episode runs: the picture's name and folder, the map, the instance, the policy
    (a model against the environment's settings, bound to it); the episode to render."""
    args = build_parser().parse_args(argv)
    check_picture_format(args.out)
    check_writable(args.out, "--out")
    source = resolve_policy(args.policy, args.shield, args.fov_size, args.num_neighbors, heuristic_norm=args.heuristic_norm)
    args.heuristic_norm = source.settle_heuristic_norm(args.heuristic_norm)
    env = _make_env(args)
    check_picture_size(cast(tuple, env.map_shape), args.cell_size, "--cell-size")  # a fixed map: its shape is known
    if args.fov is not None and args.fov >= env.num_agents:
        raise ValueError(f"--fov agent {args.fov} out of range for {env.num_agents} agents")
    if args.deterministic is None:
        args.deterministic = execution_mode_default(source)
    return functools.partial(_render, args, env, source)


def _render(args: argparse.Namespace, env: POMAPFEnv, source: Any) -> int:
    """Play the episode and write its picture (kept in a temporary file when ``--out`` fails); the exit status."""
    episode = run_episode(source, env, args.seed, args.deterministic)
    fov = None if args.fov is None else (int(args.fov), env.fov_size)
    picture = (episode.instance.grid, episode.instance.goals, episode.paths, args.cell_size, args.trails, fov, args.fps)
    kept = write_or_keep(PROG, "--out", args.out, lambda target: save_episode(target, *picture))
    metrics = episode.env_metrics
    print(f"wrote {kept or args.out}: {env.num_agents} agents, {metrics['steps']} steps, "
          f"{'success' if metrics['success'] else 'failure'}, average step {metrics['avg_step']:.2f}")
    return 0 if kept is None else EXIT_OUTPUT_KEPT


def main(argv: Sequence[str] | None = None) -> int:
    """Render one episode.

    :param argv: the options (default: ``sys.argv[1:]``)
    :return: 0, 2 (one line on stderr) on bad input, 1 when the picture had to be kept in a temporary file
    """
    return run_command(PROG, lambda: _prepare(argv))


if __name__ == "__main__":
    sys.exit(main())
