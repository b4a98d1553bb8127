"""Map samplers: where an environment gets its grid at every reset."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sb3_sacha.envs.maps import random_grid, sample_density

#: A map source: a fixed grid, or a callable drawing one from the environment's RNG.
MapSource = np.ndarray | Callable[[np.random.Generator], np.ndarray]


def _size_pair(map_size: int | tuple[int, int]) -> tuple[int, int]:
    if isinstance(map_size, (int, np.integer)):
        rows = cols = int(map_size)
    else:
        rows, cols = (int(v) for v in map_size)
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
