"""Batched, numpy-vectorised engine of the partially observable MAPF grid world.

Any number of instances (maps of any size, any number of agents) live in one flat layout: every instance's map is
padded by ``fov_size // 2`` obstacle cells and all padded maps are concatenated into one 1-D array, so an agent's
position is a single integer and moves, conflicts and field-of-view windows of all agents of all instances are
computed by a handful of array operations, with no loop over agents or instances.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sb3_sacha.envs.config import (
    ACTION_DELTAS,
    DEFAULT_VERTEX_CONFLICTS,
    HEURISTIC_NORMS,
    LOWER_PRIORITY_MARK,
    N_ACTIONS,
    OWN_DISTANCE_NORMS,
    PRIORITY_NORMS,
    RELATIVE_NORMS,
    STAY,
    VERTEX_CONFLICT_RULES,
)
from sb3_sacha.envs.heuristics import shortest_path_distances
from sb3_sacha.envs.instances import validate_instance
from sb3_sacha.envs.kernels import observe_fused
from sb3_sacha.envs.layout import RowLayout, exclusive_cumsum
from sb3_sacha.envs.priorities import initial_priorities, update_priorities

# Value of the "relative" heuristic channel where the slot agent's goal cannot be reached (obstacles, outside).
_BLOCKED = np.float32(1.0)
_FAR = np.float32(1e4)


@dataclass
class Instance:
    """One MAPF instance: a grid (True = obstacle), starts and goals in (row, col), and the goals' distance maps."""

    grid: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    distances: np.ndarray = field(repr=False)

    @property
    def num_agents(self) -> int:
        return len(self.starts)

    @property
    def shape(self) -> tuple[int, int]:
        return self.grid.shape  # type: ignore[return-value]


def make_instance(grid: np.ndarray, starts: np.ndarray, goals: np.ndarray, validate: bool = True) -> Instance:
    """Validate an instance and compute its heuristic (shortest-path distance) maps once."""
    grid = np.ascontiguousarray(grid, dtype=bool)
    starts = np.asarray(starts)
    goals = np.asarray(goals)
    if validate:
        validate_instance(grid, starts, goals)
    starts = starts.astype(np.int64)
    goals = goals.astype(np.int64)
    return Instance(grid, starts, goals, shortest_path_distances(grid, goals))


def _vertex_losers(claimed: np.ndarray, held: np.ndarray, vertex: np.ndarray) -> np.ndarray:
    """(m,) movers that lose a vertex conflict under ``"lowest_index"``; ``claimed`` are the movers' cells in index order.

    A cell that an agent keeps (``held``: it stands there and does not move) is lost by every mover; a cell claimed
    by movers only goes to the lowest-index one of them.
    """
    contested = np.flatnonzero(vertex & ~held)
    loser = held.copy()
    if contested.size:
        _, first = np.unique(claimed[contested], return_index=True)  # in index order, so the first is the lowest
        loser[contested] = True
        loser[contested[first]] = False
    return loser


