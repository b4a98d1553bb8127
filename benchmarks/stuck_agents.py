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

``--expert pibt_swap`` (or any baseline) binds that planner to the same environment and has it label every state the
policy visits, its priorities following the policy's episode (as DAgger's labels are made). Each line then also says
how the policy's off-goal waits split into its own choice to stay and moves the environment cancelled, how often the
policy's action off goal is the expert's, and what the expert does where the policy chooses to stay: stay too, move
towards the goal (into a cell another agent stands in now, i.e. following it, or into a free one), or move away.

``--save-final DIR`` writes, for each failed instance, a scenario file ``DIR/{map}-final-{k}.scen`` (``k`` counting
the failed instances) that starts every agent where the episode left it, with its own goal: the agents left off
their goals first, then the others in their order. ``--agents 2`` of such a file is the jam alone; all of them, the
jam in its crowd (benchmarks/suites/swaps).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from sb3_sacha.envs.config import ACTION_DELTAS, STAY
from sb3_sacha.envs.maps import MAPS_PATH_ENV, ScenarioFile, find_scen_files, resolve_data_file
from sb3_sacha.envs.scenarios import save_scen
from sb3_sacha.evaluation.paper import paper_max_steps
from sb3_sacha.evaluation.policies import SHIELDS, baseline_names, resolve_policy
from sb3_sacha.evaluation.rollouts import Episode, bind_policy, run_episode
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


class LabelledRollout:
    """A predictor that records, before each step of one POMAPFEnv, the cells, the expert's labels and its own actions."""

    def __init__(self, predictor: Any, expert: Any, env: Any) -> None:
        self.predictor, self.expert, self.env = predictor, expert, env
        self.steps: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        cells = self.env.positions.copy()
        labels, _ = self.expert.predict(observation, None, episode_start, True)
        actions, state = self.predictor.predict(observation, state, episode_start, deterministic)
        self.steps.append((cells, np.asarray(labels).reshape(-1).copy(), np.asarray(actions).reshape(-1).copy()))
        return actions, state


def against_expert(steps: list[tuple[np.ndarray, np.ndarray, np.ndarray]], paths: np.ndarray, goals: np.ndarray,
                   distances: np.ndarray) -> dict[str, float]:
    """Shares of the off-goal steps of one episode: waits by the policy's choice and by cancelled moves, agreement with
    the expert; and of the policy's off-goal stays, what the expert does instead (see the module docstring).

    :param steps: (cells (n, 2), expert labels (n,), policy actions (n,)) before each step, as :class:`LabelledRollout`
    :param paths: (n, T + 1, 2) the episode's cells
    :param goals: (n, 2) goal cells
    :param distances: (n, rows, cols) distance of every cell to each agent's goal
    """
    steps = steps[: paths.shape[1] - 1]
    cells = np.stack([step[0] for step in steps], axis=1)  # (n, T, 2)
    labels = np.stack([step[1] for step in steps], axis=1)
    actions = np.stack([step[2] for step in steps], axis=1)
    off = (cells != goals[:, None]).any(-1)
    waited = (paths[:, 1: len(steps) + 1] == cells).all(-1) & off
    chosen_stay = (actions == STAY) & off
    target = np.clip(cells + np.asarray(ACTION_DELTAS)[labels], 0, np.asarray(distances.shape[1:]) - 1)
    agents = np.arange(len(goals))[:, None]
    closer = distances[agents, target[..., 0], target[..., 1]] < distances[agents, cells[..., 0], cells[..., 1]]
    occupied = np.zeros_like(off)
    for t in range(cells.shape[1]):  # the expert's target cell holds another agent now
        grid = np.full(distances.shape[1:], -1)
        grid[cells[:, t, 0], cells[:, t, 1]] = np.arange(len(goals))
        holder = grid[target[:, t, 0], target[:, t, 1]]
        occupied[:, t] = (holder >= 0) & (holder != np.arange(len(goals)))
    n_off, n_stay = max(int(off.sum()), 1), max(int(chosen_stay.sum()), 1)
    return {
        "waits_chosen": float((waited & chosen_stay).sum() / n_off),
        "waits_cancelled": float((waited & ~chosen_stay).sum() / n_off),
        "agreement": float(((actions == labels) & off).sum() / n_off),
        "stay_expert_stays": float((chosen_stay & (labels == STAY)).sum() / n_stay),
        "stay_expert_follows": float((chosen_stay & (labels != STAY) & closer & occupied).sum() / n_stay),
        "stay_expert_towards_free": float((chosen_stay & (labels != STAY) & closer & ~occupied).sum() / n_stay),
        "stay_expert_away": float((chosen_stay & (labels != STAY) & ~closer).sum() / n_stay),
    }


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


