"""How a policy's failed instances fail: the agents left off their goals at the step limit, and what they were doing.

    python benchmarks/stuck_agents.py --policy sacha_c --map warehouse-10-20-10-2-1 --agents 64 --files 8
    python benchmarks/stuck_agents.py --policy pibt --map warehouse-10-20-10-2-1 --agents 64 --scen-dir HELDOUT

One line per scenario file (the first ``--agents`` of it, as the benchmark's protocol takes them), played once with
the benchmark's execution mode (sampled for a model unless ``--deterministic``; seed ``--seed``): the episode's
length, the agents on their goals at its end, and for each agent left off its goal the shortest-path distance still
to go and the moves it made in the episode's last ``--window`` steps. Agents a few cells from their goals that kept
moving to the end are oscillating (a livelock), not blocked; ``--show`` prints the map around each of them
(``A`` the agent, ``G`` its goal, ``a`` another agent, ``o`` another agent on its own goal, ``g`` another goal).
Each line also gives how the agents spent their steps off their goals: the share spent waiting (staying put) and the
share spent stepping back to the cell of two steps before (waiting counts every step an agent ends where it began:
its own choice to stay, or a move the environment cancelled). ``--shield`` plays the policy through a collision shield,
as the benchmark's ``--shield`` does; the observation's heuristic channel is the model's own (as in the benchmark).
"""

from __future__ import annotations

import argparse

import numpy as np

from sb3_sacha.envs.maps import MAPS_PATH_ENV, find_scen_files, resolve_data_file
from sb3_sacha.evaluation.paper import paper_max_steps
from sb3_sacha.evaluation.policies import SHIELDS, resolve_policy
from sb3_sacha.evaluation.rollouts import Episode, run_episode
from sb3_sacha.evaluation.runner import EnvSettings, Setting, build_envs


def neighbourhood(episode: Episode, agent: int, margin: int = 3) -> list[str]:
    """The map around agent ``agent``'s last cell and its goal, one string per row."""
    instance, cells = episode.instance, episode.paths[:, -1]
    goals, grid = np.asarray(instance.goals), np.asarray(instance.grid)
    (row, col), (goal_row, goal_col) = cells[agent], goals[agent]
    agents = {tuple(cell): index for index, cell in enumerate(cells.tolist())}
    goal_of = {tuple(goal): index for index, goal in enumerate(goals.tolist())}
    lines = []
    for r in range(max(min(row, goal_row) - margin, 0), min(max(row, goal_row) + margin + 1, grid.shape[0])):
        line = ""
        for c in range(max(min(col, goal_col) - margin, 0), min(max(col, goal_col) + margin + 1, grid.shape[1])):
            char = "#" if grid[r, c] else ("g" if (r, c) in goal_of else ".")
            if (r, c) == (goal_row, goal_col):
                char = "G"
            if (r, c) in agents:
                other = agents[(r, c)]
                char = "A" if other == agent else ("o" if goal_of.get((r, c)) == other else "a")
            line += char
        lines.append(line)
    return lines


def off_goal_habits(episode: Episode) -> tuple[float, float]:
    """(share of the agent-steps off goal spent waiting, share spent stepping back to the cell of two steps before)."""
    paths, goals = episode.paths, np.asarray(episode.instance.goals)
    off = (paths[:, :-1] != goals[:, None]).any(-1)  # (n, T): off its goal before step t
    waits = (paths[:, 1:] == paths[:, :-1]).all(-1)
    back = np.zeros_like(waits)
    back[:, 1:] = (paths[:, 2:] == paths[:, :-2]).all(-1) & ~waits[:, 1:]
    steps = max(int(off.sum()), 1)
    return float((waits & off).sum() / steps), float((back & off).sum() / steps)


def describe(episode: Episode, window: int) -> tuple[int, int, list[tuple[int, int, int]]]:
    """(episode length, agents on their goals at the end, [(agent, distance to go, moves in the last window)])."""
    paths, instance = episode.paths, episode.instance
    goals = np.asarray(instance.goals)
    last = paths[:, -1]
    off = np.flatnonzero((last != goals).any(-1))
    moves = np.abs(np.diff(paths[:, -window - 1:], axis=1)).sum(axis=(1, 2))
    distances = np.asarray(instance.distances)
    stuck = [(int(i), int(distances[i, last[i, 0], last[i, 1]]), int(moves[i])) for i in off]
    return paths.shape[1] - 1, len(goals) - len(off), stuck


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True, help="a shipped model's name, a model path or a baseline (pibt, ...)")
    parser.add_argument("--map", required=True, help="a map's name (found as the benchmark finds it)")
    parser.add_argument("--agents", type=int, default=64)
    parser.add_argument("--scen-dir", default=None, help="scenario files (default: the shipped development files)")
    parser.add_argument("--files", type=int, default=25)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--deterministic", action="store_true", help="a model takes its argmax actions")
    parser.add_argument("--shield", choices=SHIELDS, help="play the policy through this collision shield")
    parser.add_argument("--window", type=int, default=100, help="steps at the end in which moves are counted")
    parser.add_argument("--show", action="store_true", help="print the map around every agent left off its goal")
    args = parser.parse_args()
    try:
        map_file = resolve_data_file(args.map, ".map", MAPS_PATH_ENV)
    except FileNotFoundError as error:
        parser.error(str(error))
    files = find_scen_files(args.map, args.scen_dir)[: args.files]
    if not files:
        parser.error(f"no scenario files of {args.map} in {args.scen_dir or 'the shipped scenarios'}")
    setting = Setting(args.map, map_file, args.agents, tuple(files), paper_max_steps(args.map))
    try:
        source = resolve_policy(args.policy, args.shield)  # checked once, before any episode
    except ValueError as error:
        parser.error(str(error))
    failed = 0
    for path, env in zip(files, build_envs(setting, EnvSettings(heuristic_norm=source.settle_heuristic_norm(None)))):
        episode = run_episode(source, env, seed=args.seed, deterministic=args.deterministic)
        length, on_goal, stuck = describe(episode, args.window)
        waits, back = off_goal_habits(episode)
        failed += bool(stuck)
        detail = " ".join(f"{agent}:{distance}/{moves}" for agent, distance, moves in stuck)
        habits = f"off-goal steps {waits:.0%} waiting, {back:.0%} stepping back"
        print(f"{path.name}: {length} steps, {on_goal}/{args.agents} on goal, {habits}"
              + (f"; off goal (agent:distance/moves) {detail}" if stuck else ""), flush=True)
        if args.show:
            for agent, _, _ in stuck:
                print("\n".join(f"    {line}" for line in [f"agent {agent}:", *neighbourhood(episode, agent)]))
    print(f"{failed} of {len(files)} instances failed", flush=True)


if __name__ == "__main__":
    main()
