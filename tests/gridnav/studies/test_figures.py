"""What the VIN sees (``agents.inspection``) and the figures of ``gridnav.studies.figures``, on 8x8 maps."""

from __future__ import annotations

import csv
import importlib.util
import json
import re
from pathlib import Path

import matplotlib.colors
import numpy as np
import pytest
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg

from agents import VIN, VINMaps, VINPolicy, vin_maps
from agents.vi_kernel import NUMBA_AVAILABLE
from agents.vin import vin_input
from attacks.evaluation import MIN_EXTRA_STEPS, choose_all, clean_runs, rollout_outcomes
from attacks.search import oracle_pool
from attacks.strategies import AttackParams
from gridnav.studies import figures
from gridnav.studies.experiment import PAPER_TABLE1, ReproduceConfig, format_table, reproduce
from gridnav_env.datasets import generate_maps, vin_author_test_set
from gridnav_env.grid import ACTIONS, path_cost
from gridnav_env.rendering import ADDED, colour
from gridnav_env.rollouts import shortest_path

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"


@pytest.fixture(scope="module")
def vin8():
    return VINPolicy.pretrained(8)


@pytest.fixture(scope="module")
def weak8(previous_vin8):
    """The previous 8x8 VIN (``tests/conftest.py``) run with K = 4 instead of 10: it still solves most maps, and
    attacks fool it now and then.

    (The shipped 8x8 VIN itself is fooled by no paper n = 2 attack on a few hundred maps, so a gallery of it
    would be empty.)
    """
    base = previous_vin8
    vin = VIN(4)
    vin.load_state_dict(base.vin.state_dict())
    return VINPolicy(vin, 8)


@pytest.fixture(scope="module")
def attacked8(weak8):
    """The weak VIN's clean runs on the generated 8x8 maps it solves (293 of 300), and its paper n = 2 outcomes."""
    maps = generate_maps(300, 8, seed=1)
    clean = clean_runs(weak8, maps)
    clean = clean.subset(np.flatnonzero(clean.reached))
    cells = choose_all(clean, "paper", 2, np.random.default_rng(0), AttackParams())
    unit = rollout_outcomes(weak8, clean, cells)
    unit["cells"] = cells
    return clean, unit


