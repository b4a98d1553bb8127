"""RowLayout: the invariants of the row -> instance / instance -> rows bookkeeping, and that the engine, the VecEnv,
the curriculum's VecEnv and the step infos all share one."""

from __future__ import annotations

import functools
import pickle

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from sb3_sacha.common.callbacks import finished_episodes
from sb3_sacha.envs import AgentVecEnv, CurriculumVecEnv, POMAPFEnv, RowLayout
from sb3_sacha.envs.layout import exclusive_cumsum

counts_lists = st.lists(st.integers(1, 9), min_size=1, max_size=12)


@given(counts_lists)
def test_rows_are_instance_after_instance(counts: list[int]) -> None:
    layout = RowLayout(counts)
    assert layout.num_instances == len(counts) and layout.num_rows == sum(counts)
    assert layout.counts.tolist() == counts and layout.counts.dtype == np.int64
    assert layout.starts[0] == 0 and (layout.starts[1:] == layout.starts[:-1] + layout.counts[:-1]).all()
    assert layout.starts[-1] + layout.counts[-1] == layout.num_rows
    assert (np.diff(layout.row_instance) >= 0).all()
    assert np.bincount(layout.row_instance, minlength=len(counts)).tolist() == counts


@given(counts_lists)
def test_every_row_maps_to_its_instance_and_back(counts: list[int]) -> None:
    layout = RowLayout(counts)
    rows = np.arange(layout.num_rows)
    first = layout.first_row_of_rows
    assert (first == layout.starts[layout.row_instance]).all()
    assert ((first <= rows) & (rows < first + layout.counts[layout.row_instance])).all()
    slices = layout.slices()
    assert slices == [layout.slice(b) for b in range(len(counts))]
    assert np.concatenate([rows[s] for s in slices]).tolist() == rows.tolist()  # a partition, in order
    for b, s in enumerate(slices):
        assert isinstance(s.start, int) and (layout.row_instance[s] == b).all()


@given(counts_lists, st.data())
def test_rows_of_and_all_rows_agree_with_the_slices(counts: list[int], data: st.DataObject) -> None:
    layout = RowLayout(counts)
    chosen = data.draw(st.lists(st.integers(0, len(counts) - 1), max_size=2 * len(counts)))
    expected = [row for b in sorted(set(chosen)) for row in range(layout.slice(b).start, layout.slice(b).stop)]
    assert layout.rows_of(chosen).tolist() == expected
    flags = np.asarray(data.draw(st.lists(st.booleans(), min_size=layout.num_rows, max_size=layout.num_rows)))
    assert layout.all_rows(flags).tolist() == [bool(flags[s].all()) for s in layout.slices()]


@given(counts_lists, counts_lists)
def test_a_layout_is_an_immutable_value(counts: list[int], other: list[int]) -> None:
    layout = RowLayout(counts)
    assert layout == RowLayout(np.array(counts)) and hash(layout) == hash(RowLayout(counts))
    assert (layout == RowLayout(other)) == (counts == other)
    assert pickle.loads(pickle.dumps(layout)) == layout and repr(layout) == f"RowLayout({counts})"
    for array in (layout.counts, layout.starts, layout.row_instance, layout.first_row_of_rows):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 5
    with pytest.raises(AttributeError, match="immutable"):
        layout.counts = np.ones(1, dtype=np.int64)  # type: ignore[misc]


@given(st.lists(st.integers(0, 50), max_size=10))
def test_exclusive_cumsum_gives_block_offsets(sizes: list[int]) -> None:
    assert exclusive_cumsum(sizes).tolist() == [sum(sizes[:k]) for k in range(len(sizes))]


@pytest.mark.parametrize("counts", [[], [2, 0], [3, -1], [1.5], [True], [[1, 2]], "ab"])
def test_bad_counts_are_refused(counts: object) -> None:
    with pytest.raises(ValueError, match="RowLayout"):
        RowLayout(counts)  # type: ignore[arg-type]


@given(counts_lists)
def test_all_rows_needs_one_flag_per_row(counts: list[int]) -> None:
    layout = RowLayout(counts)
    with pytest.raises(ValueError, match="shape"):
        layout.all_rows(np.ones(layout.num_rows + 1, dtype=bool))


# ---------------------------------------------------------------------------------------------------------- sharing
def envs(*counts: int, max_steps: int = 50) -> AgentVecEnv:
    """One fixed instance per count on an open 5 x 5 map: agents start on the top row, their goals on the bottom row."""
    grid = np.zeros((5, 5), dtype=bool)

    def make(n: int) -> POMAPFEnv:
        cols = np.arange(n)
        starts, goals = np.stack([np.zeros(n, int), cols], axis=1), np.stack([np.full(n, 4), cols], axis=1)
        return POMAPFEnv(grid, starts, goals, fov_size=3, max_episode_steps=max_steps)

    return AgentVecEnv([functools.partial(make, n) for n in counts])


def test_the_vec_env_the_engine_and_the_observation_share_the_layout() -> None:
    venv = envs(2, 3, 1)
    obs = venv.reset()
    layout = venv.layout
    assert layout == RowLayout([2, 3, 1]) and [view.rows for view in venv.instance_views()] == layout.slices()
    assert obs["instance_start"][:, 0].tolist() == layout.first_row_of_rows.tolist()
    assert venv.agent_instance is layout.row_instance and venv.env_row_starts is layout.starts
    assert venv.agent_counts is layout.counts
    assert [env.layout for env in venv.envs] == [RowLayout([n]) for n in (2, 3, 1)]


def test_finished_rows_carry_the_layout_and_each_episode_is_reported_once() -> None:
    venv = envs(2, 3, 1, max_steps=2)
    venv.reset()
    venv.step(np.full(venv.num_envs, 4))
    _, _, dones, infos = venv.step(np.full(venv.num_envs, 4))
    assert dones.all()
    assert [info["instance"] for info in infos] == venv.layout.row_instance.tolist()
    assert all(info["row_layout"] is venv.layout for info in infos)
    found = finished_episodes(infos)
    assert [row for row, _ in found] == venv.layout.starts.tolist()
    assert [metrics["num_agents"] for _, metrics in found] == [2, 3, 1]


def test_rows_without_a_layout_are_episodes_of_their_own() -> None:
    metrics = {"num_agents": 4, "success": True}
    assert finished_episodes([{"episode_metrics": metrics}, {}, {"episode_metrics": metrics}]) == [(0, metrics), (2, metrics)]


def test_the_curriculum_exposes_each_epochs_layout() -> None:
    env = CurriculumVecEnv(num_rows=6, num_agents=2, map_size=5, density=0.0, max_episode_steps=8, epoch_steps=16,
                           seed=0)
    env.reset()
    assert env.layout is env.venv.layout
    assert env.layout.counts.tolist() == [task.num_agents for task in env.tasks] and env.layout.num_rows == 6
