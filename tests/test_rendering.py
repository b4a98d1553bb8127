"""Tests for sb3_sacha.envs.rendering (pure array rendering: text and RGB)."""

from __future__ import annotations

import builtins

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_sacha.envs import rendering
from sb3_sacha.envs.pictures import MAX_PICTURE_PIXELS, check_picture_size
from sb3_sacha.envs.rendering import (
    BACKGROUND,
    FOV_BACKGROUND,
    GRID_LINE,
    OBSTACLE,
    agent_colors,
    goal_colors,
    render_ansi,
    render_rgb,
    save_image,
)


@pytest.fixture
def small_state():
    """A 4 x 5 grid with two obstacles and three agents (agent 2 stands on its goal)."""
    grid = np.zeros((4, 5), dtype=bool)
    grid[0, 0] = True
    grid[2, 3] = True
    positions = np.array([[1, 1], [3, 4], [0, 4]])
    goals = np.array([[3, 0], [1, 2], [0, 4]])
    return grid, positions, goals


def centre(img: np.ndarray, cell: tuple[int, int], cell_size: int) -> np.ndarray:
    r, c = cell
    return img[r * cell_size + cell_size // 2, c * cell_size + cell_size // 2]


# --- agent_colors ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [0, 1, 9, 10, 64, 200])
def test_agent_colors_shape_dtype_distinct(n):
    colors = agent_colors(n)
    assert colors.shape == (n, 3)
    assert colors.dtype == np.uint8
    assert len({tuple(c) for c in colors.tolist()}) == n


def test_agent_colors_stable_prefix():
    assert np.array_equal(agent_colors(64)[:10], agent_colors(10))
    assert np.array_equal(agent_colors(64), agent_colors(64))


def test_agent_colors_far_from_greys_and_fixed_colours():
    colors = agent_colors(256).astype(int)
    chroma = colors.max(axis=1) - colors.min(axis=1)
    assert chroma.min() >= 60, "an agent colour is too close to a grey"
    for fixed in (BACKGROUND, OBSTACLE, GRID_LINE, FOV_BACKGROUND, np.array([0, 0, 0]), np.array([255, 255, 255])):
        dist = np.linalg.norm(colors - fixed.astype(int), axis=1)
        assert dist.min() > 60
    # consecutive agents must be clearly different
    assert np.linalg.norm(np.diff(colors[:64], axis=0), axis=1).min() > 40


@pytest.mark.parametrize("bad", [-1, 2.5, True, "3"])
def test_agent_colors_bad_n(bad):
    with pytest.raises(ValueError):
        agent_colors(bad)


# --- render_ansi ----------------------------------------------------------------------------------------------------
def test_ansi_layout_and_symbols(small_state):
    grid, positions, goals = small_state
    text = render_ansi(grid, positions, goals)
    lines = text.split("\n")
    assert len(lines) == 4
    assert all(len(line) == 5 for line in lines)
    assert lines[0] == "@...*"
    assert lines[1] == ".Ab.."
    assert lines[2] == "...@."
    assert lines[3] == "a...B"


def test_ansi_accepts_int_grid_and_lists(small_state):
    grid, positions, goals = small_state
    assert render_ansi(grid.astype(np.int8), positions.tolist(), goals.tolist()) == render_ansi(grid, positions, goals)


def test_ansi_no_agents():
    grid = np.array([[0, 1], [0, 0]])
    assert render_ansi(grid, np.zeros((0, 2), int), np.zeros((0, 2), int)) == ".@\n.."


def test_ansi_agent_hides_goal_lowest_index_on_top():
    grid = np.zeros((1, 3), dtype=bool)
    # agent 1 stands on agent 0's goal; agents 0 and 2 share a cell (lowest index shown)
    positions = np.array([[0, 2], [0, 0], [0, 2]])
    goals = np.array([[0, 0], [0, 1], [0, 1]])
    assert render_ansi(grid, positions, goals) == "BbA"


def test_ansi_64_agents_cycle_and_color():
    rng = np.random.default_rng(0)
    grid = np.zeros((16, 16), dtype=bool)
    cells = rng.choice(256, size=128, replace=False)
    cells = np.stack([cells // 16, cells % 16], axis=1)
    positions, goals = cells[:64], cells[64:]
    text = render_ansi(grid, positions, goals)
    assert all(len(line) == 16 for line in text.split("\n"))
    assert text[positions[27, 0] * 17 + positions[27, 1]] == "B"  # 27 % 26 == 1
    assert text[goals[63, 0] * 17 + goals[63, 1]] == "l"  # 63 % 26 == 11
    colored = render_ansi(grid, positions, goals, color=True)
    assert "\x1b[" in colored
    r, g, b = agent_colors(64)[27]
    assert f"\x1b[1;38;2;{r};{g};{b}mB\x1b[0m" in colored
    assert colored.count("\n") == 15


# --- render_rgb -----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cell_size", [1, 3, 5, 12, 17])
def test_rgb_shape_dtype(small_state, cell_size):
    grid, positions, goals = small_state
    img = render_rgb(grid, positions, goals, cell_size=cell_size)
    assert img.shape == (4 * cell_size, 5 * cell_size, 3)
    assert img.dtype == np.uint8


@pytest.mark.parametrize("cell_size", [1, 3, 12, 16])
def test_rgb_cell_colours(small_state, cell_size):
    grid, positions, goals = small_state
    img = render_rgb(grid, positions, goals, cell_size=cell_size)
    colors = agent_colors(3)
    fills = goal_colors(colors)
    assert np.array_equal(centre(img, (0, 0), cell_size), OBSTACLE)
    assert np.array_equal(centre(img, (2, 3), cell_size), OBSTACLE)
    assert np.array_equal(centre(img, (2, 0), cell_size), BACKGROUND)
    assert np.array_equal(centre(img, (1, 1), cell_size), colors[0])  # agent 0
    assert np.array_equal(centre(img, (3, 4), cell_size), colors[1])  # agent 1
    assert np.array_equal(centre(img, (0, 4), cell_size), colors[2])  # agent 2 on its goal
    assert np.array_equal(centre(img, (3, 0), cell_size), fills[0])  # goal of agent 0
    assert np.array_equal(centre(img, (1, 2), cell_size), fills[1])  # goal of agent 1
    # a whole obstacle cell is the obstacle colour, a whole empty cell is background or grid line
    block = img[0:cell_size, 0:cell_size].reshape(-1, 3)
    assert (block == OBSTACLE).all()
    block = img[2 * cell_size : 3 * cell_size, 0:cell_size].reshape(-1, 3)
    assert np.all((block == BACKGROUND).all(axis=1) | (block == GRID_LINE).all(axis=1))


def test_rgb_goal_outline_and_agent_on_goal(small_state):
    grid, positions, goals = small_state
    cs = 20
    img = render_rgb(grid, positions, goals, cell_size=cs)
    colors = agent_colors(3)
    # the goal square of agent 0 (cell (3, 0)) is outlined in the full colour: walk from its centre to the left edge
    row = img[3 * cs + cs // 2, 0:cs]
    assert any(np.array_equal(px, colors[0]) for px in row)
    # agent 2 stands on its goal: the corner of its cell still shows the goal square's outline or fill
    block = img[0:cs, 4 * cs : 5 * cs].reshape(-1, 3)
    assert any(np.array_equal(px, goal_colors(colors)[2]) or np.array_equal(px, colors[2]) for px in block[: cs * 3])


def test_rgb_fov_shading(small_state):
    grid, positions, goals = small_state
    cs = 10
    plain = render_rgb(grid, positions, goals, cell_size=cs)
    img = render_rgb(grid, positions, goals, cell_size=cs, fov=(0, 3))  # agent 0 at (1, 1): rows/cols 0..2
    assert np.array_equal(centre(img, (2, 2), cs), FOV_BACKGROUND)
    assert np.array_equal(centre(img, (0, 2), cs), FOV_BACKGROUND)
    assert np.array_equal(centre(img, (0, 0), cs), OBSTACLE)  # obstacles stay dark
    assert np.array_equal(centre(img, (2, 4), cs), BACKGROUND)  # outside the window
    assert np.array_equal(centre(img, (3, 1), cs), BACKGROUND)
    assert np.array_equal(centre(img, (1, 1), cs), agent_colors(3)[0])
    # the window border is drawn in the agent's colour
    assert np.array_equal(img[3 * cs - 1, 2 * cs + cs // 2], agent_colors(3)[0])
    # cells outside the window are untouched
    assert np.array_equal(img[:, 3 * cs :], plain[:, 3 * cs :])


def test_rgb_fov_clipped_at_border(small_state):
    grid, positions, goals = small_state
    img = render_rgb(grid, positions, goals, cell_size=6, fov=(1, 5))  # agent 1 at (3, 4)
    assert img.shape == (24, 30, 3)
    assert np.array_equal(centre(img, (1, 2), 6), goal_colors(agent_colors(3))[1])
    assert np.array_equal(centre(img, (2, 2), 6), FOV_BACKGROUND)
    assert np.array_equal(centre(img, (0, 1), 6), BACKGROUND)


def test_rgb_trails(small_state):
    grid, positions, goals = small_state
    cs = 12
    trails = [np.array([[2, 1], [2, 2], [1, 2]]), None, np.zeros((0, 2), int)]
    img = render_rgb(grid, positions, goals, cell_size=cs, trails=trails)
    color = agent_colors(3)[0]
    assert np.array_equal(centre(img, (2, 1), cs), color)
    assert np.array_equal(centre(img, (2, 2), cs), color)
    # halfway between (2, 1) and (2, 2) the line passes
    assert np.array_equal(img[2 * cs + cs // 2, 2 * cs], color)
    # the goal square drawn over the trail's last cell keeps its fill at the centre
    assert np.array_equal(centre(img, (1, 2), cs), goal_colors(agent_colors(3))[1])
    # untouched cell
    assert np.array_equal(centre(img, (3, 2), cs), BACKGROUND)


def test_rgb_accepts_float_integral_cells(small_state):
    grid, positions, goals = small_state
    a = render_rgb(grid, positions.astype(float), goals.astype(np.float32), cell_size=4)
    b = render_rgb(grid, positions, goals, cell_size=4)
    assert np.array_equal(a, b)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"grid": np.zeros(5)},
        {"grid": np.zeros((0, 3))},
        {"grid": np.array([["a", "b"], ["c", "d"]])},
        {"positions": np.zeros((3, 3), int)},
        {"positions": np.zeros(6, int)},
        {"positions": np.array([[0.5, 1], [1, 1], [2, 2]])},
        {"positions": np.array([[4, 0], [1, 1], [2, 2]])},
        {"positions": np.array([[0, -1], [1, 1], [2, 2]])},
        {"goals": np.zeros((2, 2), int)},
        {"cell_size": 0},
        {"cell_size": 2.0},
        {"fov": (3, 3)},
        {"fov": (0, 0)},
        {"fov": 5},
        {"fov": (0, 2.5)},
        {"trails": [np.zeros((2, 2), int)]},
        {"trails": [np.zeros((2, 3), int), None, None]},
        {"trails": [np.array([[9, 9]]), None, None]},
    ],
)
def test_rgb_bad_inputs_raise(small_state, kwargs):
    grid, positions, goals = small_state
    args = {"grid": grid, "positions": positions, "goals": goals, **kwargs}
    with pytest.raises(ValueError):
        render_rgb(**args)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"grid": np.zeros((2, 2, 2))},
        {"positions": np.zeros((3, 1), int)},
        {"goals": np.array([[0, 9], [1, 1], [2, 2]])},
    ],
)
def test_ansi_bad_inputs_raise(small_state, kwargs):
    grid, positions, goals = small_state
    args = {"grid": grid, "positions": positions, "goals": goals, **kwargs}
    with pytest.raises(ValueError):
        render_ansi(**args)


def test_rgb_many_agents_fast_enough():
    rng = np.random.default_rng(1)
    grid = rng.random((64, 64)) < 0.1
    free = np.flatnonzero(~grid.ravel())
    cells = rng.choice(free, size=128, replace=False)
    cells = np.stack([cells // 64, cells % 64], axis=1)
    trails = [np.stack([np.full(5, r), np.clip(np.arange(c, c + 5), 0, 63)], axis=1) for r, c in cells[:64]]
    img = render_rgb(grid, cells[:64], cells[64:], cell_size=8, trails=trails, fov=(5, 11))
    assert img.shape == (512, 512, 3)


# --- save_image -----------------------------------------------------------------------------------------------------
def test_save_image_round_trip(tmp_path, small_state):
    pil = pytest.importorskip("PIL.Image")
    grid, positions, goals = small_state
    img = render_rgb(grid, positions, goals, cell_size=7)
    path = tmp_path / "state.png"
    save_image(path, img)
    with pil.open(path) as loaded:
        assert loaded.format == "PNG"
        assert loaded.mode == "RGB"
        back = np.asarray(loaded)
    assert np.array_equal(back, img)
    save_image(str(tmp_path / "str_path.png"), img)
    assert (tmp_path / "str_path.png").stat().st_size > 0


@pytest.mark.parametrize("bad", [np.zeros((4, 4), np.uint8), np.zeros((4, 4, 2), np.uint8), np.zeros((4, 4, 3), float)])
def test_save_image_bad_array(tmp_path, bad):
    with pytest.raises(ValueError):
        save_image(tmp_path / "x.png", bad)


def test_save_image_without_pillow(tmp_path, monkeypatch):
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "PIL" or name.startswith("PIL."):
            raise ImportError("No module named 'PIL'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(ImportError, match=r"sb3-sacha\[render\]"):
        rendering.save_image(tmp_path / "x.png", np.zeros((2, 2, 3), np.uint8))


@given(rows=st.integers(1, 600), cols=st.integers(1, 600))
@settings(max_examples=60, deadline=None)
def test_the_largest_cell_size_named_fits_and_one_more_does_not(rows: int, cols: int) -> None:
    with pytest.raises(ValueError, match="use at most") as refused:
        check_picture_size((rows, cols), 10**6)
    largest = int(str(refused.value).rsplit(" ", 1)[1])
    check_picture_size((rows, cols), largest)  # accepted
    assert rows * cols * largest**2 <= MAX_PICTURE_PIXELS < rows * cols * (largest + 1) ** 2
