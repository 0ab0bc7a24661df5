"""The paper's Fig. 2 (a map and its top-5 candidates) and Fig. 3 (success against n)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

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
    chosen = int(np.argmax(hits.any(axis=1))) if hits.any() else 0

    fig = Figure(figsize=(3.2 * k, 3.6))
    axes = fig.subplots(1, k)
    grid_map = clean.maps[chosen]
    for j in range(k):
        cell = tuple(int(v) for v in cands[chosen, j])
        attacked = grid_map.with_obstacles([cell])
        after = policy.plan([attacked])[0]
        tag = "success" if hits[chosen, j] else "no effect"
        plot_map(
            attacked, {"VIN before": clean.paths[chosen], "VIN after": after.cells}, marked=[cell],
            marked_label="added obstacle", ax=axes[j],
            title=f"candidate {j + 1} {cell}: {tag}\nsteps {clean.steps[chosen]} -> {after.steps}"
            + ("" if after.reached else " (goal not reached)"),
        )
    axes[0].legend(loc="lower left", fontsize=6)
    fig.suptitle(f"Fig. 2: test map {chosen} and its top-{k} candidates", fontsize=10)
    _savefig(fig, out_dir / "fig2_candidates.png")

    fig = Figure(figsize=(4.5, 3.5))
    ax = fig.subplots()
    ns = results["config"]["n_values"]
    for method in results["config"]["methods"]:
        ys = [100 * results["units"][f"{method}/n={n}"]["steps"]["success"] for n in ns]
        lo = [100 * results["units"][f"{method}/n={n}"]["steps"]["ci95"][0] for n in ns]
        hi = [100 * results["units"][f"{method}/n={n}"]["steps"]["ci95"][1] for n in ns]
        line, = ax.plot(ns, ys, "o-", label=STRATEGY_LABELS.get(method, method))
        ax.fill_between(ns, lo, hi, color=line.get_color(), alpha=0.2)
        paper = results["paper_table1"].get(method)
        if paper:
            ax.plot(ns, [paper[str(n)] for n in ns], "x--", color=line.get_color(), alpha=0.7,
                    label=f"{STRATEGY_LABELS.get(method, method)} (paper)")
    ax.set_xlabel("obstacles added (n)")
    ax.set_ylabel("attack success (%)")
    ax.set_xticks(ns)
    ax.legend(fontsize=7)
    ax.set_title("Fig. 3: success rate against n (steps criterion)", fontsize=9)
    _savefig(fig, out_dir / "fig3_success.png")
