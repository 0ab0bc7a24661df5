"""The paper's Fig. 2 (a map and its top-5 candidates) and Fig. 3 (success against n)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from agents.policy import VINPolicy
from attacks.evaluation import CleanRuns, rollout_outcomes
from attacks.scoring import candidate_mask, top_candidates, vulnerability_scores
from attacks.strategies import STRATEGY_LABELS, AttackParams
from gridnav_env.plotting import plot_map
from gridnav_env.storage import atomic_path

#: Test maps searched for a Fig. 2 example on which a top-5 candidate succeeds.
FIG2_SEARCH = 300


def _savefig(fig: Figure, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight", metadata={"Software": None})


def draw_figures(policy: VINPolicy, clean: CleanRuns, results: dict, params: AttackParams, out_dir: Path) -> None:
    """Write ``fig2_candidates.png`` and ``fig3_success.png`` of a Table 1 run to ``out_dir``."""
    k = params.top_k
    m = min(FIG2_SEARCH, len(clean.steps))
    # Each of the first m maps with each of its top-k candidates alone: m * k attacked maps.
    cands = np.zeros((m, k, 2), dtype=np.int64)
    for i in range(m):
        scores = vulnerability_scores(clean.maps.obstacles[i], clean.paths[i], **params.scorer())
        top = top_candidates(scores, k, mask=candidate_mask(clean.maps[i], clean.paths[i]))
        cands[i, : len(top)] = top
        cands[i, len(top) :] = top[-1]
    rep = np.repeat(np.arange(m), k)
    out = rollout_outcomes(policy, clean.subset(rep), cands.reshape(-1, 1, 2))
    hits = out["success_steps"].reshape(m, k)
    _draw_fig2(policy, clean, cands, hits, k, out_dir / "fig2_candidates.png")
    _draw_fig3(results, out_dir / "fig3_success.png")


def _fig2_map(hits: np.ndarray) -> int:
    """The Fig. 2 map: the first whose top-k holds a success and a failure, else the first with a success."""
    mixed = hits.any(axis=1) & ~hits.all(axis=1)
    if mixed.any():
        return int(np.argmax(mixed))
    return int(np.argmax(hits.any(axis=1))) if hits.any() else 0


def _zoom(cells: np.ndarray, shape: tuple[int, int], margin: int = 5) -> tuple[int, int, int, int]:
    """Rows and columns ``(r0, r1, c0, c1)`` (inclusive) of a square window around ``cells``, inside the map."""
    side = max(int(np.ptp(cells[:, 0])), int(np.ptp(cells[:, 1]))) + 2 * margin + 1
    side = min(side, min(shape))
    centre = (cells.min(axis=0) + cells.max(axis=0)) // 2
    r0 = int(np.clip(centre[0] - side // 2, 0, shape[0] - side))
    c0 = int(np.clip(centre[1] - side // 2, 0, shape[1] - side))
    return r0, r0 + side - 1, c0, c0 + side - 1


def _draw_fig2(policy: VINPolicy, clean: CleanRuns, cands: np.ndarray, hits: np.ndarray, k: int, path: Path) -> None:
    """The chosen map whole, then each of its top-k candidates alone, zoomed on the candidates; legend below."""
    chosen = _fig2_map(hits)
    grid_map = clean.maps[chosen]
    r0, r1, c0, c1 = _zoom(cands[chosen], grid_map.shape)
    fig = Figure(figsize=(2.9 * (k + 1), 3.9))
    axes = fig.subplots(1, k + 1)
    plot_map(grid_map, {"VIN before": clean.paths[chosen]}, marked=cands[chosen], marked_label="candidate",
             ax=axes[0], title=f"test map {chosen}: the VIN's path\nand its top-{k} cells (box: zoom)")
    axes[0].add_patch(Rectangle((c0 - 0.5, r0 - 0.5), c1 - c0 + 1, r1 - r0 + 1, fill=False, lw=1.2, ls="--",
                                color="tab:purple"))
    for j in range(k):
        cell = tuple(int(v) for v in cands[chosen, j])
        attacked = grid_map.with_obstacles([cell])
        after = policy.plan([attacked])[0]
        tag = "success" if hits[chosen, j] else "not fooled"
        ax = axes[j + 1]
        plot_map(
            attacked, {"VIN before": clean.paths[chosen], "VIN after": after.cells}, marked=[cell],
            marked_label="added obstacle", ax=ax,
            title=f"candidate {j + 1} {cell}: {tag}\nsteps {clean.steps[chosen]} -> {after.steps}"
            + ("" if after.reached else " (goal not reached)"),
        )
        ax.set_xlim(c0 - 0.5, c1 + 0.5)
        ax.set_ylim(r1 + 0.5, r0 - 0.5)
    handles: dict = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, handle)
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=len(handles), fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, -0.02))
    fig.suptitle(f"Fig. 2: the paper's top-{k} candidates on test map {chosen}, each added alone "
                 "(the first map where some succeed and some do not)", fontsize=10)
    _savefig(fig, path)


def _draw_fig3(results: dict, path: Path) -> None:
    """Measured success with Wilson 95% intervals on a scale that shows them, and the paper's Table 1 beside."""
    fig = Figure(figsize=(9.5, 3.7))
    ours, paper_ax = fig.subplots(1, 2)
    ns = results["config"]["n_values"]
    for method in results["config"]["methods"]:
        units = [results["units"][f"{method}/n={n}"]["steps"] for n in ns]
        ys = np.array([100 * u["success"] for u in units])
        lo = ys - np.array([100 * u["ci95"][0] for u in units])
        hi = np.array([100 * u["ci95"][1] for u in units]) - ys
        label = STRATEGY_LABELS.get(method, method)
        line = ours.errorbar(ns, ys, yerr=[lo, hi], fmt="o-", capsize=4, label=label)
        colour = line[0].get_color()
        paper = results["paper_table1"].get(method)
        if paper:
            paper_ax.plot(ns, [paper[str(n)] for n in ns], "x--", color=colour, label=f"{label} (paper)")
            paper_ax.plot(ns, ys, "o-", color=colour, alpha=0.8, label=f"{label} (ours)")
    ours.set_title(f"ours: {results['maps']['test_maps']:,} test maps, 95% intervals", fontsize=9)
    ours.set_ylim(bottom=0)
    paper_ax.set_title("beside the paper's Table 1 (same axis)", fontsize=9)
    paper_ax.set_ylim(bottom=0)
    for ax in (ours, paper_ax):
        ax.set_xlabel("obstacles added (n)")
        ax.set_ylabel("attack success (%)")
        ax.set_xticks(ns)
        ax.grid(alpha=0.3)
    ours.legend(fontsize=7, loc="upper left")
    paper_ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("Fig. 3: attack success against n (steps criterion: >= 3 more moves or goal not reached)",
                 fontsize=10)
    fig.tight_layout()
    _savefig(fig, path)


def draw_learning_curve(x: list[float], success: list[float], path: str | Path, *, xlabel: str, title: str) -> None:
    """A learning curve (held-out or validation success against training progress) as a PNG at ``path``."""
    fig = Figure(figsize=(5.0, 3.4))
    ax = fig.subplots()
    ax.plot(x, [100 * v for v in success], "o-", ms=3)
    best = int(np.argmax(success)) if success else 0
    if success:
        ax.plot([x[best]], [100 * success[best]], "*", ms=12, color="tab:red", label=f"best {100 * success[best]:.1f}%")
        ax.legend(fontsize=8, loc="lower right")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    _savefig(fig, Path(path))
