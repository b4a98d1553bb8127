"""The row layout of a batch of MAPF instances: every agent is one row, the rows of instance after instance.

:class:`RowLayout` is the one record of which rows belong to which instance. The engine
(:class:`~sb3_sacha.envs.engine.GridBatch`), the episode rules, :class:`~sb3_sacha.envs.AgentVecEnv` (``layout``), the
curriculum's VecEnv and the callbacks (through the ``row_layout`` info of finished rows) all read it.
"""

from __future__ import annotations

import builtins
from collections.abc import Sequence

import numpy as np

__all__ = ["RowLayout", "exclusive_cumsum"]


def exclusive_cumsum(sizes: Sequence[int] | np.ndarray) -> np.ndarray:
    """(len(sizes),) int64 offset of each block when blocks of ``sizes`` are laid end to end (the first is 0).

    :param sizes: the size of each block.
    """
    sizes = np.asarray(sizes, dtype=np.int64)
    offsets = np.zeros(len(sizes), dtype=np.int64)
    np.cumsum(sizes[:-1], out=offsets[1:])
    return offsets


def _frozen(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


class RowLayout:
    """Rows of instance after instance, each instance's agents in order: row -> instance, instance -> rows.

    An immutable value: its arrays are read-only, and two layouts are equal when their agent counts are.

    :param counts: the number of agents (rows) of each instance; at least one instance, each with at least one agent.
    """

    __slots__ = ("counts", "first_row_of_rows", "row_instance", "starts")

    counts: np.ndarray
    """(B,) int64: the number of rows of each instance."""
    starts: np.ndarray
    """(B,) int64: the first row of each instance."""
    row_instance: np.ndarray
    """(n,) int64: the instance of each row."""
    first_row_of_rows: np.ndarray
    """(n,) int64: the first row of each row's instance (the ``instance_start`` of an AgentVecEnv observation)."""

    def __init__(self, counts: Sequence[int] | np.ndarray) -> None:
        given = np.asarray(counts)
        if given.ndim != 1 or given.size == 0 or not np.issubdtype(given.dtype, np.integer):
            raise ValueError(f"RowLayout needs a non-empty 1-D sequence of integer agent counts, got {counts!r}")
        if (given < 1).any():
            raise ValueError(f"RowLayout: every instance needs at least one agent, got counts {given.tolist()}")
        set_ = object.__setattr__
        set_(self, "counts", _frozen(given.astype(np.int64)))
        set_(self, "starts", _frozen(exclusive_cumsum(self.counts)))
        set_(self, "row_instance", _frozen(np.repeat(np.arange(len(self.counts), dtype=np.int64), self.counts)))
        set_(self, "first_row_of_rows", _frozen(self.starts[self.row_instance]))

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"RowLayout is immutable: cannot set {name!r}")

    # ------------------------------------------------------------------ sizes
    @property
    def num_instances(self) -> int:
        """The number of instances ``B``."""
        return len(self.counts)

    @property
    def num_rows(self) -> int:
        """The total number of rows ``n`` (agents of all instances)."""
        return len(self.row_instance)

    # ------------------------------------------------------------------ instance -> rows
    def slice(self, instance: int) -> builtins.slice:
        """The rows of ``instance``, a slice of Python ints.

        :param instance: an instance index in ``[0, B)``.
        """
        start = int(self.starts[instance])
        return slice(start, start + int(self.counts[instance]))

    def slices(self) -> list[builtins.slice]:
        """The rows of every instance, in instance order."""
        return [slice(int(start), int(start + count)) for start, count in zip(self.starts, self.counts)]

    def rows_of(self, instances: Sequence[int] | np.ndarray) -> np.ndarray:
        """(m,) int64 rows of every agent of ``instances``, in increasing order.

        :param instances: instance indices (any order, repeats allowed).
        """
        return np.flatnonzero(np.isin(self.row_instance, np.asarray(instances, dtype=np.int64)))

    def all_rows(self, flags: np.ndarray) -> np.ndarray:
        """(B,) bool: whether ``flags`` holds for every row of each instance.

        :param flags: (n,) one flag per row.
        """
        flags = np.asarray(flags)
        if flags.shape != (self.num_rows,):
            raise ValueError(f"flags must have shape ({self.num_rows},), got {flags.shape}")
        return np.add.reduceat(flags.astype(np.int64), self.starts) == self.counts

    # ------------------------------------------------------------------ value semantics
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RowLayout):
            return NotImplemented
        return np.array_equal(self.counts, other.counts)

    def __hash__(self) -> int:
        return hash(tuple(self.counts.tolist()))

    def __repr__(self) -> str:
        return f"RowLayout({self.counts.tolist()})"

    def __reduce__(self) -> tuple[type[RowLayout], tuple[list[int]]]:
        return RowLayout, (self.counts.tolist(),)
