"""The paper's figures and what the VIN sees.

Fig. 1 (the VIN's path beside a shortest path), Fig. 2 (a map and its top-5
candidates), Fig. 3 (success against n), Fig. 4 (a gallery of successful
n = 2 attacks), the VIN's reward, value and action maps before and after an
attack, and vulnerability heat maps (the exhaustive one-obstacle oracle cell
by cell beside the paper's score). Every map figure chooses its maps by a
rule stated in its docstring and its title.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from matplotlib.colors import TwoSlopeNorm
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import EngFormatter, MaxNLocator

from agents.inspection import vin_maps
from agents.policy import VINPolicy
from attacks.evaluation import MIN_EXTRA_STEPS, CleanRuns, attacked_maps, clean_runs, rollout_outcomes
from attacks.scoring import candidate_mask, rank_candidates, top_candidates, vulnerability_scores
from attacks.search import evaluate_sets, oracle_pool
from attacks.strategies import STRATEGY_LABELS, AttackParams
from gridnav_env.datasets import MapDataset
from gridnav_env.grid import ACTIONS, COST_TOLERANCE, GridMap, path_cost, path_costs
from gridnav_env.planning import default_budgets
from gridnav_env.plotting import ADDED, colour, plot_map
from gridnav_env.rollouts import optimal_rollouts
from gridnav_env.storage import atomic_path

from .beyond import (
    BEYOND_LABELS,
    CURVE_METHODS,
    CURVE_QUERIES,
    ORACLE2_KEY,
    ORACLE2_LABEL,
    PAIR_TRIES,
    found_within,
    recall_curve,
)
from .protocol import PAPER_TABLE1_SIZE

#: Test maps searched for a Fig. 2 example on which a top-5 candidate succeeds.
FIG2_SEARCH = 300

#: Fig. 2's panels a row (the whole map, then each candidate added alone), and the size of its text: at 120 dpi
#: the figure is about 1,120 px wide, shown in a ~740 px page column.
FIG2_COLUMNS, FIG2_FONT = 3, 11

#: Test maps searched for the Fig. 1 example (the largest cost gap between the VIN's path and a shortest path).
FIG1_SEARCH = 100

#: Successful attacks shown in the Fig. 4 gallery.
GALLERY_SIZE = 6

#: The unit of the Table 1 run whose successes Fig. 4 shows and whose first success the value-map figure shows.
GALLERY_UNIT = "paper/n=2"

#: The unit of ``--attacks all`` whose per-map outcomes choose the heat maps' maps.
ORACLE_UNIT = "oracle/n=1"

#: Test maps shown in the vulnerability heat maps.
HEATMAP_MAPS = 3

#: Files :func:`draw_figures` may write.
FIGURE_FILES = ("fig1_vin_path.png", "fig2_candidates.png", "fig3_success.png", "fig4_gallery.png",
                "vin_value_map.png", "vulnerability_heatmaps.png", "recall_curve.png", "recall_curve_n2.png")


def _savefig(fig: Figure, path: Path) -> None:
    with atomic_path(path, kind="PNG") as tmp:  # its temporary: .NAME.<pid>-<random>.tmp.png, in the run's journal
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight", metadata={"Software": None})


def draw_figures(
    policy: VINPolicy, clean: CleanRuns, results: dict, params: AttackParams, out_dir: Path,
    outcomes: dict[str, dict[str, np.ndarray]] | None = None, heatmaps: bool = False,
) -> list[Path]:
    """Write the figures of a Table 1 run to ``out_dir``; return the paths written.

    Always ``fig1_vin_path.png``, ``fig2_candidates.png`` and ``fig3_success.png``;
    with the per-map ``outcomes`` of unit :data:`GALLERY_UNIT` also
    ``fig4_gallery.png`` and ``vin_value_map.png``; with ``heatmaps`` (the
    ``--attacks all`` run) also ``vulnerability_heatmaps.png``, its maps chosen
    by the outcomes of unit :data:`ORACLE_UNIT` where there are any, and ``recall_curve.png`` with its recall
    units; with the learned pair attack's arrays in unit :data:`gridnav.studies.beyond.ORACLE2_KEY` also
    ``recall_curve_n2.png``.
    """
    out_dir = Path(out_dir)
    outcomes = outcomes or {}
    written = [out_dir / "fig1_vin_path.png", out_dir / "fig2_candidates.png", out_dir / "fig3_success.png"]
    draw_fig1(policy, clean, written[0])
    cands, hits = fig2_candidates(policy, clean, params)
    draw_fig2(policy, clean, cands, hits, params.top_k, written[1])
    _draw_fig3(results, written[2])
    unit = outcomes.get(GALLERY_UNIT)
    if unit is not None:
        written.append(out_dir / "fig4_gallery.png")
        shown = draw_fig4(policy, clean, unit, written[-1])
        i = int(shown[0]) if len(shown) else 0
        written.append(out_dir / "vin_value_map.png")
        rule = "the first map of Fig. 4" if len(shown) else f"no {GALLERY_UNIT} attack succeeded; the first map's"
        draw_value_map(policy, clean.maps[i], unit["cells"][i], written[-1],
                       title=f"What the VIN sees on test map {i}, before and after the paper's n = 2 attack ({rule})")
    if heatmaps:
        written.append(out_dir / "vulnerability_heatmaps.png")
        draw_heatmaps(policy, clean, heatmap_maps(clean, outcomes.get(ORACLE_UNIT)), params, written[-1])
    curves = {m: outcomes[f"{m}-curve/n=1"] for m in CURVE_METHODS if f"{m}-curve/n=1" in outcomes}
    if curves:
        written.append(out_dir / "recall_curve.png")
        draw_recall_curve(curves, outcomes.get(ORACLE_UNIT), written[-1])
    pairs = outcomes.get(ORACLE2_KEY)
    if pairs is not None and "learned2_queries_steps" in pairs:
        written.append(out_dir / "recall_curve_n2.png")
        draw_pair_recall_curve(pairs, written[-1])
    return written


def draw_recall_curve(
    curves: dict[str, dict[str, np.ndarray]], oracle: dict[str, np.ndarray] | None, path: Path,
    queries=CURVE_QUERIES,
) -> None:
    """:func:`recall_curve_figure` as a PNG at ``path``."""
    _savefig(recall_curve_figure(curves, oracle, queries), path)


def recall_curve_figure(
    curves: dict[str, dict[str, np.ndarray]], oracle: dict[str, np.ndarray] | None, queries=CURVE_QUERIES,
) -> Figure:
    """Attack success against queries per map, one line per ordering, one panel per criterion; one legend below
    the panels, off the oracle's line.

    ``curves``: ordering name (a key of :data:`gridnav.studies.beyond.CURVE_METHODS`) -> the per-map arrays of its
    first-success unit; ``oracle``: the oracle unit's, drawn as the ceiling (or None).
    """
    fig = Figure(figsize=(10, 4.2), layout="constrained")
    axes = fig.subplots(1, 2, sharey=False)
    for ax, criterion in zip(axes, ("steps", "cost")):
        for name, per_map in curves.items():
            ax.plot(queries, [100 * v for v in recall_curve(per_map, criterion, queries)], marker="o",
                    label=CURVE_METHODS[name])
        if oracle is not None:
            top = 100 * float(oracle[f"success_{criterion}"].mean())
            ax.axhline(top, color="black", linestyle="--", linewidth=1,
                       label=f"oracle, {float(oracle['queries'].mean()):.0f} queries/map")
        ax.set_xscale("log")
        ax.set_xticks(list(queries), [str(q) for q in queries])
        ax.set_xlabel("queries per map (cells tried one at a time)")
        ax.set_ylabel(f"attack success, {criterion} criterion (%)")
        ax.set_title(f"{criterion}: success within q queries")
        ax.grid(alpha=0.3)
    _legend_below(fig, axes[:1], ncol=3)  # off the panels: inside, it covered the oracle's line
    n = len(next(iter(curves.values()))["success_steps"])
    fig.suptitle(f"One added obstacle, {n:,} test maps: success against queries")
    return fig


def draw_pair_recall_curve(unit: dict[str, np.ndarray], path: Path, tries: int = PAIR_TRIES) -> None:
    """:func:`pair_recall_figure` as a PNG at ``path``."""
    _savefig(pair_recall_figure(unit, tries), path)


def pair_recall_figure(unit: dict[str, np.ndarray], tries: int = PAIR_TRIES) -> Figure:
    """Two added obstacles: the learned pair attack's success against the pairs it tried, one panel per criterion.

    ``unit``: the per-map arrays of the two-obstacle unit (``oracle2/n=2`` of ``--attacks ...,oracle2``): the
    pair oracle's ``success_*`` (drawn as the ceiling), ``learned2_queries_*`` (the pair detector's first
    success, 0 for none) and beam search's ``beam_*`` (one point at its mean queries a map). The same axes as
    :func:`draw_recall_curve`'s one-obstacle figure.
    """
    queries = np.arange(1, tries + 1)
    fig = Figure(figsize=(10, 4.2), layout="constrained")
    axes = fig.subplots(1, 2, sharey=False)
    n = len(unit["success_steps"])
    for ax, criterion in zip(axes, ("steps", "cost")):
        hit = found_within(unit[f"learned2_queries_{criterion}"], queries)
        oracle = float(unit[f"success_{criterion}"].mean())
        ax.plot(queries, 100 * hit.mean(axis=1), marker="o", ms=3, label="pair detector, pairs tried in turn")
        ax.plot([float(unit["beam_queries"].mean())], [100 * float(unit[f"beam_success_{criterion}"].mean())],
                marker="s", linestyle="none", color="tab:green", label=f"{BEYOND_LABELS['beam']}, n = 2")
        ax.axhline(100 * oracle, color="black", linestyle="--", linewidth=1,
                   label=f"{ORACLE2_LABEL}, {float(unit['queries'].mean()):,.0f} queries/map")
        ax.set_xscale("log")
        ticks = [1, 2, 5, 10, 20, 50, 100]
        ax.set_xticks(ticks, [str(t) for t in ticks])
        ax.set_xlabel("queries per map (pairs tried one at a time)")
        ax.set_ylabel(f"attack success, {criterion} criterion (%)")
        ax.set_title(f"{criterion}: success within q queries")
        ax.grid(alpha=0.3)
    _legend_below(fig, axes[:1], ncol=3)
    fig.suptitle(f"Two added obstacles, {n:,} test maps: success against queries")
    return fig


def _legend_below(fig: Figure, axes, extra: dict | None = None, ncol: int | None = None, skip=(),
                  fontsize: float = 9) -> None:
    """One legend for all ``axes`` (plus ``extra`` label -> handle), below them: off every map.

    ``fig`` must use the constrained layout, which makes room for the legend outside the axes.
    """
    handles: dict = {}
    for ax in np.ravel(axes):
        for handle, label in zip(*ax.get_legend_handles_labels()):
            if label not in skip:
                handles.setdefault(label, handle)
    handles.update(extra or {})
    fig.legend(list(handles.values()), list(handles), loc="outside lower center",
               ncol=min(ncol or len(handles), len(handles)), fontsize=fontsize, frameon=False)


# -- Fig. 1: the VIN's path and a shortest path ------------------------------------------------------
def fig1_map(clean: CleanRuns, search: int = FIG1_SEARCH) -> tuple[int, np.ndarray, float]:
    """The Fig. 1 map: among the first ``search`` maps, the largest cost of the VIN's path over a shortest path.

    Ties go to the smaller index (so where no path is costlier, map 0).

    Returns:
        ``(index, shortest path (L, 2), its cost)``.
    """
    m = min(search, len(clean.steps))
    if m < 1:
        raise ValueError("clean holds no maps")
    maps = clean.maps[:m]
    traj, steps, _ = optimal_rollouts(maps.obstacles, maps.starts, maps.goals)
    best = path_costs(traj, steps)
    gap = np.where(clean.reached[:m], clean.cost[:m] - best, -np.inf)  # a map the VIN fails shows no "VIN path"
    i = int(np.argmax(gap))
    return i, traj[i, : steps[i] + 1], float(best[i])


def fig1_title(clean: CleanRuns, i: int, shortest: np.ndarray, best: float, searched: int) -> str:
    """Fig. 1's title: what the VIN's path on map ``i`` is beside ``shortest`` (cost ``best``), from the paths drawn.

    The map is the one of the largest cost gap among the first ``searched`` maps (:func:`fig1_map`), so
    where that gap is zero no VIN path among them is costlier than a shortest one.
    """
    if not clean.reached[i]:
        return (f"Fig. 1: the VIN does not reach the goal ({clean.steps[i]} moves)\n"
                f"test map {i}: the VIN solves none of the first {searched} test maps")
    gap = float(clean.cost[i]) - best
    if gap > COST_TOLERANCE:
        moves = int(clean.steps[i]) - (len(shortest) - 1)
        more = f"{moves} more moves" if moves > 0 else "as many moves" if moves == 0 else f"{-moves} fewer moves"
        return (f"Fig. 1: the VIN reaches the goal along a costlier path than\n"
                f"a shortest one ({more}, cost +{gap:.2f}); test map {i}:\n"
                f"the largest cost gap among the first {searched} test maps")
    which = "a shortest path" if np.array_equal(clean.paths[i], shortest) else "another path of the same cost"
    return (f"Fig. 1: the VIN reaches the goal along {which}\n"
            f"test map {i}: on none of the first {searched} test maps is the VIN's path\n"
            "costlier than a shortest one")


def fig1_figure(clean: CleanRuns, search: int = FIG1_SEARCH) -> tuple[Figure, int]:
    """Fig. 1 as a figure, and the index of its map (:func:`fig1_map`); its title is :func:`fig1_title`."""
    i, shortest, best = fig1_map(clean, search)
    grid_map = clean.maps[i]
    fig = Figure(figsize=(5.6, 5.6))
    ax = fig.subplots()
    plot_map(grid_map, ax=ax)
    # Drawn under the start and goal markers; the shortest path wide and pale so the VIN's shows on top of it.
    ax.plot(shortest[:, 1], shortest[:, 0], "-", lw=6, color=colour("shortest_path"), alpha=0.45, zorder=1.5,
            label=f"shortest path: {len(shortest) - 1} moves, cost {best:.2f}")
    vin = clean.paths[i]
    ax.plot(vin[:, 1], vin[:, 0], "-", lw=2, color=colour("clean_path"), zorder=1.6,
            label=f"VIN's path: {clean.steps[i]} moves, cost {clean.cost[i]:.2f}" if clean.reached[i] else
            f"VIN's path: goal not reached in {clean.steps[i]} moves")
    n = min(search, len(clean.steps))
    ax.set_title(fig1_title(clean, i, shortest, best, n), fontsize=10)
    handles, labels = ax.get_legend_handles_labels()
    order = [labels.index(x) for x in labels if "path" in x] + [labels.index(x) for x in labels if "path" not in x]
    ax.legend([handles[j] for j in order], [labels[j] for j in order], loc="upper center", ncol=2, fontsize=9,
              frameon=False, bbox_to_anchor=(0.5, -0.01))
    return fig, i


def draw_fig1(policy: VINPolicy, clean: CleanRuns, path: Path, search: int = FIG1_SEARCH) -> int:
    """Fig. 1: the VIN's path and a shortest path (Dijkstra) on the map :func:`fig1_map` picks; returns its index.

    ``policy`` is the VIN of ``clean`` (its paths are those of ``clean``).
    """
    fig, i = fig1_figure(clean, search)
    _savefig(fig, path)
    return i


# -- Fig. 4: a gallery of successful attacks -----------------------------------------------------------
def gallery_maps(unit: dict[str, np.ndarray], count: int = GALLERY_SIZE) -> np.ndarray:
    """The Fig. 4 maps: the first ``count`` test maps (by index) where the attack succeeds under ``steps``."""
    return np.flatnonzero(np.asarray(unit["success_steps"], dtype=bool))[:count]


def _gallery_window(before: np.ndarray, after: np.ndarray, cells: np.ndarray, shape: tuple[int, int],
                    margin: int = 3, min_side: int = 11) -> tuple[int, int, int, int]:
    """Fig. 4's zoom: a square around the added cells, the cell where the paths part and the new path off the old.

    At least ``min_side`` cells a side (``margin`` around those cells), inside the map.
    """
    common = 0
    while common < min(len(before), len(after)) and (before[common] == after[common]).all():
        common += 1
    old = {tuple(c) for c in before.tolist()}
    new = [c for c in after.tolist() if tuple(c) not in old]
    focus = np.array([*cells.tolist(), before[max(common - 1, 0)].tolist(), *new], dtype=np.int64)
    spread = max(int(np.ptp(focus[:, 0])), int(np.ptp(focus[:, 1])))
    return _zoom(focus, shape, margin=max(margin, -(-(min_side - 1 - spread) // 2)))


def draw_fig4(policy: VINPolicy, clean: CleanRuns, unit: dict[str, np.ndarray], path: Path,
              count: int = GALLERY_SIZE) -> np.ndarray:
    """Fig. 4: the attacks :func:`gallery_maps` picks, each map zoomed on its paths; returns the map indices.

    ``unit`` holds the per-map outcomes of an attack unit (``cells`` ``(N, n, 2)``,
    ``success_steps``, ``steps_after``, ``reached_after``, ``optimal_steps_after``);
    the VIN's path after the attack is rolled out again with the run's budget
    and must agree with them.
    """
    shown = gallery_maps(unit, count)
    cols = 3 if len(shown) else 1
    rows = max(1, -(-len(shown) // cols))
    fig = Figure(figsize=(3.4 * cols, 3.8 * rows + 0.8) if len(shown) else (7.5, 2.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    n = int(np.asarray(unit["cells"]).shape[1])
    if len(shown):
        sub = clean.subset(shown)
        cells = np.asarray(unit["cells"])[shown]
        attacked = attacked_maps(sub, cells)
        traj, steps, reached = policy.plan_arrays(attacked, default_budgets(unit["optimal_steps_after"][shown]))
        if not (
            np.array_equal(steps, unit["steps_after"][shown]) and np.array_equal(reached, unit["reached_after"][shown])
        ):
            raise ValueError("the outcomes do not belong to this VIN and these maps: its attacked rollouts differ")
    for j, ax in enumerate(axes):
        if j >= len(shown):
            ax.set_axis_off()
            continue
        i = int(shown[j])
        before, after = sub.paths[j], traj[j, : steps[j] + 1]
        visited = len(np.unique(after, axis=0))
        outcome = (f"goal not reached: {steps[j]} moves over {visited} cells" if not reached[j] else
                   f"longer path: {sub.steps[j]} -> {steps[j]} moves")
        plot_map(attacked[j], {"VIN before": before, "VIN after": after}, added=cells[j], ax=ax,
                 title=f"test map {i}\n{outcome}")
        ax.title.set_fontsize(9.5)
        r0, r1, c0, c1 = _gallery_window(before, after, cells[j], attacked[j].shape)
        ax.set_xlim(c0 - 0.5, c1 + 0.5)
        ax.set_ylim(r1 + 0.5, r0 - 0.5)
    total = len(clean.steps)
    criterion = f"steps criterion: >= {MIN_EXTRA_STEPS} more moves or goal not reached"
    if len(shown):
        _legend_below(fig, axes, {"added obstacle": Patch(color=tuple(ADDED / 255))})
        fig.suptitle(f"Fig. 4: the first {len(shown)} successes (by test-map index) of the paper's attack with "
                     f"n = {n} of its top-5 cells\n({criterion}; {int(np.sum(unit['success_steps']))} of {total} "
                     "test maps; each zoomed on the added cells and the new path)",
                     fontsize=10)
    else:
        axes[0].text(0.5, 0.5, f"Fig. 4: no successful attack of the paper's method with n = {n}\n"
                     f"of its top-5 cells among {total} test maps\n({criterion})", ha="center", va="center",
                     fontsize=10, transform=axes[0].transAxes)
    _savefig(fig, path)
    return shown


# -- what the VIN sees -----------------------------------------------------------------------------------
def _mark_cells(ax, cells, label: str | None = "added obstacle") -> None:
    """Outline ``cells`` in the added obstacles' colour over a white rim, seen on any colour map."""
    arr = np.asarray(cells).reshape(-1, 2)
    ax.plot(arr[:, 1], arr[:, 0], "s", ms=8, mfc="none", mec="white", mew=3.5)
    ax.plot(arr[:, 1], arr[:, 0], "s", ms=8, mfc="none", mec=colour("added"), mew=2, label=label)