def _png(path: Path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5_000


def _overlapping(boxes: list[tuple[str, object]]) -> list[tuple[str, str]]:
    """The pairs of ``(text, window extent)`` whose boxes overlap (sharing more than a pixel's edge)."""
    out = []
    for i, (a, box_a) in enumerate(boxes):
        for b, box_b in boxes[i + 1:]:
            if min(box_a.x1, box_b.x1) - max(box_a.x0, box_b.x0) > 1 and \
                    min(box_a.y1, box_b.y1) - max(box_a.y0, box_b.y0) > 1:
                out.append((a, b))
    return out


def assert_readable(fig) -> None:
    """Rendered with the Agg canvas: on every axis no two visible tick labels overlap, nor any two axes' titles,
    nor the texts written inside the panels (annotations)."""
    FigureCanvasAgg(fig)
    renderer = fig.canvas.get_renderer()
    fig.draw(renderer)

    def extents(texts):
        return [(t.get_text(), t.get_window_extent(renderer)) for t in texts if t.get_visible() and t.get_text()]

    titles = []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            ticks = extents(axis.get_ticklabels())
            assert not _overlapping(ticks), f"tick labels overlap: {_overlapping(ticks)}"
        assert not _overlapping(extents(ax.texts)), f"texts overlap: {_overlapping(extents(ax.texts))}"
        titles += extents([ax.title, ax._left_title, ax._right_title])
    assert not _overlapping(titles), f"titles overlap: {_overlapping(titles)}"


def _grid_shape(axes) -> tuple[int, int]:
    """Rows and columns of panels laid out on a grid: the distinct tops and lefts of their boxes."""
    return (len({round(ax.get_position().y0, 3) for ax in axes}), len({round(ax.get_position().x0, 3) for ax in axes}))


def test_assert_readable_sees_overlapping_tick_labels():
    from matplotlib.figure import Figure
    fig = Figure(figsize=(3, 2))
    ax = fig.subplots()
    ax.plot([0, 150_000], [0, 1])
    ax.set_xticks(np.arange(0, 150_001, 20_000))  # the old learning curve's 8 ticks of 6 digits on 3 inches
    with pytest.raises(AssertionError, match="tick labels overlap"):
        assert_readable(fig)


# -- agents.inspection ---------------------------------------------------------------------------
def test_vin_maps_shapes_and_types(vin8):
    maps = vin_author_test_set(8)[:20]
    seen = vin_maps(vin8, maps)
    assert isinstance(seen, VINMaps) and len(seen) == 20
    for name, dtype in (("reward_map", np.float32), ("value_map", np.float32), ("action_map", np.int64)):
        arr = getattr(seen, name)
        assert arr.shape == (20, 8, 8) and arr.dtype == dtype, name
    assert seen.action_map.min() >= 0 and seen.action_map.max() < len(ACTIONS)
    one = vin_maps(vin8, maps[3])  # a single GridMap, and a list of them
    assert one.value_map.shape == (1, 8, 8) and np.array_equal(one.action_map[0], seen.action_map[3])
    np.testing.assert_allclose(one.value_map[0], seen.value_map[3], rtol=1e-5, atol=1e-4)  # a batch rounds otherwise
    assert np.array_equal(vin_maps(vin8, [maps[3], maps[4]]).action_map, seen.action_map[3:5])


def test_vin_maps_are_the_unfolded_networks_reward_and_value(vin8):
    """Checked against the network's own unfolded layers: r(h(x)) and the max over the final Q map's channels."""
    maps = vin_author_test_set(8)[:50]
    seen = vin_maps(vin8, maps)
    with torch.no_grad():
        x = vin_input(torch.from_numpy(maps.obstacles), torch.from_numpy(maps.goals.astype(np.int64)))
        reward = vin8.vin.r(vin8.vin.h(x))[:, 0].numpy()
        value = vin8.vin.q_map(x, fold=False).amax(dim=1).numpy()
    np.testing.assert_allclose(seen.reward_map, reward, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(seen.value_map, value, rtol=1e-4, atol=1e-2)


@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_action_map_is_the_policys_action_map(vin8, backend):
    """On all 1,000 of the authors' 8x8 test maps, equal at every cell.

    The numba kernel may break a float tie between two logits otherwise than torch (VINPolicy's docstring);
    none occurs on these maps, so equality is required.
    """
    if backend == "numba" and not NUMBA_AVAILABLE:
        pytest.skip("numba is not installed (the fast extra)")
    maps = vin_author_test_set(8)
    policy = VINPolicy(vin8.vin, 8, backend=backend)
    np.testing.assert_array_equal(vin_maps(policy, maps).action_map, policy.action_maps(maps.obstacles, maps.goals))


def test_vin_maps_refuses_other_sizes_and_non_policies(vin8):
    with pytest.raises(ValueError, match="16x16 but this VIN was trained for 8x8"):
        vin_maps(vin8, generate_maps(2, 16, seed=0))
    with pytest.raises(TypeError, match="must be an agents.VINPolicy"):
        vin_maps(vin8.vin, vin_author_test_set(8)[:2])


# -- figures ------------------------------------------------------------------------------------------
def test_fig1_takes_the_largest_cost_gap(weak8, attacked8, tmp_path):
    clean, _ = attacked8
    i, shortest, best = figures.fig1_map(clean, search=40)
    # Independently: one Dijkstra path per map, its cost against the VIN's.
    gaps = [clean.cost[j] - path_cost(shortest_path(clean.maps[j])) for j in range(40)]
    assert i == int(np.argmax(gaps)) and gaps[i] > 0
    assert best == pytest.approx(path_cost(shortest_path(clean.maps[i])))
    assert tuple(shortest[0]) == clean.maps[i].start and tuple(shortest[-1]) == clean.maps[i].goal
    assert figures.draw_fig1(weak8, clean, tmp_path / "fig1.png", search=40) == i
    assert _png(tmp_path / "fig1.png")


def test_fig1_title_says_what_the_paths_drawn_show(weak8, vin8, attacked8):
    clean, _ = attacked8
    fig, i = figures.fig1_figure(clean, search=40)
    title = fig.axes[0].get_title()
    shortest = shortest_path(clean.maps[i])
    gap, moves = clean.cost[i] - path_cost(shortest), clean.steps[i] - (len(shortest) - 1)
    assert gap > 0 and "along a costlier path than" in title and f"cost +{gap:.2f}" in title
    assert ("as many moves" if moves == 0 else f"{moves} more moves") in title
    labels = {t.get_text() for t in fig.axes[0].get_legend().get_texts()}
    assert f"shortest path: {len(shortest) - 1} moves, cost {path_cost(shortest):.2f}" in labels
    assert f"VIN's path: {clean.steps[i]} moves, cost {clean.cost[i]:.2f}" in labels
    # The shipped VIN takes a shortest path on every one of these maps: the title must not claim otherwise.
    optimal = clean_runs(vin8, generate_maps(40, 8, seed=1))
    assert all(optimal.cost[j] <= path_cost(shortest_path(optimal.maps[j])) + 1e-9 for j in range(40))
    fig, i = figures.fig1_figure(optimal, search=40)
    title = fig.axes[0].get_title()
    assert "costlier path" not in title and "not along" not in title
    same = np.array_equal(optimal.paths[i], shortest_path(optimal.maps[i]))
    assert ("along a shortest path" if same else "along another path of the same cost") in title
    assert "on none of the first 40 test maps is the VIN's path\ncostlier than a shortest one" in title


def _panel_cell(ax) -> tuple[int, int]:
    return tuple(int(v) for v in re.match(r"candidate \d+ \((\d+), (\d+)\)", ax.get_title()).groups())


def test_fig2_titles_and_legend_follow_the_candidates_drawn(weak8, attacked8):
    clean, _ = attacked8
    cands, hits = figures.fig2_candidates(weak8, clean, AttackParams(), search=40)
    fig, chosen = figures.fig2_figure(weak8, clean, cands, hits, 5)
    index, rule = figures.fig2_map(hits)
    assert chosen == index and rule == "the first map where some of them fool the VIN and some do not"
    assert rule in fig._suptitle.get_text()
    verdicts = []
    for ax in fig.axes[1:]:
        cell = _panel_cell(ax)
        after = weak8.plan([clean.maps[chosen].with_obstacles([cell])])[0]  # independently, the VIN again
        fooled = not after.reached or after.steps >= clean.steps[chosen] + MIN_EXTRA_STEPS
        verdict = ax.get_title().split("\n")[1]
        assert verdict.startswith("fooled") == fooled and verdict.startswith("not fooled") == (not fooled)
        assert f"moves {clean.steps[chosen]} -> {after.steps}" in ax.get_title()
        verdicts.append(fooled)
        # The added cell is an added obstacle (purple), not a candidate cross.
        assert (ax.images[0].get_array()[cell] == ADDED).all()
        assert not [line for line in ax.get_lines() if line.get_marker() == "x"]
        lines = {line.get_label(): line for line in ax.get_lines()}
        assert matplotlib.colors.same_color(lines["VIN before"].get_color(), colour("clean_path"))
        assert matplotlib.colors.same_color(lines["VIN after"].get_color(), colour("attacked_path"))
        assert matplotlib.colors.same_color(lines["start"].get_color(), colour("start"))
    assert any(verdicts) and not all(verdicts)  # as the suptitle says
    crosses = [line for line in fig.axes[0].get_lines() if line.get_marker() == "x"]
    assert len(crosses) == 1 and crosses[0].get_xydata()[:, ::-1].astype(int).tolist() == cands[chosen].tolist()
    legend = fig.legends[0]
    entries = dict(zip([t.get_text() for t in legend.get_texts()], legend.legend_handles))
    candidate, added = entries["top-5 candidate"], entries["added obstacle"]
    assert candidate.get_marker() == "x" and matplotlib.colors.same_color(candidate.get_color(), colour("candidate"))
    assert added.get_marker() == "s" and matplotlib.colors.same_color(added.get_markerfacecolor(), tuple(ADDED / 255))
    assert "VIN after: its last cell (goal not reached)" in entries  # a fooled VIN stuck at its start stays visible
    # Readable at page width: the map and its 5 candidates on 2 rows of 3, 11 pt titles, nothing overlapping.
    assert len(fig.axes) == 6 and _grid_shape(fig.axes) == (2, 3)
    assert all(ax.title.get_fontsize() >= 11 for ax in fig.axes) and fig.get_figwidth() <= 10
    assert_readable(fig)
    with pytest.raises(ValueError, match="hits disagrees with the VIN's rollout"):
        figures.fig2_figure(weak8, clean, cands, ~hits, 5)


def test_fig2_says_so_when_no_candidate_fools_the_vin(vin8):
    clean = clean_runs(vin8, generate_maps(30, 8, seed=1))
    cands, hits = figures.fig2_candidates(vin8, clean, AttackParams(), search=30)
    assert not hits.any()  # the shipped 8x8 VIN is not fooled by one top-5 cell on these maps
    fig, chosen = figures.fig2_figure(vin8, clean, cands, hits, 5)
    assert chosen == 0 and "none of them fools the VIN on any of the first 30 test maps" in fig._suptitle.get_text()
    assert all(ax.get_title().split("\n")[1].startswith("not fooled") for ax in fig.axes[1:])


def test_fig2_map_rule():
    mixed = np.array([[False] * 5, [True] * 5, [True, False, False, False, False]])
    assert figures.fig2_map(mixed) == (2, "the first map where some of them fool the VIN and some do not")
    index, rule = figures.fig2_map(mixed[:2])
    assert index == 1 and rule.startswith("the first map where all of them fool the VIN; on none of the first 2")
    assert figures.fig2_map(mixed[:1]) == (0, "none of them fools the VIN on any of the first 1 test maps")


def test_fig4_shows_the_first_successes(weak8, vin8, attacked8, tmp_path):
    clean, unit = attacked8
    successes = np.flatnonzero(unit["success_steps"])
    assert len(successes) >= 2  # the weak VIN is fooled on a few of these maps
    shown = figures.draw_fig4(weak8, clean, unit, tmp_path / "fig4.png")
    assert np.array_equal(shown, successes[: figures.GALLERY_SIZE]) and _png(tmp_path / "fig4.png")
    for i in shown:  # each shown attack is a success: goal not reached or >= 3 more moves
        assert not unit["reached_after"][i] or unit["steps_after"][i] >= clean.steps[i] + MIN_EXTRA_STEPS
    with pytest.raises(ValueError, match="do not belong to this VIN"):
        figures.draw_fig4(vin8, clean, unit, tmp_path / "other.png")  # the full VIN is not fooled there
    none = {**unit, "success_steps": np.zeros_like(unit["success_steps"])}
    assert len(figures.draw_fig4(weak8, clean, none, tmp_path / "empty.png")) == 0
    assert _png(tmp_path / "empty.png")


def test_value_map_figure(weak8, attacked8, tmp_path):
    clean, unit = attacked8
    i = int(np.flatnonzero(unit["success_steps"])[0])
    figures.draw_value_map(weak8, clean.maps[i], unit["cells"][i], tmp_path / "value.png")
    assert _png(tmp_path / "value.png")
    far = [m for m in clean.maps if max(abs(m.start[0] - m.goal[0]), abs(m.start[1] - m.goal[1])) > 1]
    grid_map = far[0]
    ring = [(grid_map.start[0] + dr, grid_map.start[1] + dc) for dr, dc in ACTIONS.tolist()]
    with pytest.raises(ValueError, match="cannot reach the goal"):  # walling the start in leaves nothing to plan
        figures.draw_value_map(weak8, grid_map, ring, tmp_path / "walled.png")
    with pytest.raises(ValueError, match="start or the goal"):
        figures.draw_value_map(weak8, grid_map, [grid_map.goal], tmp_path / "goal.png")


def test_heatmap_cells_are_the_oracles_queries(weak8, attacked8, tmp_path):
    clean, unit = attacked8
    index = np.flatnonzero(unit["success_steps"])[:2]
    classes, mask = figures.cell_outcomes(weak8, clean, index)
    pool, valid = oracle_pool(clean.subset(index))
    for row, i in enumerate(index):
        assert mask[row].sum() == valid[row].sum() and (classes[row][mask[row]] >= 0).all()
        assert (classes[row][~mask[row]] == -1).all()
        # Independently, cell by cell: plan on the map with that cell added.
        for cell in pool[row][valid[row]].tolist()[:12]:
            after = weak8.plan([clean.maps[int(i)].with_obstacles([cell])])[0]
            fooled = not after.reached or after.steps >= clean.steps[i] + MIN_EXTRA_STEPS
            assert (classes[row][tuple(cell)] >= 2) == fooled
            assert (classes[row][tuple(cell)] == 3) == (not after.reached)
    oracle = {"success_steps": np.isin(np.arange(len(clean.steps)), [5, 9])}
    assert figures.heatmap_maps(clean, oracle, 3).tolist() == [5, 9, 0]
    assert figures.heatmap_maps(clean, None, 2).tolist() == [0, 1]
    figures.draw_heatmaps(weak8, clean, index, AttackParams(), tmp_path / "heat.png")
    assert _png(tmp_path / "heat.png")


def test_reproduce_writes_the_figures_and_the_same_numbers(tmp_path):
    small = dict(size=8, map_set_size=1_100, train_maps=1_000, test_maps=60, n_values=(2,), methods=("paper",),
                 attacks="all", progress=False)
    reproduce(ReproduceConfig(out_dir=str(tmp_path / "with"), **small), log=lambda *_: None)
    reproduce(ReproduceConfig(out_dir=str(tmp_path / "without"), figures=False, **small), log=lambda *_: None)
    for name in figures.FIGURE_FILES:
        if name == "recall_curve_n2.png":  # needs the oracle2 unit's pair detector, shipped at 28x28 only
            assert not (tmp_path / "with" / name).exists()
            continue
        assert _png(tmp_path / "with" / name), name
        assert not (tmp_path / "without" / name).exists()
    assert (tmp_path / "with" / "table1.csv").read_bytes() == (tmp_path / "without" / "table1.csv").read_bytes()
    # results.json is the same but for the wall-clock seconds that every --attacks all row records.
    with_, without = (re.sub(r'"seconds": [0-9.e+-]+', "", (tmp_path / d / "results.json").read_text())
                      for d in ("with", "without"))
    assert with_ == without
    # The paper reports Table 1 at 28x28 only: nothing of it beside an 8x8 run.
    results = json.loads((tmp_path / "with" / "results.json").read_text())
    assert results["paper_table1"] == {}
    rows = list(csv.DictReader((tmp_path / "with" / "table1.csv").open()))
    assert rows and all(r["paper_success"] == "" for r in rows)
    table = format_table(results)
    assert "| paper method (n of top-5) | 2 |" in table and table.splitlines()[2].endswith("| n/a |")
    assert "the paper reports Table 1 for 28x28 maps only and this run is 8x8" in table
    paper_ax = figures.fig3_figure(results).axes[1]
    assert not paper_ax.axison and not paper_ax.get_lines()
    assert "28x28 maps only;\nthis run is 8x8" in paper_ax.texts[0].get_text()
    # At 28x28 the paper's numbers are drawn, those of the run's n.
    results28 = {**results, "config": {**results["config"], "size": 28},
                 "paper_table1": {m: {str(n): v for n, v in t.items()} for m, t in PAPER_TABLE1.items()}}
    paper_ax = figures.fig3_figure(results28).axes[1]
    lines = {line.get_label(): line for line in paper_ax.get_lines()}
    assert lines["paper method (n of top-5) (paper)"].get_ydata().tolist() == [PAPER_TABLE1["paper"][2]]


def test_vin_value_map_example(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("vin_value_map", EXAMPLES / "vin_value_map.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    assert example.main(["--size", "8", "--index", "3", "--out", str(tmp_path / "v.png")]) == 0
    assert "the authors' 8x8 test map 3" in capsys.readouterr().out and _png(tmp_path / "v.png")
    path = tmp_path / "maps.npz"
    generate_maps(5, 8, seed=2).save(path)
    grid_map = generate_maps(5, 8, seed=2)[4]
    free = [tuple(c) for c in np.argwhere(~grid_map.obstacles).tolist() if tuple(c) not in (grid_map.start,
                                                                                           grid_map.goal)]
    cell = f"{free[0][0]},{free[0][1]}"
    assert example.main(["--maps", str(path), "--index", "4", "--cells", cell, "--out", str(tmp_path / "w.png")]) == 0
    assert _png(tmp_path / "w.png")
    assert example.main(["--size", "8", "--index", "1000", "--out", str(tmp_path / "x.png")]) == 2
    assert "--index must be in 0..999" in capsys.readouterr().err


def test_pair_recall_figure_draws_the_learned_attacks_first_successes(tmp_path):
    # Five maps. The learned pair attack's first success: steps on pairs 1 and 3; cost on 2, 2 and 20 (past the
    # four tries drawn). The oracle fools 4 maps under steps and all 5 under cost; beam 1 and 2 of them.
    unit = {"success_steps": np.array([1, 1, 1, 1, 0], bool), "success_cost": np.ones(5, bool),
            "learned2_queries_steps": np.array([1, 3, 0, 0, 0]), "learned2_queries_cost": np.array([2, 2, 20, 0, 0]),
            "beam_queries": np.array([50, 52, 54, 56, 58]), "beam_success_steps": np.array([1, 0, 0, 0, 0], bool),
            "beam_success_cost": np.array([1, 1, 0, 0, 0], bool), "queries": np.full(5, 1000)}
    fig = figures.pair_recall_figure(unit, tries=4)
    for ax, learned, beam, oracle in zip(fig.axes, ([20, 20, 40, 40], [0, 40, 40, 40]), (20, 40), (80, 100)):
        curve, point, ceiling = ax.get_lines()
        assert curve.get_xdata().tolist() == [1, 2, 3, 4] and curve.get_ydata().tolist() == learned
        assert point.get_xdata().tolist() == [54.0] and point.get_ydata().tolist() == [beam]
        assert list(ceiling.get_ydata()) == [oracle, oracle]
        assert "1,000 queries/map" in ceiling.get_label()
    assert "5 test maps" in fig.get_suptitle()
    figures.draw_pair_recall_curve(unit, tmp_path / "n2.png", tries=4)
    assert _png(tmp_path / "n2.png")


# -- learning curves, the recall curve, the trade-off and the leaderboard's maps: what is drawn ---------------
DOCS_DATA = Path(__file__).resolve().parents[3] / "docs" / "data"


def test_learning_curve_ticks_are_short_and_apart(tmp_path):
    rows = list(csv.DictReader((DOCS_DATA / "ppo_28x28.curve.csv").open()))
    x, success = [int(r["timesteps"]) for r in rows], [float(r["success"]) for r in rows]
    fig = figures.learning_curve_figure(x, success, xlabel="environment steps", title="PPO 28x28")
    curve, best = fig.axes[0].get_lines()
    assert curve.get_xdata().tolist() == x and curve.get_ydata() == pytest.approx([100 * v for v in success])
    j = int(np.argmax(success))
    assert best.get_xdata().tolist() == [x[j]] and best.get_label() == f"best {100 * success[j]:.1f}%"
    assert_readable(fig)
    labels = [t.get_text() for t in fig.axes[0].get_xticklabels() if t.get_text()]
    assert "200k" in labels and "800k" in labels and len(labels) <= 7
    for x in ([0, 25008, 50016, 75024, 100032, 125040, 150016], list(range(1, 17))):  # DQN 8x8; epochs
        fig = figures.learning_curve_figure(x, [0.5] * len(x), xlabel="x", title="t")
        assert_readable(fig)
        ticks = [v for v in fig.axes[0].get_xticks() if x[0] <= v <= x[-1]]
        assert all(float(v).is_integer() for v in ticks) and len(ticks) <= 7
    # As gridnav train ppo|dqn draws it beside the model, from the curve.csv it writes.
    figures.draw_baseline_curve(DOCS_DATA / "ppo_28x28.curve.csv", tmp_path / "c.png", "ppo", 28, 200)
    assert _png(tmp_path / "c.png")
    assert figures.baseline_curve_title("ppo", 28, 200) == "PPO 28x28: greedy success on 200 held-out maps"


def _first_success(queries: list[int]) -> dict[str, np.ndarray]:
    q = np.array(queries)
    return {"success_steps": q > 0, "success_cost": q > 0, "queries": np.where(q > 0, q, 99),
            "queries_cost": np.where(q > 0, q, 99)}


def test_recall_curve_legend_is_below_the_panels():
    curves = {"learned": _first_success([1, 2, 0, 0]), "random": _first_success([5, 0, 0, 0])}
    oracle = {"success_steps": np.array([1, 1, 1, 0], bool), "success_cost": np.ones(4, bool),
              "queries": np.full(4, 500)}
    fig = figures.recall_curve_figure(curves, oracle, queries=(1, 2, 5, 10))
    assert len(fig.axes) == 2 and [ax.get_title() for ax in fig.axes] == ["steps: success within q queries",
                                                                          "cost: success within q queries"]
    for ax, top in zip(fig.axes, (75, 100)):
        learned, random, ceiling = ax.get_lines()
        assert learned.get_ydata().tolist() == [25, 50, 50, 50] and random.get_ydata().tolist() == [0, 0, 25, 25]
        assert list(ceiling.get_ydata()) == [top, top] and ax.get_legend() is None
    assert_readable(fig)
    legend = fig.legends[0].get_window_extent(fig.canvas.get_renderer())
    assert {t.get_text() for t in fig.legends[0].get_texts()} == {"learned detector", "random",
                                                                  "oracle, 500 queries/map"}
    for ax in fig.axes:  # the legend is off every panel, so off the oracle's line
        box = ax.get_window_extent(fig.canvas.get_renderer())
        assert legend.y1 <= box.y0 or legend.x1 <= box.x0 or legend.x0 >= box.x1


def _victim(name: str, authors: float, steps: float, cost: float) -> dict:
    from attacks.statistics import wilson_interval
    unit = {c: {"success": v, "ci95": list(wilson_interval(round(500 * v), 500))}
            for c, v in (("steps", steps), ("cost", cost))}
    return {"name": name, "agent": "vin", "authors_success": authors, "held_out_success": authors,
            "test_maps": 500, "units": {"oracle/n=1": unit}}


def test_tradeoff_names_every_victim_in_one_legend_and_nothing_over_the_points():
    from gridnav.studies.quality import tradeoff_figure
    # Two runs whose epochs end on the same point as another victim: the labels used to be written over each other.
    victims = [_victim("shipped", 0.980, 0.026, 0.082), _victim("vin_28x28_robust.pt", 0.988, 0.022, 0.046),
               _victim("vin_28x28_v1.pt", 0.975, 0.026, 0.096)]
    victims += [_victim(f"vin_28x28_robust3.epoch00{e}.pt", a, s, c) for e, a, s, c in
                ((1, 0.968, 0.05, 0.232), (2, 0.98, 0.036, 0.078), (3, 0.988, 0.022, 0.046))]
    victims += [_victim(f"vin_28x28_robust5.epoch00{e}.pt", a, s, c) for e, a, s, c in
                ((1, 0.976, 0.03, 0.204), (2, 0.987, 0.014, 0.046))]
    results = {"settings": {"test_maps": 500}, "victims": {str(i): v for i, v in enumerate(victims)}}
    fig = tradeoff_figure(results)
    assert len(fig.axes) == 2 and fig.axes[0].get_title() == "steps criterion (half the shipped VIN's: 1.30%)"
    assert fig.axes[1].get_title() == "cost criterion (half the shipped VIN's: 4.10%)"
    for ax, criterion in zip(fig.axes, ("steps", "cost")):
        assert not ax.texts  # every name is in the legend
        lines = {line.get_label(): line for line in ax.get_lines()}
        run = lines["robust3, epochs 1-3"]
        assert run.get_xdata() == pytest.approx([96.8, 98.0, 98.8])
        assert run.get_ydata() == pytest.approx([100 * v["units"]["oracle/n=1"][criterion]["success"]
                                                 for v in victims[3:6]])
        assert lines["shipped VIN"].get_marker() == "*"
        assert matplotlib.colors.same_color(lines["shipped VIN"].get_color(), "tab:red")
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert {"robust3, epochs 1-3", "robust5, epochs 1-2", "shipped VIN", "robust", "v1",
            "half the shipped VIN's success", "a run's first epoch", "a run's last epoch"} == set(labels)
    assert_readable(fig)


def test_leaderboard_map_panels_are_a_grid_in_the_palettes_colours():
    from gridnav.studies.leaderboard import heatmap_figure
    grid_map = generate_maps(1, 8, seed=3)[0]
    path = np.asarray(shortest_path(grid_map))
    free = np.argwhere(~grid_map.obstacles)
    panels = []
    for j, name in enumerate(("vin", "robust", "gppn", "fcn", "ppo", "dqn")):
        steps, cost = np.zeros((8, 8), bool), np.zeros((8, 8), bool)
        steps[tuple(free[j])] = True
        cost[tuple(free[j])] = cost[tuple(free[j + 6])] = True
        panels.append({"name": name, "path": path, "steps": steps, "cost": cost})
    fig = heatmap_figure(grid_map.obstacles, grid_map.start, grid_map.goal, panels, "held-out map 0")
    assert len(fig.axes) == 6 and _grid_shape(fig.axes) == (2, 3) and fig.get_figwidth() <= 10
    for j, ax in enumerate(fig.axes):
        assert ax.get_title() == f"{panels[j]['name']}: 1 / 2 cells" and ax.title.get_fontsize() >= 11
        image = ax.images[0].get_array()
        assert tuple(image[tuple(free[j])]) == pytest.approx(colour("fooled_steps"))  # steps over cost
        assert tuple(image[tuple(free[j + 6])]) == pytest.approx(colour("fooled_cost"))
        obstacle = tuple(np.argwhere(grid_map.obstacles)[0])
        assert tuple(image[obstacle]) == pytest.approx(colour("obstacle"))
        lines = {line.get_label(): line for line in ax.get_lines()}
        assert lines["clean path"].get_xdata().tolist() == path[:, 1].tolist()
        assert matplotlib.colors.same_color(lines["start"].get_color(), colour("start"))
        assert matplotlib.colors.same_color(lines["goal"].get_color(), colour("goal"))
    assert {t.get_text() for t in fig.legends[0].get_texts()} == {"clean path", "start", "goal", "fools it: steps",
                                                                  "fools it: cost only"}
    assert_readable(fig)
