"""Draw what the learned adversary places on a few held-out maps, and what the victim does then.

Each panel is one held-out map of the Table 1 protocol that the victim solves:
its clean path, the three cells the adversary places greedily (purple), and the
victim's path on the attacked map. The maps shown are the first on which the
greedy placement fools the victim under ``cost`` (then, if there are too few,
the first others). Works from a checkout without installing the package:

    python examples/adversary_placements.py                       # the shipped 28x28 adversary against the VIN
    python examples/adversary_placements.py --adversary runs/adversary_28x28.pt --out /tmp/placements.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from agents import set_threads  # noqa: E402
from agents.victims import load_victim  # noqa: E402
from attacks.adversary import Adversary  # noqa: E402
from attacks.evaluation import attacked_maps, clean_runs  # noqa: E402
from gridnav.studies.protocol import MapProtocol  # noqa: E402
from gridnav_env.plotting import plot_map  # noqa: E402
from gridnav_env.storage import atomic_path  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=28)
    parser.add_argument("--adversary", default=None, help="an adversary file (default: the shipped one)")
    parser.add_argument("--victim", default="vin")
    parser.add_argument("--panels", type=int, default=4)
    parser.add_argument("--search", type=int, default=300, help="held-out maps searched for fooled ones")
    parser.add_argument("--out", default="results/adversary_placements.png")
    args = parser.parse_args(argv)
    set_threads(1)
    adversary = Adversary.load(args.adversary) if args.adversary else Adversary.pretrained(args.size)
    victim = load_victim(args.victim, args.size)
    clean = clean_runs(victim, MapProtocol(size=args.size).held_out_maps(args.search))
    clean = clean.subset(np.flatnonzero(clean.reached))
    res = adversary.attack(victim, clean)
    order = np.concatenate([np.flatnonzero(res["success_cost"]), np.flatnonzero(~res["success_cost"])])
    chosen = order[: args.panels]
    sub = clean.subset(chosen)
    after_maps = attacked_maps(sub, res["cells"][chosen])
    traj, steps, reached = victim.plan_arrays(after_maps, None)
    cols = min(2, len(chosen))
    rows = -(-len(chosen) // cols)
    fig = Figure(figsize=(4.2 * cols, 4.4 * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax in axes[len(chosen):]:
        ax.remove()
    for k, (ax, i) in enumerate(zip(axes, chosen)):
        before = f"{int(clean.steps[i])} moves, cost {clean.cost[i]:.1f}"
        outcome = "goal missed" if not reached[k] else f"{int(steps[k])}, cost {res['cost_after'][i]:.1f}"
        plot_map(sub.maps[k], {f"{args.victim} clean": clean.paths[i], f"{args.victim} attacked":
                               traj[k, : steps[k] + 1]}, added=res["cells"][i], ax=ax,
                 title=f"map {i}: {before} clean; {outcome}")
        if k:
            ax.get_legend() and ax.get_legend().remove()
    fig.suptitle(f"the learned adversary's three cells (purple) against the {args.victim.upper()}", fontsize=11)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    print(f"wrote {out}: maps {chosen.tolist()}, fooled under cost: {res['success_cost'][chosen].tolist()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