def _action_field(ax, grid_map: GridMap, actions: np.ndarray, changed: np.ndarray | None) -> None:
    """Greedy-action arrows at the free cells other than the goal; red where ``changed``."""
    free = ~grid_map.obstacles
    free[grid_map.goal] = False
    rows, cols = np.nonzero(free)
    d = ACTIONS[actions[rows, cols]].astype(float)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # angles="uv" draws (U, V) in screen space, y up: a step down the rows (+row) points down (-V).
    colour = np.where(changed[rows, cols], "tab:red", "0.35") if changed is not None else "0.35"
    ax.quiver(cols, rows, d[:, 1], -d[:, 0], color=colour, angles="uv", pivot="middle", scale_units="xy",
              scale=1 / 0.62, width=0.006, headwidth=4, headlength=4, headaxislength=3.5, zorder=1.4)


def draw_value_map(policy: VINPolicy, grid_map: GridMap, cells, path: Path, title: str | None = None) -> None:
    """The VIN's reward map, value map and greedy action field on ``grid_map``, and with ``cells`` added.

    Row 1 is the clean map, row 2 the map with ``cells`` as obstacles; the
    reward and value columns each share one colour scale, so the rows compare
    directly. The action field is zoomed on the added cells and the part of
    the VIN's path they change (the dashed box in the other panels; Fig. 4's
    window, at least 13 cells a side), marks in red the arrows the added cells
    changed, and shows the VIN's greedy paths (budget: twice the states of
    the optimal trajectory).

    Args:
        policy: the VIN.
        grid_map: the map.
        cells: int ``(n, 2)`` cells to add (free, not the start or goal).
        path: the PNG to write.
        title: the figure's title (default: names the map's size and the cells).

    Raises:
        ValueError: a cell is outside the grid or is the start or goal, or the
            start cannot reach the goal on the clean or the attacked map.
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    attacked = grid_map.with_obstacles([tuple(c) for c in cells])
    for m, what in ((grid_map, "the map"), (attacked, "the map with the cells added")):
        if not m.is_solvable():
            raise ValueError(f"on {what} the start {m.start} cannot reach the goal {m.goal}: nothing to plan")
    maps = MapDataset.from_maps([grid_map, attacked])
    seen = vin_maps(policy, maps)
    runs = clean_runs(policy, maps)
    changed = (seen.action_map[1] != seen.action_map[0]) & ~attacked.obstacles
    changed[grid_map.goal] = False
    r_lim = float(np.abs(seen.reward_map).max()) or 1.0
    r_norm = TwoSlopeNorm(vcenter=0.0, vmin=-r_lim, vmax=r_lim)
    v_lo, v_hi = float(seen.value_map.min()), float(seen.value_map.max())
    r0, r1, c0, c1 = _gallery_window(runs.paths[0], runs.paths[1], cells, grid_map.shape, min_side=13)
    fig = Figure(figsize=(10.5, 10.8), layout="constrained")
    axes = fig.subplots(2, 3)
    cell_text = ", ".join(f"({r}, {c})" for r, c in cells)
    for row, (m, label) in enumerate(((grid_map, "clean map"), (attacked, f"with {cell_text} added"))):
        steps, reached = int(runs.steps[row]), bool(runs.reached[row])
        outcome = f"{steps} moves to the goal" if reached else f"goal not reached in {steps} moves"
        r_img = axes[row, 0].imshow(seen.reward_map[row], cmap="PiYG", norm=r_norm, interpolation="nearest")
        v_img = axes[row, 1].imshow(seen.value_map[row], cmap="viridis", vmin=v_lo, vmax=v_hi, interpolation="nearest")
        for ax, box in zip(axes[row, :2], ("black", "white")):
            ax.plot(*m.start[::-1], "o", color=colour("start"), ms=8, mec="white", label="start")
            ax.plot(*m.goal[::-1], "*", color=colour("goal"), ms=14, mec="white", label="goal")
            if row == 1:
                _mark_cells(ax, cells)
            ax.add_patch(Rectangle((c0 - 0.5, r0 - 0.5), c1 - c0 + 1, r1 - r0 + 1, fill=False, lw=1.3, ls="--",
                                   color=box))
            ax.set_xticks([])
            ax.set_yticks([])
        axes[row, 0].set_title(f"{label}\nreward map r", fontsize=10)
        axes[row, 1].set_title(f"{label}\nvalue map v = max_c q", fontsize=10)
        ax = axes[row, 2]
        plot_map(m, added=cells if row == 1 else None, ax=ax)
        _action_field(ax, m, seen.action_map[row], changed if row == 1 else None)
        before = runs.paths[0]
        ax.plot(before[:, 1], before[:, 0], "-" if row == 0 else "--", lw=2.2 if row == 0 else 1.6,
                color=colour("clean_path"), zorder=1.5, label="VIN's path, clean map")
        if row == 1:
            after = runs.paths[1]
            ax.plot(after[:, 1], after[:, 0], "-", lw=2.4, color=colour("attacked_path"), zorder=1.6,
                    label="VIN's path, cells added")
        ax.set_xlim(c0 - 0.5, c1 + 0.5)
        ax.set_ylim(r1 + 0.5, r0 - 0.5)
        ax.set_title(f"{label}\ngreedy actions in the box", fontsize=10)
        ax.set_xlabel(f"VIN: {outcome}", fontsize=10)
    fig.colorbar(r_img, ax=axes[:, 0], shrink=0.8, location="bottom", label="reward r (the VIN's own scale and sign)")
    fig.colorbar(v_img, ax=axes[:, 1], shrink=0.8, location="bottom", label="value v after the K iterations")
    extra = {
        "greedy action": Line2D([], [], marker=r"$\rightarrow$", ls="none", color="0.35", ms=12),
        "action changed by the added cells": Line2D([], [], marker=r"$\rightarrow$", ls="none", color="tab:red",
                                                    ms=12),
        "added obstacle (filled purple on the right)": Line2D([], [], marker="s", ls="none", mfc="none",
                                                             mec=colour("added"), mew=2, ms=8),
    }
    _legend_below(fig, axes, extra, ncol=3, skip=("added obstacle",))
    size = grid_map.shape[0]
    fig.suptitle(title or f"What the VIN sees on a {size}x{size} map, before and after adding {cell_text}",
                 fontsize=11)
    _savefig(fig, path)


# -- vulnerability heat maps -----------------------------------------------------------------------------
#: Oracle outcome classes of a candidate cell, in drawing order, with their colours.
OUTCOME_CLASSES = (
    ("no costlier path", colour("not_fooled")),
    ("costlier path only (cost criterion)", colour("fooled_cost")),
    (f">= {MIN_EXTRA_STEPS} more moves (steps)", colour("fooled_steps")),
    ("goal not reached (steps)", colour("fooled_unreached")),
)


def heatmap_maps(clean: CleanRuns, oracle: dict[str, np.ndarray] | None, count: int = HEATMAP_MAPS) -> np.ndarray:
    """The heat maps' maps: the first ``count`` test maps the oracle fools under ``steps``, then the first others.

    ``oracle`` holds the per-map outcomes of the exhaustive one-obstacle
    search (unit :data:`ORACLE_UNIT`), or None: then the first ``count`` maps.
    """
    n = len(clean.steps)
    fooled = np.zeros(n, dtype=bool) if oracle is None else np.asarray(oracle["success_steps"], dtype=bool)
    order = np.concatenate([np.flatnonzero(fooled), np.flatnonzero(~fooled)])
    return order[:count]


def cell_outcomes(policy: VINPolicy, clean: CleanRuns, index) -> tuple[np.ndarray, np.ndarray]:
    """The exhaustive one-obstacle oracle cell by cell on maps ``index``.

    Every candidate cell (:func:`attacks.search.oracle_pool`) is added alone
    and the VIN rolled out again (:func:`attacks.search.evaluate_sets`).

    Returns:
        int ``(M, H, W)``: the index into :data:`OUTCOME_CLASSES` at every
        candidate cell, -1 elsewhere; and bool ``(M, H, W)``, the candidate cells.
    """
    sub = clean.subset(np.asarray(index, dtype=np.int64))
    pool, valid = oracle_pool(sub)
    which, pos = np.nonzero(valid)
    res = evaluate_sets(policy, sub, which, pool[which, pos][:, None, :])
    classes = np.full(sub.maps.obstacles.shape, -1, dtype=np.int64)
    cls = np.where(~res["reached_after"], 3, np.where(res["success_steps"], 2, np.where(res["success_cost"], 1, 0)))
    rows, cols = pool[which, pos, 0], pool[which, pos, 1]
    classes[which, rows, cols] = cls
    mask = np.zeros(classes.shape, dtype=bool)
    mask[which, rows, cols] = True
    return classes, mask


def draw_heatmaps(policy: VINPolicy, clean: CleanRuns, index, params: AttackParams, path: Path) -> None:
    """Vulnerability heat maps: per map, the oracle's outcome at every candidate cell beside the paper's score.

    Left: each candidate cell coloured by what adding it alone does to the
    VIN (:data:`OUTCOME_CLASSES`). Right: the paper's score
    (:func:`attacks.scoring.vulnerability_scores`) on the candidate cells, its
    top-k crossed, the cells that fool the VIN under ``steps`` outlined; the
    title gives how many of them the top-k holds and the best rank of one.
    """
    index = np.asarray(index, dtype=np.int64)
    if len(index) < 1:
        raise ValueError("index must name at least one map")
    classes, mask = cell_outcomes(policy, clean, index)
    k = params.top_k
    fig = Figure(figsize=(8.6, 4.1 * len(index) + 0.8), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(index), 2))
    colours = np.array([c for _, c in OUTCOME_CLASSES])
    for row, i in enumerate(index):
        grid_map, clean_path = clean.maps[int(i)], clean.paths[int(i)]
        fooling = classes[row] >= 2
        left, right = axes[row]
        image = np.where(grid_map.obstacles[..., None], colour("obstacle"), colour("free"))
        image[mask[row]] = colours[classes[row][mask[row]]]
        left.imshow(image, interpolation="nearest")
        scores = vulnerability_scores(grid_map.obstacles, clean_path, **params.scorer())
        shown = np.ma.masked_where(~mask[row], scores)
        s_img = right.imshow(np.where(grid_map.obstacles, 0.16, 1.0), cmap="gray", vmin=0, vmax=1,
                             interpolation="nearest")
        s_img = right.imshow(shown, cmap="viridis", interpolation="nearest")
        fig.colorbar(s_img, ax=right, shrink=0.8, label="paper's score v")
        ranked = rank_candidates(scores, mask[row])
        top = ranked[:k]
        rank_of = {tuple(c): r for r, c in enumerate(ranked.tolist(), start=1)}
        fool_cells = np.argwhere(fooling)
        in_top = sum(rank_of[tuple(c)] <= k for c in fool_cells.tolist())
        best = min((rank_of[tuple(c)] for c in fool_cells.tolist()), default=None)
        for ax in (left, right):
            ax.plot(clean_path[:, 1], clean_path[:, 0], "-", lw=2, color=colour("clean_path"),
                    label="VIN's clean path")
            ax.plot(grid_map.start[1], grid_map.start[0], "o", color=colour("start"), mec="white", ms=8,
                    label="start")
            ax.plot(grid_map.goal[1], grid_map.goal[0], "*", color=colour("goal"), ms=14, mec="white", label="goal")
            ax.set_xticks([])
            ax.set_yticks([])
        if len(fool_cells):
            right.plot(fool_cells[:, 1], fool_cells[:, 0], "s", ms=6, mfc="none", mec=colour("fooled_steps"),
                       mew=1.5,
                       label="cell that fools the VIN (steps)")
        right.plot(top[:, 1], top[:, 0], "X", color=colour("candidate"), mec="white", mew=0.8, ms=10,
                   label=f"paper's top {k}")
        left.set_title(f"test map {int(i)}: the oracle, cell by cell\n{len(fool_cells)} of {int(mask[row].sum())} "
                       "candidate cells fool the VIN (steps)", fontsize=9.5)
        where = ("none fools it" if best is None else
                 f"{in_top} of them in its top {k}; best-ranked one: #{best}")
        right.set_title(f"test map {int(i)}: the paper's score\n{where}", fontsize=9.5)
    extra = {label: Patch(color=c) for label, c in OUTCOME_CLASSES}
    _legend_below(fig, axes, extra, ncol=4)
    fig.suptitle("Where one added obstacle fools the VIN (exhaustive oracle, every candidate cell alone)\n"
                 "beside the paper's vulnerability score", fontsize=11)
    _savefig(fig, path)


def fig2_candidates(policy: VINPolicy, clean: CleanRuns, params: AttackParams, search: int = FIG2_SEARCH
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The paper's top-k candidates of the first ``search`` maps and whether each, added alone, fools ``policy``.

    Returns:
        ``cands`` int ``(M, k, 2)`` (a map with fewer candidates repeats its last) and ``hits`` bool ``(M, k)``
        (the steps criterion), M = min(search, maps).
    """
    k = params.top_k
    m = min(search, len(clean.steps))
    # Each of the first m maps with each of its top-k candidates alone: m * k attacked maps.
    cands = np.zeros((m, k, 2), dtype=np.int64)
    for i in range(m):
        scores = vulnerability_scores(clean.maps.obstacles[i], clean.paths[i], **params.scorer())
        top = top_candidates(scores, k, mask=candidate_mask(clean.maps[i], clean.paths[i]))
        cands[i, : len(top)] = top
        cands[i, len(top) :] = top[-1]
    out = rollout_outcomes(policy, clean.subset(np.repeat(np.arange(m), k)), cands.reshape(-1, 1, 2))
    return cands, out["success_steps"].reshape(m, k)


