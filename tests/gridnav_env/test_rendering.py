"""What the env's frames, text and window and :func:`gridnav_env.plotting.plot_map` draw: obstacles an attack added
apart from the map's own, checked pixel by pixel."""

from __future__ import annotations

import json
import re

import gymnasium as gym
import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread

from attacks import ObstacleAttackWrapper
from gridnav_env import GridMap, GridNavEnv, rendering
from gridnav_env.grid import with_border
from gridnav_env.plotting import plot_map
from gridnav_env.rendering import ADDED, FREE, OBSTACLE, render_ansi, render_rgb


def open_map(size: int = 8, start=(1, 1), goal=(6, 6)) -> GridMap:
    return GridMap.create(with_border(np.zeros((size, size), dtype=bool)), start, goal)


def centre_colours(frame: np.ndarray, cell: int) -> np.ndarray:
    """The colour at the centre of every cell of a frame: ``(H, W, 3)``."""
    return frame[cell // 2 :: cell, cell // 2 :: cell]


def cells_of(mask: np.ndarray) -> set[tuple[int, int]]:
    return {tuple(c) for c in np.argwhere(mask).tolist()}


@pytest.mark.parametrize("seed", [0, 7])
def test_attack_wrapper_frames_draw_added_obstacles_apart(seed):
    env = ObstacleAttackWrapper(gym.make("GridNav-8x8-v1", render_mode="rgb_array"), victim="vin", n_obstacles=2)
    obs, info = env.reset(seed=seed)
    base = env.unwrapped
    added = {tuple(c) for c in info["attack"]["cells"]}
    assert len(added) == 2
    assert cells_of(base.added_obstacles) == added
    assert all(obs[0][c] == 1 for c in added)  # still obstacles to the agent
    colours = centre_colours(env.render(), base.cell_size)
    is_added = (colours == ADDED).all(axis=-1)
    is_plain = (colours == OBSTACLE).all(axis=-1)
    assert cells_of(is_added) == added
    own = base.grid_map.obstacles.copy()
    for c in added:
        own[c] = False
    assert own.any() and cells_of(is_plain) == cells_of(own)  # the map's own obstacles: the plain colour, all
    env.close()


def test_attack_wrapper_text_marks_added_obstacles():
    env = ObstacleAttackWrapper(gym.make("GridNav-8x8-v1", render_mode="ansi"), victim="vin", n_obstacles=2)
    _, info = env.reset(seed=0)
    rows = env.render().splitlines()
    chars = np.array([list(r) for r in rows])
    assert cells_of(chars == "X") == {tuple(c) for c in info["attack"]["cells"]}
    own = env.unwrapped.grid_map.obstacles & ~env.unwrapped.added_obstacles
    assert cells_of(chars == "#") == cells_of(own)


def test_add_obstacles_is_remembered_until_reset():
    env = GridNavEnv(8, render_mode="rgb_array")
    m = open_map()
    env.reset(options={"map": m})
    assert not env.added_obstacles.any()
    assert not (centre_colours(env.render(), env.cell_size) == ADDED).all(axis=-1).any()
    env.add_obstacles([(3, 3)])
    env.add_obstacles([(4, 5), (3, 3), (0, 0)])  # (3, 3) again and a border cell: neither is new
    assert cells_of(env.added_obstacles) == {(3, 3), (4, 5)}
    colours = centre_colours(env.render(), env.cell_size)
    assert cells_of((colours == ADDED).all(axis=-1)) == {(3, 3), (4, 5)}
    assert (colours[0, 0] == OBSTACLE).all()
    env.added_obstacles[2, 2] = True  # a copy: the env's record is not changed through it
    assert cells_of(env.added_obstacles) == {(3, 3), (4, 5)}
    env.reset(options={"map": m})
    assert not env.added_obstacles.any()
    colours = centre_colours(env.render(), env.cell_size)
    assert (colours[3, 3] == FREE).all() and not (colours == ADDED).all(axis=-1).any()


def test_human_window_draws_added_obstacles_apart():
    env = GridNavEnv(8, render_mode="human")
    env.reset(options={"map": open_map()})
    env.add_obstacles([(2, 4)])
    env.render()
    colours = centre_colours(np.asarray(env._viewer.image.get_array()), env.cell_size)
    assert cells_of((colours == ADDED).all(axis=-1)) == {(2, 4)}
    assert (colours[0, 3] == OBSTACLE).all()
    env.close()


def test_frames_refuse_a_bad_added_mask():
    m = open_map().with_obstacles([(3, 3)])
    free = np.zeros((8, 8), dtype=bool)
    free[2, 2] = True
    with pytest.raises(ValueError, match=r"added must mark obstacles of the map only, got free cell \(2, 2\)"):
        render_rgb(m, m.start, 4, free)
    with pytest.raises(ValueError, match=r"added must be None or a bool array of the map's shape \(8, 8\)"):
        render_ansi(m, m.start, np.zeros((8, 8), dtype=np.int64))
    ok = np.zeros((8, 8), dtype=bool)
    ok[3, 3] = True
    assert render_ansi(m, m.start, ok).splitlines()[3][3] == "X"


# -- plot_map ---------------------------------------------------------------------------------------
def colours_in(png) -> set[tuple[int, int, int]]:
    img = imread(png)
    return {tuple(c) for c in np.round(img[..., :3] * 255).astype(int).reshape(-1, 3).tolist()}


def test_plot_map_then_plt_savefig_saves_the_map(tmp_path):
    plt.close("all")
    m = open_map().with_obstacles([(3, 3), (3, 4)])
    ax = plot_map(m, [[m.start, (2, 2), (3, 2)]])
    assert ax is plt.gca()
    plt.savefig(tmp_path / "map.png")
    img = imread(tmp_path / "map.png")
    assert img[..., :3].std() > 0.05  # not a blank page
    found = colours_in(tmp_path / "map.png")
    assert tuple(OBSTACLE.tolist()) in found and tuple(FREE.tolist()) in found
    assert tuple(ADDED.tolist()) not in found
    plt.close("all")


def test_plot_map_draws_added_obstacles_apart(tmp_path):
    plt.close("all")
    m = open_map()
    attacked = m.with_obstacles([(4, 4)])
    for added in ([(4, 4)], attacked.obstacles & ~m.obstacles):  # cells, or a mask like GridNavEnv.added_obstacles
        fig, ax = plt.subplots()
        assert plot_map(attacked, added=added, ax=ax) is ax
        image = ax.images[0].get_array()
        assert (image[4, 4] == ADDED).all() and (image[0, 0] == OBSTACLE).all() and (image[3, 3] == FREE).all()
        handles, labels = ax.get_legend_handles_labels()
        proxy = handles[labels.index("added obstacle")]
        assert matplotlib.colors.same_color(proxy.get_markerfacecolor(), tuple(ADDED / 255))
        fig.savefig(tmp_path / "added.png")
        assert tuple(ADDED.tolist()) in colours_in(tmp_path / "added.png")
        plt.close(fig)
    ax = plot_map(m, ax=plt.figure().add_subplot())
    assert "added obstacle" not in ax.get_legend_handles_labels()[1]
    plt.close("all")


@pytest.mark.parametrize("kwargs, message", [
    ({"added": [(8, 1)]}, r"added must be cells of the 8x8 map, got \(8, 1\)"),
    ({"added": [(1.5, 2)]}, r"added must be \(row, col\) int pairs"),
    ({"added": np.zeros((7, 7), dtype=bool)}, r"added as a mask must have the map's shape \(8, 8\)"),
    ({"marked": [(1, -1)]}, r"marked must be cells of the 8x8 map, got \(1, -1\)"),
])
def test_plot_map_refuses_cells_off_the_map(kwargs, message):
    fig = plt.figure()
    with pytest.raises(ValueError, match=message):
        plot_map(open_map(), ax=fig.add_subplot(), **kwargs)
    plt.close(fig)


@pytest.mark.parametrize("mode", ["rgb_array", "ansi"])
def test_vector_attack_frames_draw_added_obstacles_apart(mode):
    from attacks import VectorObstacleAttack

    envs = VectorObstacleAttack(gym.make_vec("GridNav-8x8-v1", num_envs=3, render_mode=mode), victim="vin",
                                n_obstacles=2)
    _, info = envs.reset(seed=1)
    frames = envs.render()
    for i, frame in enumerate(frames):
        added = {tuple(c) for c in info["attack"]["cells"][i]}
        assert len(added) == 2
        if mode == "ansi":
            chars = np.array([list(r) for r in frame.splitlines()])
            assert cells_of(chars == "X") == added
        else:
            colours = centre_colours(frame, frame.shape[0] // 8)
            assert cells_of((colours == ADDED).all(axis=-1)) == added
            assert (colours == OBSTACLE).all(axis=-1).any()  # the map's own obstacles keep the plain colour
    envs.close()


# -- one colour legend ---------------------------------------------------------------------------------------
def test_palette_is_one_legend_with_css_hex():
    roles = {"free", "obstacle", "added", "start", "goal", "clean_path", "attacked_path", "shortest_path",
             "candidate", "fooled_steps", "fooled_cost"}
    assert roles <= set(rendering.PALETTE)
    for role, rgb in rendering.PALETTE.items():
        assert len(rgb) == 3 and all(isinstance(c, int) and 0 <= c <= 255 for c in rgb), role
        assert re.fullmatch(r"#[0-9a-f]{6}", rendering.PALETTE_HEX[role])
        assert matplotlib.colors.to_rgb(rendering.PALETTE_HEX[role]) == pytest.approx(rendering.colour(role))
    # The frames' colours are the palette's, those the frames have always had.
    assert rendering.PALETTE_HEX["goal"] == "#28aa3c" and rendering.PALETTE_HEX["added"] == "#965ac8"
    assert (rendering.GOAL == rendering.PALETTE["goal"]).all() and (rendering.ADDED == rendering.PALETTE["added"]).all()
    assert (rendering.AGENT == rendering.PALETTE["start"]).all() and (FREE == rendering.PALETTE["free"]).all()
    served = rendering.palette_hex()
    served["goal"] = "#000000"  # a fresh dict: changing it changes nothing
    assert rendering.PALETTE_HEX["goal"] == "#28aa3c" and json.loads(json.dumps(rendering.palette_hex()))
    with pytest.raises(TypeError):
        rendering.PALETTE["goal"] = (0, 0, 0)


def test_plot_map_and_the_rgb_frame_draw_each_role_in_one_colour():
    """The same map with an added obstacle, as the env's ``rgb_array`` frame (agent at the start) and as
    plot_map: free cells, obstacles, the added obstacle, the start (the agent) and the goal alike."""
    m = open_map(start=(1, 1), goal=(6, 6)).with_obstacles([(3, 3)])
    attacked = m.with_obstacles([(4, 5)])
    added = attacked.obstacles & ~m.obstacles
    cell = 8
    frame = centre_colours(render_rgb(attacked, attacked.start, cell_size=cell, added=added), cell)
    fig = Figure()
    ax = plot_map(attacked, added=added, ax=fig.add_subplot())
    image = ax.images[0].get_array()
    for where in ((2, 2), (0, 0), (3, 3), (4, 5)):  # free, the border, the map's own obstacle, the added one
        assert tuple(image[where]) == tuple(frame[where]), where
    lines = {line.get_label(): line for line in ax.get_lines()}
    for role, where in (("start", attacked.start), ("goal", attacked.goal)):
        marker = lines[role]
        assert (marker.get_xdata()[0], marker.get_ydata()[0]) == (where[1], where[0])
        assert matplotlib.colors.to_rgb(marker.get_color()) == pytest.approx(tuple(frame[where] / 255)), role
    handles, labels = ax.get_legend_handles_labels()
    assert matplotlib.colors.same_color(handles[labels.index("added obstacle")].get_markerfacecolor(),
                                        tuple(frame[4, 5] / 255))
    # Paths: the clean path, then the attacked one, in the palette's colours.
    ax = plot_map(attacked, {"before": [(1, 1), (2, 2)], "after": [(1, 1), (1, 2)]}, ax=Figure().add_subplot())
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert matplotlib.colors.to_rgb(lines["before"].get_color()) == pytest.approx(rendering.colour("clean_path"))
    assert matplotlib.colors.to_rgb(lines["after"].get_color()) == pytest.approx(rendering.colour("attacked_path"))