def final_state_scenario(episode: Episode, map_name: str) -> ScenarioFile:
    """A scenario starting every agent at its last cell of ``episode``, the agents off their goals first.

    :param episode: a finished episode.
    :param map_name: the map's name as the file records it.
    """
    instance, last = episode.instance, episode.paths[:, -1]
    goals, grid = np.asarray(instance.goals), np.asarray(instance.grid)
    off = (last != goals).any(-1)
    order = np.concatenate([np.flatnonzero(off), np.flatnonzero(~off)])
    distances = np.asarray(instance.distances)[order, last[order, 0], last[order, 1]].astype(np.float64)
    return ScenarioFile(map_name, grid.shape[1], grid.shape[0], last[order].astype(np.int64), goals[order].astype(np.int64),
                        distances)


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
    parser.add_argument("--expert", choices=baseline_names(), help="a planner that labels every state the policy visits")
    parser.add_argument("--save-final", metavar="DIR", help="write each failed instance's last state as a scenario file")
    args = parser.parse_args()
    if args.save_final and Path(args.save_final).exists() and not Path(args.save_final).is_dir():
        parser.error(f"--save-final {args.save_final}: exists and is not a folder")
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
        recorder = None
        if args.expert:
            predictor, _ = bind_policy(source, env, None, args.seed)
            recorder = LabelledRollout(predictor, bind_policy(args.expert, env, None, args.seed)[0], env)
        episode = run_episode(recorder or source, env, seed=args.seed, deterministic=args.deterministic)
        length, on_goal, stuck = describe(episode, args.window)
        waits, back = off_goal_habits(episode)
        failed += bool(stuck)
        detail = " ".join(f"{agent}:{distance}/{moves}" for agent, distance, moves in stuck)
        habits = f"off-goal steps {waits:.0%} waiting, {back:.0%} stepping back"
        print(f"{path.name}: {length} steps, {on_goal}/{args.agents} on goal, {habits}"
              + (f"; off goal (agent:distance/moves) {detail}" if stuck else ""), flush=True)
        if recorder is not None:
            instance = episode.instance
            shares = against_expert(recorder.steps, episode.paths, np.asarray(instance.goals), np.asarray(instance.distances))
            print(f"    waiting by choice {shares['waits_chosen']:.0%}, by cancelled moves {shares['waits_cancelled']:.0%} "
                  f"of the off-goal steps; the {args.expert} action in {shares['agreement']:.0%} of them; where the "
                  f"policy stays, {args.expert} stays {shares['stay_expert_stays']:.0%}, follows the agent ahead "
                  f"{shares['stay_expert_follows']:.0%}, moves towards the goal into a free cell "
                  f"{shares['stay_expert_towards_free']:.0%}, moves away {shares['stay_expert_away']:.0%}", flush=True)
        if args.save_final and stuck:
            Path(args.save_final).mkdir(parents=True, exist_ok=True)
            map_name = Path(args.map).stem
            final = Path(args.save_final) / f"{map_name}-final-{failed}.scen"
            save_scen(final, final_state_scenario(episode, map_name))
            print(f"    its last state: {final}", flush=True)
        if args.show:
            for agent, _, _ in stuck:
                print("\n".join(f"    {line}" for line in [f"agent {agent}:", *neighbourhood(episode, agent)]))
    print(f"{failed} of {len(files)} instances failed", flush=True)


if __name__ == "__main__":
    main()