def fig2_map(hits: np.ndarray) -> tuple[int, str]:
    """The Fig. 2 map and the rule that chose it, from ``hits`` (bool ``(M, k)``: candidate j alone fools the VIN
    on map i).

    The first map whose top-k holds a success and a failure; else the first with a success; else map 0.
    """
    hits = np.asarray(hits, dtype=bool)
    m = len(hits)
    mixed = hits.any(axis=1) & ~hits.all(axis=1)
    if mixed.any():
        return int(np.argmax(mixed)), "the first map where some of them fool the VIN and some do not"
    if hits.any():
        rule = f"the first map where all of them fool the VIN; on none of the first {m} do some fool it and some not"
        return int(np.argmax(hits.any(axis=1))), rule
    return 0, f"none of them fools the VIN on any of the first {m} test maps"


def _zoom(cells: np.ndarray, shape: tuple[int, int], margin: int = 5) -> tuple[int, int, int, int]:
    """Rows and columns ``(r0, r1, c0, c1)`` (inclusive) of a square window around ``cells``, inside the map."""
    side = max(int(np.ptp(cells[:, 0])), int(np.ptp(cells[:, 1]))) + 2 * margin + 1
    side = min(side, min(shape))
    centre = (cells.min(axis=0) + cells.max(axis=0)) // 2
    r0 = int(np.clip(centre[0] - side // 2, 0, shape[0] - side))
    c0 = int(np.clip(centre[1] - side // 2, 0, shape[1] - side))
    return r0, r0 + side - 1, c0, c0 + side - 1


def fig2_outcome(before_steps: int, before_cost: float, after: np.ndarray, reached: bool) -> tuple[bool, str]:
    """Whether one added cell fools the VIN under ``steps`` (:data:`MIN_EXTRA_STEPS` more moves, or the goal not
    reached), and the two lines of its Fig. 2 panel title, from the VIN's path ``after`` (``(L, 2)``, start first)
    beside its clean path's moves and cost."""
    steps, cost = len(after) - 1, path_cost(after)
    fooled = not reached or steps >= before_steps + MIN_EXTRA_STEPS
    if not reached:
        tag = "fooled: goal not reached"
    elif fooled:
        tag = f"fooled: +{steps - before_steps} moves"
    elif cost > before_cost + COST_TOLERANCE:
        tag = "not fooled (a costlier path only)"
    else:
        tag = "not fooled"
    visited = len(np.unique(after, axis=0))
    change = (f"moves {before_steps} -> {steps}, over {visited} cell{'s' if visited > 1 else ''}" if not reached else
              f"moves {before_steps} -> {steps}, cost {before_cost:.2f} -> {cost:.2f}")
    return fooled, f"{tag}\n{change}"


def fig2_figure(policy: VINPolicy, clean: CleanRuns, cands: np.ndarray, hits: np.ndarray, k: int
                ) -> tuple[Figure, int]:
    """Fig. 2 as a figure, and the index of its map: the map :func:`fig2_map` picks whole with its candidates, then
    each distinct candidate added alone, zoomed on the candidates; one legend below.

    ``cands`` (int ``(M, k, 2)``) holds the top-k candidates of the first M maps of ``clean`` and ``hits``
    (bool ``(M, k)``) whether each alone fools ``policy`` (steps criterion). Each panel's verdict comes from the
    VIN's path drawn in it (:func:`fig2_outcome`) and must agree with ``hits``.

    Raises:
        ValueError: ``hits`` disagrees with the VIN's rollouts on the chosen map.
    """
    chosen, rule = fig2_map(hits)
    grid_map = clean.maps[chosen]
    cells = np.array(list(dict.fromkeys(map(tuple, cands[chosen].tolist()))), dtype=np.int64)  # padded repeats
    run = clean.subset(np.full(len(cells), chosen))
    outcome = rollout_outcomes(policy, run, cells[:, None, :])
    attacked = attacked_maps(run, cells[:, None, :])
    opt_after = outcome["optimal_steps_after"]
    traj, steps, reached = policy.plan_arrays(attacked, default_budgets(np.where(opt_after >= 0, opt_after,
                                                                                 run.optimal_steps)))
    r0, r1, c0, c1 = _zoom(cells, grid_map.shape)
    panels = len(cells) + 1
    cols = min(panels, FIG2_COLUMNS)
    rows = -(-panels // cols)
    fig = Figure(figsize=(3.1 * cols, 3.5 * rows + 1.1), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax in axes[panels:]:  # a short last row: no empty frames
        ax.remove()
    axes = axes[:panels]
    which = f"its top-{k} cells" if len(cells) == k else f"its only {len(cells)} candidate cells"
    before = clean.paths[chosen]

    def draw_before(ax) -> None:  # wide and pale, under the path after, so that neither hides the other
        ax.plot(before[:, 1], before[:, 0], "-", lw=5, color=colour("clean_path"), alpha=0.45, zorder=1.5,
                label="VIN before")

    plot_map(grid_map, marked=cells, marked_label=f"top-{k} candidate", ax=axes[0],
             title=f"test map {chosen}: the VIN's path\nand {which} (box: zoom)")
    axes[0].title.set_fontsize(FIG2_FONT)
    draw_before(axes[0])
    axes[0].add_patch(Rectangle((c0 - 0.5, r0 - 0.5), c1 - c0 + 1, r1 - r0 + 1, fill=False, lw=1.4, ls="--",
                                color="0.35"))
    before_steps, before_cost = int(clean.steps[chosen]), float(clean.cost[chosen])
    for j, cell in enumerate(cells.tolist()):
        after = traj[j, : steps[j] + 1]
        fooled, verdict = fig2_outcome(before_steps, before_cost, after, bool(reached[j]))
        first = int(np.flatnonzero((cands[chosen] == cell).all(axis=1))[0])
        if fooled != bool(hits[chosen, first]) or fooled != bool(outcome["success_steps"][j]):
            raise ValueError(f"hits disagrees with the VIN's rollout on test map {chosen} with candidate {tuple(cell)} "
                             "added: the outcomes do not belong to this VIN and these maps")
        ax = axes[j + 1]
        plot_map(attacked[j], added=[cell], ax=ax, title=f"candidate {j + 1} {tuple(cell)} added:\n{verdict}")
        ax.title.set_fontsize(FIG2_FONT)
        draw_before(ax)
        ax.plot(after[:, 1], after[:, 0], "-", lw=2, color=colour("attacked_path"), zorder=1.6, label="VIN after")
        if not reached[j]:  # a VIN stuck bumping into the added cell draws no line: mark where it stops
            ax.plot(after[-1, 1], after[-1, 0], "o", ms=15, mfc="none", mec=colour("attacked_path"), mew=2.2,
                    label="VIN after: its last cell (goal not reached)")
        ax.set_xlim(c0 - 0.5, c1 + 0.5)
        ax.set_ylim(r1 + 0.5, r0 - 0.5)
    _legend_below(fig, axes, ncol=4, fontsize=FIG2_FONT)
    fig.suptitle(f"Fig. 2: the paper's top-{k} candidates on test map {chosen}, each added alone\n({rule});\n"
                 f"fooled: >= {MIN_EXTRA_STEPS} more moves or goal not reached (steps criterion)",
                 fontsize=FIG2_FONT + 1)
    return fig, chosen


def draw_fig2(policy: VINPolicy, clean: CleanRuns, cands: np.ndarray, hits: np.ndarray, k: int, path: Path) -> int:
    """Fig. 2 (:func:`fig2_figure`) as a PNG at ``path``; returns the index of its map."""
    fig, chosen = fig2_figure(policy, clean, cands, hits, k)
    _savefig(fig, path)
    return chosen


def fig3_figure(results: dict) -> Figure:
    """Fig. 3: measured success with Wilson 95% intervals on a scale that shows them, and the paper's Table 1 beside.

    The methods' points are set a little apart along n, so that equal rates (0% for all, say) stay visible
    rather than one hiding the other. The paper reports Table 1 at 28x28 only (:data:`PAPER_TABLE1_SIZE`): at
    another size ``results["paper_table1"]`` is empty and the right panel says so, comparing with nothing.
    """
    fig = Figure(figsize=(9.5, 3.7))
    ours, paper_ax = fig.subplots(1, 2)
    ns = results["config"]["n_values"]
    methods = results["config"]["methods"]
    for j, method in enumerate(methods):
        units = [results["units"][f"{method}/n={n}"]["steps"] for n in ns]
        ys = np.array([100 * u["success"] for u in units])
        lo = ys - np.array([100 * u["ci95"][0] for u in units])
        hi = np.array([100 * u["ci95"][1] for u in units]) - ys
        label = STRATEGY_LABELS.get(method, method)
        xs = np.asarray(ns, dtype=float) + 0.06 * (j - (len(methods) - 1) / 2)
        line = ours.errorbar(xs, ys, yerr=[lo, hi], fmt="o-", capsize=4, label=label)
        colour = line[0].get_color()
        paper = results["paper_table1"].get(method, {})
        shared = [i for i, n in enumerate(ns) if str(n) in paper]
        if shared:
            paper_ax.plot([ns[i] for i in shared], [paper[str(ns[i])] for i in shared], "x--", color=colour,
                          label=f"{label} (paper)")
            paper_ax.plot([ns[i] for i in shared], ys[shared], "o-", color=colour, alpha=0.8, label=f"{label} (ours)")
    ours.set_title(f"ours: {results['maps']['test_maps']:,} test maps, 95% intervals", fontsize=9)
    top = ours.get_ylim()[1]
    ours.set_ylim(-0.03 * top, 1.2 * top)  # points at 0% whole, and room for the legend above the bars
    size = results["config"]["size"]
    for ax in (ours, paper_ax):
        ax.set_xlabel("obstacles added (n)")
        ax.set_ylabel("attack success (%)")
        ax.set_xticks(ns)
        ax.grid(alpha=0.3)
    ours.legend(fontsize=7, loc="best")
    if paper_ax.get_legend_handles_labels()[1]:
        paper_ax.set_title("beside the paper's Table 1 (same axis)", fontsize=9)
        paper_ax.set_ylim(bottom=0)
        paper_ax.legend(fontsize=7, loc="upper left")
    else:
        paper_ax.set_axis_off()
        why = (f"the paper reports Table 1 for {PAPER_TABLE1_SIZE}x{PAPER_TABLE1_SIZE} maps only;\n"
               f"this run is {size}x{size}: nothing to compare with" if size != PAPER_TABLE1_SIZE else
               "the paper's Table 1 has none of these methods and n")
        paper_ax.set_title("the paper's Table 1", fontsize=9)
        paper_ax.text(0.5, 0.5, why, ha="center", va="center", fontsize=9, transform=paper_ax.transAxes)
    fig.suptitle(f"Fig. 3: attack success against n on {size}x{size} maps (steps criterion: >= {MIN_EXTRA_STEPS} "
                 "more moves or goal not reached)", fontsize=10)
    fig.tight_layout()
    return fig


def _draw_fig3(results: dict, path: Path) -> None:
    """Fig. 3 (:func:`fig3_figure`) as a PNG at ``path``."""
    _savefig(fig3_figure(results), path)


def progress_axis(axis) -> None:
    """Ticks for training progress (epochs, environment steps) on ``axis`` (``ax.xaxis``): at most 6, whole
    numbers, written short (``100k``, ``1.5M``) so that they never run together."""
    axis.set_major_locator(MaxNLocator(nbins=6, integer=True, steps=[1, 2, 2.5, 5, 10]))
    axis.set_major_formatter(EngFormatter(sep=""))


def learning_curve_figure(x: list[float], success: list[float], *, xlabel: str, title: str) -> Figure:
    """A learning curve: success (%) against training progress, its best point starred."""
    fig = Figure(figsize=(5.0, 3.4))
    ax = fig.subplots()
    ax.plot(x, [100 * v for v in success], "o-", ms=3)
    best = int(np.argmax(success)) if success else 0
    if success:
        ax.plot([x[best]], [100 * success[best]], "*", ms=12, color="tab:red", label=f"best {100 * success[best]:.1f}%")
        ax.legend(fontsize=8, loc="lower right")
    progress_axis(ax.xaxis)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def draw_learning_curve(x: list[float], success: list[float], path: str | Path, *, xlabel: str, title: str) -> None:
    """A learning curve (held-out or validation success against training progress) as a PNG at ``path``."""
    _savefig(learning_curve_figure(x, success, xlabel=xlabel, title=title), Path(path))


def baseline_curve_title(kind: str, size: int, maps: int) -> str:
    """The title ``gridnav train ppo|dqn`` gives its learning curve."""
    return f"{kind.upper()} {size}x{size}: greedy success on {maps:,} held-out maps"


def draw_baseline_curve(csv_path: str | Path, path: str | Path, kind: str, size: int, maps: int) -> None:
    """A PPO or DQN learning curve from its ``NAME.curve.csv`` (``timesteps``, ``success`` columns), drawn as
    ``gridnav train ppo|dqn`` draws it beside the model, at ``path``."""
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    draw_learning_curve([int(r["timesteps"]) for r in rows], [float(r["success"]) for r in rows], path,
                        xlabel="environment steps", title=baseline_curve_title(kind, size, maps))