class GridBatch:
    """State and rules of a batch of MAPF instances in one flat layout.

    Agents are rows of :attr:`layout` (a :class:`~sb3_sacha.envs.layout.RowLayout`): the agents of instance
    after instance.

    :param fov_size: side ``L`` of the square field of view (odd).
    :param num_neighbors: number ``K`` of observation slots (the agent itself and its ``K - 1`` nearest visible agents).
    :param heuristic_norm: the observation variant (:data:`~sb3_sacha.envs.config.HEURISTIC_NORMS`): ``"relative"``,
        ``"global"``, ``"relative_distance"`` or ``"relative_distance_priority"`` (docs/environment.md).
    :param vertex_conflicts: who enters a free cell that several agents move into: ``"lowest_index"`` (the agent
        with the lowest index; the others stay, as in the authors' environment) or ``"cancel_all"`` (all stay).
    """

    def __init__(self, fov_size: int = 9, num_neighbors: int = 3, heuristic_norm: str = "relative",
                 vertex_conflicts: str = DEFAULT_VERTEX_CONFLICTS) -> None:
        if fov_size < 3 or fov_size % 2 == 0:
            raise ValueError(f"fov_size must be an odd integer >= 3, got {fov_size}")
        if num_neighbors < 1:
            raise ValueError(f"num_neighbors must be >= 1, got {num_neighbors}")
        if heuristic_norm not in HEURISTIC_NORMS:
            raise ValueError(f"heuristic_norm must be one of {HEURISTIC_NORMS}, got {heuristic_norm!r}")
        if vertex_conflicts not in VERTEX_CONFLICT_RULES:
            raise ValueError(f"vertex_conflicts must be one of {VERTEX_CONFLICT_RULES}, got {vertex_conflicts!r}")
        self.fov_size = fov_size
        self.num_neighbors = num_neighbors
        self.heuristic_norm = heuristic_norm
        self.vertex_conflicts = vertex_conflicts
        self.pad = fov_size // 2
        radius = np.arange(-self.pad, self.pad + 1)
        self._win_dr = np.repeat(radius, fov_size)  # (A,) row offset of each window cell, row-major
        self._win_dc = np.tile(radius, fov_size)
        self._centre = (fov_size * fov_size) // 2
        self.instances: list[Instance] = []
        #: Which rows (agents) belong to which instance; set with the instances.
        self.layout: RowLayout
        #: Whether :meth:`observe` uses the compiled kernel (when numba is installed).
        self.use_kernel = True

    # ------------------------------------------------------------------ layout
    def set_instances(self, instances: Sequence[Instance]) -> None:
        """Replace every instance and rebuild the flat layout; agents stand on their starts."""
        if not instances:
            raise ValueError("GridBatch needs at least one instance")
        self.instances = list(instances)
        self._build_layout()

    def replace_instances(self, indices: Sequence[int], instances: Sequence[Instance]) -> None:
        """Swap in new instances at ``indices``; in place when their shapes and agent counts are unchanged."""
        same = all(
            self.instances[b].shape == inst.shape and self.instances[b].num_agents == inst.num_agents
            for b, inst in zip(indices, instances)
        )
        if not same:  # rebuild the layout, keeping where the agents of the other instances stand
            replaced = set(indices)
            positions = self.positions()
            kept = {b: (positions[rows], self.priority[rows], self._priority_base[rows])
                    for b, rows in enumerate(self.layout.slices()) if b not in replaced}
            for b, inst in zip(indices, instances):
                self.instances[b] = inst
            self._build_layout()
            for b, (cells, priority, base) in kept.items():
                self._place(b, cells)
                agents = self.layout.slice(b)
                self.priority[agents], self._priority_base[agents] = priority, base
            return
        for b, inst in zip(indices, instances):
            self.instances[b] = inst
            self._write_instance(b)

    def _build_layout(self) -> None:
        pad = self.pad
        shapes = np.array([inst.shape for inst in self.instances], dtype=np.int64)
        padded = shapes + 2 * pad
        cells = padded[:, 0] * padded[:, 1]
        self.layout = RowLayout([inst.num_agents for inst in self.instances])
        self.cell_starts = exclusive_cumsum(cells)
        self.padded_shapes = padded
        n, row_instance = self.num_agents, self.layout.row_instance
        self._rows = np.arange(n)
        width = padded[row_instance, 1]  # (n,) padded row stride of each agent's map
        self._width = width
        self._cell_base = self.cell_starts[row_instance]
        self._win_offsets = self._win_dr[None, :] * width[:, None] + self._win_dc[None, :]  # (n, A)
        deltas = np.array(ACTION_DELTAS, dtype=np.int64)
        self._move_offsets = deltas[None, :, 0] * width[:, None] + deltas[None, :, 1]  # (n, 5)
        agent_cells = cells[row_instance]
        self._hmap_base = exclusive_cumsum(agent_cells)
        self._hmap_minus_cell = self._hmap_base - self._cell_base  # add a global cell index to read the agent's map
        total = int(cells.sum())
        self._obstacle = np.ones(total, dtype=bool)
        self._occupant = np.full(total, -1, dtype=np.int64)
        self._hmap = np.empty(int(agent_cells.sum()), dtype=np.float32)
        self._hscale = np.empty(n, dtype=np.float32)  # hmap value = distance * hscale
        self._dmax = np.empty(n, dtype=np.float32)  # largest finite distance of each agent's map (>= 1)
        self.position = np.empty(n, dtype=np.int64)
        self.goal = np.empty(n, dtype=np.int64)
        #: (n,) PIBT's dynamic priority of every agent (:mod:`sb3_sacha.envs.priorities`; ties by agent index)
        self.priority = np.empty(n, dtype=np.float64)
        self._priority_base = np.empty(n, dtype=np.float64)
        # Manhattan rank of each window cell for neighbour selection, ties broken by the lower agent index.
        manhattan = np.abs(self._win_dr) + np.abs(self._win_dc)
        self._neighbor_key_base = manhattan.astype(np.int64) * (n + 1)
        for b in range(self.num_instances):
            self._write_instance(b)

    def _write_instance(self, b: int) -> None:
        inst = self.instances[b]
        pad = self.pad
        rows, cols = inst.shape
        hp, wp = self.padded_shapes[b]
        c0 = self.cell_starts[b]
        agents = self.layout.slice(b)
        r0 = agents.start
        block = np.ones((hp, wp), dtype=bool)
        block[pad : pad + rows, pad : pad + cols] = inst.grid
        self._obstacle[c0 : c0 + hp * wp] = block.ravel()
        occupant = self._occupant[c0 : c0 + hp * wp]
        occupant.fill(-1)
        distances = inst.distances
        finite = np.isfinite(distances)
        dmax = np.where(finite, distances, 0).reshape(inst.num_agents, -1).max(axis=1)
        dmax = np.maximum(dmax, 1.0).astype(np.float32)
        if self.heuristic_norm in RELATIVE_NORMS:
            scale = np.full(inst.num_agents, 1.0 / (self.fov_size - 1), dtype=np.float32)
            fill = _FAR
        else:
            scale = 1.0 / dmax
            fill = _BLOCKED
        maps = np.full((inst.num_agents, hp, wp), fill, dtype=np.float32)
        maps[:, pad : pad + rows, pad : pad + cols] = np.where(finite, distances * scale[:, None, None], fill)
        h0 = self._hmap_base[r0]
        self._hmap[h0 : h0 + maps.size] = maps.ravel()
        self._hscale[agents] = scale
        self._dmax[agents] = dmax
        self.position[agents] = self._to_cell(b, inst.starts)
        self.goal[agents] = self._to_cell(b, inst.goals)
        self._occupant[self.position[agents]] = np.arange(r0, r0 + inst.num_agents)
        start = inst.distances[np.arange(inst.num_agents), inst.starts[:, 0], inst.starts[:, 1]]
        self._priority_base[agents] = initial_priorities(np.where(np.isfinite(start), start, 0.0))
        self.priority[agents] = self._priority_base[agents]

    def _place(self, b: int, cells: np.ndarray) -> None:
        """Move the agents of instance ``b`` to ``cells`` (row, col)."""
        agents = self.layout.slice(b)
        self._occupant[self.position[agents]] = -1
        self.position[agents] = self._to_cell(b, cells)
        self._occupant[self.position[agents]] = np.arange(agents.start, agents.stop)

    def _to_cell(self, b: int, rc: np.ndarray) -> np.ndarray:
        wp = self.padded_shapes[b, 1]
        return self.cell_starts[b] + (rc[:, 0] + self.pad) * wp + (rc[:, 1] + self.pad)

    # ------------------------------------------------------------------ queries
    @property
    def num_instances(self) -> int:
        return self.layout.num_instances

    @property
    def num_agents(self) -> int:
        """The number of agents of all instances (rows of :attr:`layout`)."""
        return self.layout.num_rows

    def positions(self, rows: np.ndarray | None = None) -> np.ndarray:
        """(n, 2) (row, col) of every agent (or of ``rows``) in its own map."""
        if rows is None:
            local, width = self.position - self._cell_base, self._width
        else:
            local, width = self.position[rows] - self._cell_base[rows], self._width[rows]
        return np.stack([local // width - self.pad, local % width - self.pad], axis=1)

    def on_goal(self) -> np.ndarray:
        return self.position == self.goal

    def goal_distances(self) -> np.ndarray:
        """(n,) shortest-path distance of every agent to its goal."""
        return self._hmap[self._hmap_minus_cell + self.position] / self._hscale

    def normalized_goal_distances(self) -> np.ndarray:
        """(n,) distance to goal divided by the largest finite distance of the agent's map, in [0, 1]."""
        return self.goal_distances() / self._dmax

    # ------------------------------------------------------------------ dynamics
    def step(self, actions: np.ndarray) -> np.ndarray:
        """Apply one joint action, resolving conflicts simultaneously; return (n,) collided flags.

        A move is cancelled (the agent stays and counts as collided) when it would leave the map or enter an
        obstacle, swap cells with another agent, or end in a cell that another agent also ends in: always when that
        agent stays, and, when only movers claim the cell, for all of them (``"cancel_all"``) or all but the lowest
        index (``"lowest_index"``: the result of the authors' order, swaps first and then vertex conflicts).
        Cancellations are repeated until none is left, so blocked agents block the ones behind them.
        """
        actions = np.asarray(actions)
        if actions.shape != (self.num_agents,):
            raise ValueError(f"actions must have shape ({self.num_agents},), got {actions.shape}")
        if not np.issubdtype(actions.dtype, np.integer):
            if not np.all(np.mod(actions, 1) == 0):
                raise ValueError("actions must be integers in [0, 4]")
            actions = actions.astype(np.int64)
        if actions.size and (actions.min() < 0 or actions.max() >= N_ACTIONS):
            raise ValueError(f"actions must be integers in [0, {N_ACTIONS - 1}], got [{actions.min()}, {actions.max()}]")
        current = self.position
        target = current + self._move_offsets[self._rows, actions]
        collided = self._obstacle[target]
        target[collided] = current[collided]
        moving = target != current
        occupant = self._occupant
        size = occupant.size
        while moving.any():
            movers = np.flatnonzero(moving)
            claimed = target[movers]
            # edge conflicts: the agent in the target cell moves into the mover's cell
            other = occupant[claimed]
            occupied = other >= 0
            swap = occupied.copy()
            swap[occupied] = target[other[occupied]] == current[movers[occupied]]
            # vertex conflicts: a mover's target cell is the target of another agent (movers and stayers alike)
            vertex = np.bincount(target, minlength=size)[claimed] > 1
            if self.vertex_conflicts == "cancel_all":
                conflict = swap | vertex
            else:
                # lowest index: a cell whose agent stays, or is in a swap (so it will stay), is lost by every mover
                # into it (the authors' order, swaps before vertex conflicts, gives the same result); a cell claimed
                # by movers only goes to the lowest-index one of them
                conflict = swap
                if vertex.any():
                    swapping = np.zeros(moving.shape, dtype=bool)
                    swapping[movers[swap]] = True
                    held = occupied.copy()
                    held[occupied] = ~moving[other[occupied]] | swapping[other[occupied]]
                    conflict = conflict | (vertex & _vertex_losers(claimed, held, vertex))
            if not conflict.any():
                break
            cancelled = movers[conflict]
            target[cancelled] = current[cancelled]
            moving[cancelled] = False
            collided[cancelled] = True
        occupant[current] = -1
        occupant[target] = self._rows
        self.position = target
        self.priority = update_priorities(self.priority, self._priority_base, target == self.goal)
        return collided

    # ------------------------------------------------------------------ observation
    def observe(self, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Return ``fov`` (m, K, 3, L, L) float32 and ``neighbors`` (m, K) agent indices (-1 = empty) of ``rows``.

        Uses the compiled kernel when available, else :meth:`observe_numpy` (the same result).
        """
        if observe_fused is None or not self.use_kernel:
            return self.observe_numpy(rows)
        rows = self._rows if rows is None else np.asarray(rows, dtype=np.int64)
        side = self.fov_size
        fov = np.empty((len(rows), self.num_neighbors, 3, side, side), dtype=np.float32)
        neighbors = np.empty((len(rows), self.num_neighbors), dtype=np.int64)
        observe_fused(rows, self.position, self._width, self._obstacle, self._occupant, self._hmap, self._hmap_minus_cell,
                      self._neighbor_key_base, self.heuristic_norm in RELATIVE_NORMS,
                      self.heuristic_norm in OWN_DISTANCE_NORMS, self.heuristic_norm in PRIORITY_NORMS, self.priority,
                      np.float32(LOWER_PRIORITY_MARK), fov, neighbors)
        return fov, neighbors

    def observe_numpy(self, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Return ``fov`` (m, K, 3, L, L) float32 and ``neighbors`` (m, K) agent indices (-1 = empty) of ``rows``.

        Slot 0 is the agent itself, slots 1..K-1 its nearest other agents inside its window (Manhattan distance,
        ties by lower index). Channels, in the agent's window: obstacles (outside the map counts as obstacle),
        agents, and the heuristic map of the slot's agent. Empty slots are all zero. ``rows=None`` means all agents.
        """
        if rows is None:
            rows = self._rows
            position, win_offsets, hmap_minus_cell = self.position, self._win_offsets, self._hmap_minus_cell
        else:
            position, win_offsets, hmap_minus_cell = self.position[rows], self._win_offsets[rows], self._hmap_minus_cell
        m, k_slots, side = len(rows), self.num_neighbors, self.fov_size
        local = np.arange(m)
        window = position[:, None] + win_offsets  # (m, A) global cells
        obstacles = self._obstacle[window]
        occupants = self._occupant[window]
        occupied = occupants >= 0
        neighbors = np.full((m, k_slots), -1, dtype=np.int64)
        neighbors[:, 0] = rows
        if k_slots > 1:
            sentinel = np.iinfo(np.int64).max
            key = np.where(occupied, self._neighbor_key_base + occupants, sentinel)
            key[:, self._centre] = sentinel
            for slot in range(1, k_slots):
                best = key.argmin(axis=1)
                found = key[local, best] != sentinel
                neighbors[found, slot] = occupants[found, best[found]]
                key[local, best] = sentinel
        source = np.where(neighbors >= 0, neighbors, rows[:, None])  # empty slots read the own map, zeroed below
        hmap_index = hmap_minus_cell[source][:, :, None] + window[:, None, :]  # (m, K, A)
        heuristic = self._hmap[hmap_index]
        if self.heuristic_norm in RELATIVE_NORMS:
            reference = self._hmap[hmap_minus_cell[source] + self.position[source]]  # slot agent at its own cell
            heuristic -= reference[:, :, None]
            np.clip(heuristic, -1.0, 1.0, out=heuristic)
            if self.heuristic_norm in OWN_DISTANCE_NORMS:  # the own cell: d / (d + L - 1), d = reference * (L - 1)
                own_cell = window[:, None, :] == self.position[source][:, :, None]  # (m, K, A), one cell per slot
                heuristic[own_cell] = (reference / (reference + 1.0)).ravel()  # C order: slot by slot
        fov = np.empty((m, k_slots, 3, side * side), dtype=np.float32)
        fov[:, :, 0] = obstacles[:, None, :]
        if self.heuristic_norm in PRIORITY_NORMS:  # agents ranked below the observer, by PIBT's rule, marked lower
            below = occupied & (self.priority[np.maximum(occupants, 0)] < self.priority[rows][:, None])
            fov[:, :, 1] = np.where(below, LOWER_PRIORITY_MARK, occupied)[:, None, :]
        else:
            fov[:, :, 1] = occupied[:, None, :]
        fov[:, :, 2] = heuristic
        empty = neighbors < 0
        if empty.any():
            fov[empty] = 0.0
        return fov.reshape(m, k_slots, 3, side, side), neighbors


__all__ = ["GridBatch", "Instance", "STAY", "make_instance"]
