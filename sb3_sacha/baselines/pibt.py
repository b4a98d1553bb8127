"""Priority Inheritance with Backtracking (Okumura et al., IJCAI 2019 / AIJ 2022), one step at a time.

This is the one-step PIBT that LaCAM and CS-PIBT call. Agents plan in decreasing priority. An agent takes the
first of its candidate cells (its 4 neighbours and its own cell, best first) that no agent has reserved for the
next step and that would not swap it with the agent standing there. If that cell holds an agent that has not
planned yet, that agent inherits the priority and must plan first, and it cannot use the cell it is leaving
(the cell is reserved). If it fails, the planner tries its own next candidate. An agent with no candidate left
stays, and its caller backtracks. Following an agent that moves away is allowed, and so is rotating a cycle
of agents; a vertex conflict or a swap never happens. These are exactly the moves that
:meth:`~sb3_sacha.envs.engine.GridBatch.step` accepts, so a PIBT joint action never collides.

Priorities (PIBT's dynamic rule): at an episode's start every agent gets a distinct fractional part
``eps_i in [0, 1)``. It is the agent's distance to its goal over the largest one plus one, so farther agents
come first, and ties are broken by a random draw (or by agent index). At every step, an agent that is not on
its goal adds 1 to its priority, and an agent on its goal goes back to ``eps_i``. The recursion runs as a
compiled kernel (numba) on an explicit stack. The plain-Python version is the fallback and the reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from sb3_sacha.baselines.binding import BoundPolicy, InstanceView, ScriptedPolicy
from sb3_sacha.envs.config import ACTION_DELTAS, N_ACTIONS
from sb3_sacha.envs.instances import cell_neighbours
from sb3_sacha.envs.kernels import HAVE_NUMBA, numba
from sb3_sacha.envs.priorities import initial_priorities, update_priorities

__all__ = ["PIBTPolicy", "PIBTPriorities", "PIBTSwapPolicy", "PrioritisedPolicy", "cell_neighbours", "initial_priorities",
           "pibt_actions", "step_rng", "update_priorities", "usable_actions"]

_DELTAS = np.array(ACTION_DELTAS, dtype=np.int64)  # (5, 2) in action order, STAY last


def _pass_ahead(pusher: int, puller: int, vp: int, vq: int, neighbours: np.ndarray, degree: np.ndarray,
                occupant: np.ndarray, goal: np.ndarray, dist: np.ndarray) -> bool:  # pragma: no cover - compiled
    """Whether ``pusher`` (at ``vp``) cannot pass ``puller`` (at ``vq``) by pushing it ahead (swap is required).

    The pusher pushes the puller along its shortest path while the puller's cell has one way out other than the
    pusher's cell (cells that hold an agent resting on its goal in a dead end do not count). A cell with two ways
    out lets them pass. If the corridor ends first, a swap is required when the puller wants the pusher's side
    and the pusher's goal lies ahead.
    """
    for _ in range(len(degree)):
        if not dist[pusher, vq] < dist[pusher, vp]:
            break
        ways, ahead = _ways_out(vq, vp, neighbours, degree, occupant, goal)
        if ways >= 2:
            return False
        if ways <= 0:
            break
        vp, vq = vq, ahead
    return dist[puller, vp] < dist[puller, vq] and (dist[pusher, vp] == 0 or dist[pusher, vq] < dist[pusher, vp])


def _room_to_pass(vp: int, vq: int, neighbours: np.ndarray, degree: np.ndarray, occupant: np.ndarray,
                  goal: np.ndarray) -> bool:  # pragma: no cover - compiled
    """Whether pulling from ``vq`` away from ``vp`` along the corridor reaches a cell with two ways out."""
    origin = vp
    for _ in range(len(degree)):
        if vq == origin:
            return False
        ways, ahead = _ways_out(vq, vp, neighbours, degree, occupant, goal)
        if ways >= 2:
            return True
        if ways <= 0:
            return False
        vp, vq = vq, ahead
    return False


def _ways_out(cell: int, came_from: int, neighbours: np.ndarray, degree: np.ndarray, occupant: np.ndarray,
              goal: np.ndarray) -> tuple[int, int]:  # pragma: no cover - compiled
    """(number of neighbours of ``cell`` one can move on to, the last of them): not ``came_from`` and not a dead
    end that holds an agent on its own goal."""
    ways, last = 0, -1
    for k in range(neighbours.shape[1]):
        u = neighbours[cell, k]
        if u < 0 or u == came_from:
            continue
        a = occupant[u]
        if degree[u] == 1 and a >= 0 and goal[a] == u:
            continue
        ways += 1
        last = u
    return ways, last


def _swap_partner(i: int, first: int, now: np.ndarray, occupant: np.ndarray, target: np.ndarray, neighbours: np.ndarray,
                  degree: np.ndarray, goal: np.ndarray, dist: np.ndarray) -> int:  # pragma: no cover - compiled
    """The agent ``i`` must swap with before it can take its best cell ``first`` (-1 if none; LaCAM*'s swap)."""
    j = occupant[first]
    if j >= 0 and j != i and target[j] < 0 and _pass_ahead(i, j, now[i], now[j], neighbours, degree, occupant, goal, dist) \
            and _room_to_pass(now[j], now[i], neighbours, degree, occupant, goal):
        return j
    if first != now[i]:  # clearing the way for a neighbour that must come through i's cell
        for k in range(neighbours.shape[1]):
            u = neighbours[now[i], k]
            if u < 0:
                continue
            a = occupant[u]
            if a < 0 or now[a] == first:
                continue
            if _pass_ahead(a, i, now[i], first, neighbours, degree, occupant, goal, dist) \
                    and _room_to_pass(first, now[i], neighbours, degree, occupant, goal):
                return a
    return -1


def _plan(order: np.ndarray, candidates: np.ndarray, now: np.ndarray, occupant: np.ndarray, reserved: np.ndarray,
          target: np.ndarray, swap: bool, neighbours: np.ndarray, degree: np.ndarray, goal: np.ndarray,
          dist: np.ndarray) -> None:  # pragma: no cover - compiled
    """PIBT for one step on flat cell ids; fills ``target`` (n,), which must be all -1 on entry.

    ``candidates`` (n, 5) holds each agent's candidate cells best first, with -1 for unusable ones (last). ``now``
    (n,) is each agent's cell, ``occupant`` (cells,) the agent in each cell (-1 if none), and ``reserved`` (cells,)
    a scratch array, all -1 on entry, that receives the agent reserving each cell for the next step.
    ``order`` lists the agents by decreasing priority. The recursion of PIBT runs on an explicit stack:
    ``stack[d]`` is the agent at depth ``d`` and ``tried[d]`` how many of its candidates it has tried.

    With ``swap`` (LaCAM*'s swap operation), an agent that must swap with a neighbour in a corridor reverses its
    candidates and, when it gets the first of them, pulls that neighbour into its cell. ``neighbours`` (cells, 4)
    lists each cell's free neighbours (-1 padded), ``degree`` (cells,) counts them, ``goal`` (n,) is each
    agent's goal cell and ``dist`` (n, cells) each agent's distance to its goal; they are read only with ``swap``.
    The candidates of a reversing agent are reordered in place.
    """
    n, width = candidates.shape
    stack = np.empty(n, dtype=np.int64)
    tried = np.empty(n, dtype=np.int64)
    partner = np.full(n, -1, dtype=np.int64)
    for root in order:
        if target[root] >= 0:
            continue
        depth = 0
        stack[0] = root
        tried[0] = 0
        while depth >= 0:
            i = stack[depth]
            k = tried[depth]
            if swap and k == 0:
                partner[i] = _swap_partner(i, candidates[i, 0], now, occupant, target, neighbours, degree, goal, dist)
                if partner[i] >= 0:
                    usable = 0
                    while usable < width and candidates[i, usable] >= 0:
                        usable += 1
                    candidates[i, :usable] = candidates[i, :usable][::-1].copy()
            status = 0  # 0: no candidate left, 1: planned, 2: pushes an unplanned agent
            child = -1
            while k < width:
                cell = candidates[i, k]
                k += 1
                if cell < 0 or reserved[cell] >= 0:
                    continue
                j = occupant[cell]
                if j >= 0 and j != i and target[j] == now[i]:
                    continue  # a swap with j
                reserved[cell] = i
                target[i] = cell
                if j < 0 or j == i or target[j] >= 0:
                    status = 1  # a free cell, staying, or following j, which moves on
                else:
                    status = 2
                    child = j
                break
            tried[depth] = k
            if status == 1:
                # success goes back up the whole chain: every caller keeps its move, and one that took its first
                # (reversed) candidate pulls its swap partner into the cell it leaves
                for d in range(depth, -1, -1):
                    a = stack[d]
                    s = partner[a] if swap and tried[d] == 1 else -1
                    if s >= 0 and target[s] < 0 and reserved[now[a]] < 0:
                        reserved[now[a]] = s
                        target[s] = now[a]
                break
            if status == 2:
                depth += 1
                stack[depth] = child
                tried[depth] = 0
                continue
            reserved[now[i]] = i  # no candidate left: stay, and the caller tries its next candidate
            target[i] = now[i]
            depth -= 1


if HAVE_NUMBA:
    _jit = numba.njit(cache=True, nogil=True)
    _ways_out = _jit(_ways_out)
    _pass_ahead = _jit(_pass_ahead)
    _room_to_pass = _jit(_room_to_pass)
    _swap_partner = _jit(_swap_partner)

_plan_kernel = numba.njit(cache=True, nogil=True)(_plan) if HAVE_NUMBA else None
#: Whether :func:`pibt_actions` runs the compiled kernel (when numba is installed and not switched off).
USE_KERNEL = True


def _check_positions(grid: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Flat cell ids of ``positions``; ValueError for cells off the map, on obstacles, or shared."""
    rows, cols = grid.shape
    outside = (positions[:, 0] < 0) | (positions[:, 0] >= rows) | (positions[:, 1] < 0) | (positions[:, 1] >= cols)
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        raise ValueError(f"agent {i}: position {tuple(positions[i].tolist())} is outside the {rows}x{cols} map")
    flat = positions[:, 0] * cols + positions[:, 1]
    blocked = grid.ravel()[flat]
    if blocked.any():
        i = int(np.flatnonzero(blocked)[0])
        raise ValueError(f"agent {i}: position {tuple(positions[i].tolist())} is on an obstacle")
    if len(np.unique(flat)) != len(flat):
        _, first, inverse = np.unique(flat, return_index=True, return_inverse=True)
        i = int(np.flatnonzero(first[inverse.ravel()] != np.arange(len(flat)))[0])
        raise ValueError(f"agents {int(first[inverse.ravel()[i]])} and {i} share the cell {tuple(positions[i].tolist())}")
    return flat


def _target_cells(grid: np.ndarray, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row and column (n, 5) of each action's target cell (clipped to the map) and whether it is usable."""
    rows, cols = grid.shape
    cells = positions[:, None, :] + _DELTAS[None, :, :]  # (n, 5, 2)
    r, c = cells[..., 0], cells[..., 1]
    inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
    r, c = np.clip(r, 0, rows - 1), np.clip(c, 0, cols - 1)
    return r, c, inside & ~grid[r, c]


@lru_cache(maxsize=16)
def _grid_neighbours(shape: tuple[int, int], cells: bytes) -> tuple[np.ndarray, np.ndarray]:
    """:func:`cell_neighbours` of the bool grid packed as ``cells``, kept for the next steps on the same map."""
    neighbours, degree = cell_neighbours(np.frombuffer(cells, dtype=bool).reshape(shape))
    neighbours.flags.writeable = degree.flags.writeable = False
    return neighbours, degree


def usable_actions(grid: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(n, 5) bool: whether each action's target cell is on the map and free of obstacles (stay always is)."""
    grid = np.asarray(grid, dtype=bool)
    return _target_cells(grid, np.asarray(positions, dtype=np.int64).reshape(-1, 2))[2]


def _candidate_order(grid: np.ndarray, distances: np.ndarray, positions: np.ndarray, preferences: np.ndarray | None,
                     rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray]:
    """Candidate cells (n, 5) best first (-1 = off the map or an obstacle) and the cells in action order (n, 5)."""
    n = len(positions)
    cols = grid.shape[1]
    r, c, usable = _target_cells(grid, positions)
    flat = np.where(usable, r * cols + c, -1)
    distance = np.where(usable, distances[np.arange(n)[:, None], r, c], np.inf)
    tie = rng.random((n, N_ACTIONS)) if rng is not None else np.broadcast_to(np.arange(N_ACTIONS, dtype=float), (n, N_ACTIONS))
    if preferences is None:
        keys: tuple[np.ndarray, ...] = (tie, distance, ~usable)
    else:
        keys = (tie, distance, -preferences, ~usable)
    order = np.lexsort(keys, axis=-1)  # the last key is the primary one: usable cells first
    return np.take_along_axis(flat, order, axis=1), flat


def pibt_actions(
    grid: np.ndarray,
    distances: np.ndarray,
    positions: np.ndarray,
    priorities: np.ndarray,
    preferences: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    swap: bool = False,
) -> np.ndarray:
    """(n,) int64 collision-free PIBT actions of the agents of one instance (see the module docstring).

    :param grid: (rows, cols) bool obstacle grid.
    :param distances: (n, rows, cols) distance of every cell to each agent's goal (inf where blocked).
    :param positions: (n, 2) current (row, col) cells: distinct, free, on the map.
    :param priorities: (n,) float priorities; higher plans first (ties: lower agent index first).
    :param preferences: optional (n, 5) scores of the actions up, down, left, right, stay; higher is preferred.
        Without them the candidates are ordered by distance to goal. With them, equal scores are ordered by
        distance to goal. Off-map and obstacle cells are never candidates, whatever their score.
    :param rng: random tie breaking between equally good candidates; None breaks ties by action order.
    :param swap: add the swap operation of LaCAM* (Okumura, IJCAI 2023), beyond plain PIBT: two agents that must
        pass each other in a corridor back out together to the nearest cell with room to pass (see
        :class:`PIBTPolicy`).
    """
    grid = np.asarray(grid, dtype=bool)
    if grid.ndim != 2:
        raise ValueError(f"grid must be 2-D (rows, cols), got shape {grid.shape}")
    positions = np.asarray(positions)
    if positions.ndim != 2 or positions.shape[1] != 2 or not np.issubdtype(positions.dtype, np.integer):
        raise ValueError(f"positions must be an (n, 2) integer array, got dtype {positions.dtype} shape {positions.shape}")
    positions = positions.astype(np.int64)
    n = len(positions)
    distances = np.asarray(distances)
    if distances.shape != (n, *grid.shape):
        raise ValueError(f"distances must have shape {(n, *grid.shape)}, got {distances.shape}")
    priorities = np.asarray(priorities, dtype=np.float64)
    if priorities.shape != (n,) or not np.isfinite(priorities).all():
        raise ValueError(f"priorities must be {n} finite numbers, got shape {priorities.shape}")
    if preferences is not None:
        preferences = np.asarray(preferences, dtype=np.float64)
        if preferences.shape != (n, N_ACTIONS) or np.isnan(preferences).any():
            raise ValueError(f"preferences must be an ({n}, {N_ACTIONS}) array without NaN, got shape {preferences.shape}")
    now = _check_positions(grid, positions)
    candidates, by_action = _candidate_order(grid, distances, positions, preferences, rng)
    occupant = np.full(grid.size, -1, dtype=np.int64)
    occupant[now] = np.arange(n)
    reserved = np.full(grid.size, -1, dtype=np.int64)
    target = np.full(n, -1, dtype=np.int64)
    order = np.argsort(-priorities, kind="stable")
    plan = _plan_kernel if _plan_kernel is not None and USE_KERNEL else _plan
    if swap:
        neighbours, degree = _grid_neighbours(grid.shape, grid.tobytes())
        dist = np.ascontiguousarray(distances.reshape(n, -1))
        goal = dist.argmin(axis=1).astype(np.int64)
    else:
        neighbours, degree = np.empty((0, 4), dtype=np.int64), np.empty(0, dtype=np.int64)
        dist, goal = np.empty((0, 0), dtype=distances.dtype), np.empty(0, dtype=np.int64)
    plan(order, np.ascontiguousarray(candidates), now, occupant, reserved, target, bool(swap), neighbours, degree, goal, dist)
    return (by_action == target[:, None]).argmax(axis=1).astype(np.int64)


@dataclass
class _Track:
    instance: Any
    step: int
    base: np.ndarray
    priorities: np.ndarray
    fresh: bool


class PIBTPriorities:
    """PIBT's dynamic priorities of every instance of an environment, following its episodes.

    Called once per step with an :class:`~sb3_sacha.envs.view.InstanceView`, it returns the priorities
    of that step. A new episode starts the fractional parts afresh (:func:`initial_priorities`, ties drawn from
    ``rng``). That is the case when the instance changes, when the episode's step counter goes back, or when
    ``episode_start`` is set for one of the instance's rows. A later step applies :func:`update_priorities`,
    and a repeated call at the same step returns the same values.
    """

    def __init__(self) -> None:
        self._tracks: dict[int, _Track] = {}

    def reset(self) -> None:
        self._tracks.clear()

    def __call__(self, view: InstanceView, episode_start: np.ndarray | None = None,
                 rng: np.random.Generator | None = None) -> np.ndarray:
        track = self._tracks.get(view.index)
        started = episode_start is not None and bool(np.asarray(episode_start, dtype=bool).reshape(-1)[view.rows].any())
        if track is None or track.instance is not view.instance or view.step < track.step or (
                started and not (track.fresh and track.step == view.step)):
            inst, cells = view.instance, view.positions
            d = inst.distances[np.arange(inst.num_agents), cells[:, 0], cells[:, 1]]
            base = initial_priorities(np.where(np.isfinite(d), d, 0.0), rng)
            track = _Track(inst, view.step, base, base.copy(), True)
            self._tracks[view.index] = track
        elif view.step > track.step:
            track.priorities = update_priorities(track.priorities, track.base, view.on_goal)
            track.step, track.fresh = view.step, False
        return track.priorities


def step_rng(seed: int, view: InstanceView, stream: int = 0) -> np.random.Generator:
    """A generator keyed by ``(seed, instance, step, stream)``: the same draws whenever a state is planned again."""
    return np.random.default_rng([seed, view.index, view.step, stream])


class PrioritisedPolicy(BoundPolicy):
    """A :class:`~sb3_sacha.baselines.binding.BoundPolicy` that plans with PIBT's dynamic priorities.

    The priorities follow the environment's episodes (:class:`PIBTPriorities`). :meth:`planning_inputs` gives the
    priorities and the tie-breaking generator of one instance: with ``deterministic=True`` both draw from
    generators keyed by ``(seed, instance, step)`` (:func:`step_rng`), so a state gives the same plan at every
    call; otherwise from the policy's running generator.
    """

    def __init__(self, env: Any, seed: int | None = None) -> None:
        super().__init__(env, seed)
        self.priorities = PIBTPriorities()

    def planning_inputs(self, view: InstanceView, deterministic: bool,
                        episode_start: np.ndarray | None) -> tuple[np.ndarray, np.random.Generator]:
        """(priorities (agents,), tie-breaking generator) of the instance of ``view``: the environment's own when its
        agents observe them (:attr:`InstanceView.priorities`), else the policy's :class:`PIBTPriorities`."""
        if view.priorities is not None:
            priorities = view.priorities
        else:
            priorities = self.priorities(view, episode_start, step_rng(self.seed, view, 1) if deterministic else self.rng)
        return priorities, step_rng(self.seed, view) if deterministic else self.rng


class PIBTPolicy(ScriptedPolicy, PrioritisedPolicy):
    """PIBT (:func:`pibt_actions`) with an SB3 model's ``predict`` interface and per-agent dynamic priorities.

    Like :class:`~sb3_sacha.baselines.GreedyPolicy`, this is a privileged scripted policy. It reads the
    environment's state at every call and ignores the observation, so it must be bound to the environment that
    produced the observation. Priorities follow the environment's episodes (see :class:`PIBTPriorities`).

    Ties (between equally good candidate cells, and between agents equally far from their goals when the
    fractional parts are drawn) are broken at random, as in the reference implementations. Breaking them by
    action order instead makes PIBT livelock much more often (12 agents on 40 random 8 x 8 maps of density 0.15:
    30 % of the instances fail instead of 2.5 %). With ``deterministic=True`` the draws come from a generator keyed by
    ``(seed, instance, step)``, so a state gives the same actions at every call. With ``deterministic=False``
    they come from the policy's running generator.

    :param env: a :class:`~sb3_sacha.envs.POMAPFEnv` (``predict`` returns (n,) actions) or an
        :class:`~sb3_sacha.envs.AgentVecEnv` (one action per row); gymnasium and VecEnv wrappers are unwrapped.
    :param seed: seed of the tie breaks; None draws one.
    """

    #: whether the planner adds LaCAM*'s swap operation (:class:`PIBTSwapPolicy`)
    swap: bool = False

    def instance_actions(self, view: InstanceView, deterministic: bool, episode_start: np.ndarray | None) -> np.ndarray:
        """PIBT's actions of one instance."""
        priorities, rng = self.planning_inputs(view, deterministic, episode_start)
        return pibt_actions(view.grid, view.distances, view.positions, priorities, rng=rng, swap=self.swap)


class PIBTSwapPolicy(PIBTPolicy):
    """PIBT with the swap operation of LaCAM* (Okumura, "Improving LaCAM for scalable eventually optimal multi-agent
    pathfinding", IJCAI 2023), beyond plain PIBT; otherwise as :class:`PIBTPolicy`.

    Plain PIBT cannot let two agents pass each other in a corridor one cell wide: the one with the higher priority
    pushes the other ahead, and when the corridor ends (or the pushed agent's goal lies behind) they livelock.
    Before an agent plans, the swap operation simulates that push along the corridor. If the two can only pass by
    swapping, and pulling the other agent backwards reaches a cell with two ways out, the agent reverses its
    candidates (it steps away from its goal) and pulls the other agent into the cell it leaves. They thus back out
    together until there is room to pass. A second check clears the way for a neighbour that must come through
    the agent's cell in the same situation. Agents resting on their goals in dead ends are not counted as room.
    Moves stay those of :meth:`~sb3_sacha.envs.engine.GridBatch.step`: following, never swapping cells.
    """

    swap = True
