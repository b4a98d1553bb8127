"""Map samplers: where an environment gets its grid at every reset."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sb3_sacha.common.validation import is_integer
from sb3_sacha.envs.maps import random_grid, sample_density

#: A map source: a fixed grid, or a callable drawing one from the environment's RNG.
MapSource = np.ndarray | Callable[[np.random.Generator], np.ndarray]


def _size_pair(map_size: int | tuple[int, int]) -> tuple[int, int]:
    """``(rows, cols)`` of ``map_size`` (one side or a pair of whole numbers, each >= 1); ValueError naming it otherwise."""
    if is_integer(map_size):
        sides: tuple = (map_size, map_size)
    elif isinstance(map_size, (tuple, list, np.ndarray)) and len(map_size) == 2 and all(is_integer(v) for v in map_size):
        sides = tuple(map_size)
    else:
        raise ValueError(f"map_size must be a whole number or a (rows, cols) pair of them, got {map_size!r}")
    rows, cols = int(sides[0]), int(sides[1])
    if rows < 1 or cols < 1:
        raise ValueError(f"map_size must be positive, got {map_size}")
    return rows, cols


@dataclass(frozen=True)
class RandomGridSampler:
    """Random ``map_size`` grids; ``density=None`` draws it from the training distribution (Section VI-A)."""

    map_size: int | tuple[int, int] = 10
    density: float | None = None
    density_low: float = 0.0
    density_high: float = 0.5
    density_mode: float = 0.33

    def __post_init__(self) -> None:
        _size_pair(self.map_size)
        if self.density is not None and not 0.0 <= self.density < 1.0:
            raise ValueError(f"density must lie in [0, 1), got {self.density}")

    @property
    def shape(self) -> tuple[int, int]:
        return _size_pair(self.map_size)

    def __call__(self, rng: np.random.Generator) -> np.ndarray:
        density = self.density
        if density is None:
            density = sample_density(rng, self.density_low, self.density_high, self.density_mode)
        rows, cols = self.shape
        return random_grid(rows, cols, density, rng)


@dataclass(frozen=True)
class RoomMapSampler:
    """Random maps of rooms joined by doorways, like the MovingAI game maps (``den312d``): beyond the paper.

    The rectangle is divided recursively ("recursive division"): a region at least ``2 * min_room`` cells plus a
    wall across is cut by a wall ``wall_thickness`` cells thick, pierced by one or two doorways ``door_width`` cells
    wide, until no region can be cut. A share ``solid_rooms`` of the final rooms is then filled where that keeps the
    free cells connected and one room open (irregular dead masses and longer corridors), ``clutter`` of the remaining
    free cells become single obstacles, and only the largest 4-connected component stays free, so every start reaches every
    goal. Doorways, and the cell before and after each, are never blocked by a later wall or by the clutter.

    :param map_size: (rows, cols) of the map, or one side of a square map
    :param min_room: the least side of a room
    :param wall_thickness: the (least, greatest) thickness of a dividing wall, drawn uniformly per wall
    :param door_width: the (least, greatest) width of a doorway, drawn uniformly per doorway
    :param solid_rooms: the probability that a final room is filled
    :param clutter: the share of the free cells turned into scattered obstacles
    """

    map_size: int | tuple[int, int] = (64, 64)
    min_room: int = 6
    wall_thickness: tuple[int, int] = (1, 3)
    door_width: tuple[int, int] = (1, 3)
    solid_rooms: float = 0.3
    clutter: float = 0.03

    def __post_init__(self) -> None:
        rows, cols = _size_pair(self.map_size)
        if self.min_room < 2:
            raise ValueError(f"min_room must be at least 2, got {self.min_room}")
        for name in ("wall_thickness", "door_width"):
            low, high = getattr(self, name)
            if not 1 <= low <= high:
                raise ValueError(f"{name} must be (low, high) with 1 <= low <= high, got {(low, high)}")
        if self.door_width[1] > self.min_room:
            raise ValueError(f"door_width {self.door_width} is wider than min_room {self.min_room}")
        for name in ("solid_rooms", "clutter"):
            value = getattr(self, name)
            if not 0.0 <= value < 1.0:  # also rejects NaN
                raise ValueError(f"{name} must lie in [0, 1), got {value!r}")
        if min(rows, cols) < self.min_room:
            raise ValueError(f"map_size {(rows, cols)} is smaller than one room of min_room={self.min_room}")

    @property
    def shape(self) -> tuple[int, int]:
        return _size_pair(self.map_size)

    def __call__(self, rng: np.random.Generator) -> np.ndarray:
        from sb3_sacha.envs.instances import connected_components

        rows, cols = self.shape
        grid, doorways = np.zeros((rows, cols), dtype=bool), np.zeros((rows, cols), dtype=bool)
        rooms = self._divide(grid, doorways, rng)
        open_rooms = len(rooms)
        for index in rng.permutation(len(rooms)):
            fill = rng.random() < self.solid_rooms  # drawn for every room, so the draws do not depend on the outcomes
            if fill and open_rooms > 1:  # the last open room stays: the doorways alone are no map
                r0, c0, r1, c1 = rooms[index]
                kept = grid[r0:r1, c0:c1].copy()
                grid[r0:r1, c0:c1] |= ~doorways[r0:r1, c0:c1]
                if connected_components(grid).max() != 0:  # the room was a passage: keep it open
                    grid[r0:r1, c0:c1] = kept
                else:
                    open_rooms -= 1
        free = np.flatnonzero(~grid & ~doorways)
        grid.flat[rng.choice(free, size=round(self.clutter * free.size), replace=False)] = True
        labels = connected_components(grid)
        largest = np.argmax(np.bincount(labels[labels >= 0]))
        return labels != largest

    def _divide(self, grid: np.ndarray, doorways: np.ndarray, rng: np.random.Generator) -> list[tuple[int, int, int, int]]:
        """Cut ``grid``'s rectangle into rooms in place (walls set True) and mark each doorway with the cell before and
        after it in ``doorways``, which later walls and the clutter leave free; the rooms as (r0, c0, r1, c1), ends
        excluded."""
        rooms: list[tuple[int, int, int, int]] = []
        stack = [(0, 0, *grid.shape)]
        while stack:
            r0, c0, r1, c1 = stack.pop()
            thickness = int(rng.integers(self.wall_thickness[0], self.wall_thickness[1] + 1))
            height, width = r1 - r0, c1 - c0
            can_cut = [height >= 2 * self.min_room + thickness, width >= 2 * self.min_room + thickness]
            if not any(can_cut):
                rooms.append((r0, c0, r1, c1))
                continue
            # cut across the longer side when both can be cut, so rooms stay roughly square
            horizontal = can_cut[0] and (not can_cut[1] or height > width or (height == width and rng.random() < 0.5))
            lo, hi = (r0, r1) if horizontal else (c0, c1)
            at = int(rng.integers(lo + self.min_room, hi - self.min_room - thickness + 1))
            span = (c0, c1) if horizontal else (r0, r1)
            wall = np.ones(span[1] - span[0], dtype=bool)
            for _ in range(int(rng.integers(1, 3))):
                door = int(rng.integers(self.door_width[0], self.door_width[1] + 1))
                start = int(rng.integers(0, wall.size - door + 1))
                wall[start:start + door] = False
            before, after = max(at - 1, lo), min(at + thickness + 1, hi)
            if horizontal:
                grid[at:at + thickness, c0:c1] |= wall[None, :] & ~doorways[at:at + thickness, c0:c1]
                doorways[before:after, c0:c1] |= ~wall[None, :]
                stack += [(r0, c0, at, c1), (at + thickness, c0, r1, c1)]
            else:
                grid[r0:r1, at:at + thickness] |= wall[:, None] & ~doorways[r0:r1, at:at + thickness]
                doorways[r0:r1, before:after] |= ~wall[:, None]
                stack += [(r0, c0, r1, at), (r0, at + thickness, r1, c1)]
        return rooms
