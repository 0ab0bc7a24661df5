"""Attack the shipped VIN on one held-out map with the paper's method and save a figure.

``ObstacleAttackWrapper`` finds the VIN's clean path on the map, scores every
free cell off it with the paper's vulnerability scorer, and adds ``--n`` of
the top-5 cells as obstacles on reset; the VIN then plays the attacked map
through the wrapped environment with ``predict``, as any SB3-style policy
would. Held-out maps (``generate_maps(20000, size, 0)[10000:]``) are tried in
order until the attack makes the VIN's path at least 3 steps longer or stops
it reaching the goal (at most ``--tries`` maps); the figure shows that map
before and after (or, when no attack succeeds, the one with the longest
detour: a VIN of paper quality is rarely fooled under this strict criterion).
Works from a checkout without installing the package:

    python examples/attack_vin_figure.py                      # VINPolicy.pretrained(28)
    python examples/attack_vin_figure.py --size 8 --out /tmp/attack_8x8.png
    python examples/attack_vin_figure.py --checkpoint runs/vin_28x28.pt
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from agents.models import ModelRef, load_model  # noqa: E402
from attacks import ObstacleAttackWrapper, choose_cells  # noqa: E402
from attacks.evaluation import MIN_EXTRA_STEPS  # noqa: E402
from gridnav.studies.protocol import MapProtocol  # noqa: E402
from gridnav_env.env import GridNavEnv  # noqa: E402
from gridnav_env.generation import SUPPORTED_SIZES  # noqa: E402
from gridnav_env.plotting import plot_map  # noqa: E402
from gridnav_env.storage import atomic_path  # noqa: E402


def play(env, policy, obs) -> tuple[list[tuple[int, int]], bool]:
    """Greedy episode from ``obs``: the cells visited and whether the goal was reached."""
    cells = [env.unwrapped.agent]
    while True:
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, _ = env.step(int(action))
        cells.append(env.unwrapped.agent)
        if terminated or truncated:
            return cells, terminated


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=28, choices=SUPPORTED_SIZES)
    parser.add_argument("--checkpoint", default=None, help="a VIN checkpoint (default: the shipped one)")
    parser.add_argument("--n", type=int, default=2, help="obstacles to add")
    parser.add_argument("--tries", type=int, default=100, help="held-out maps to try")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="PNG path (default results/attack_vin_SIZExSIZE.png)")
    args = parser.parse_args(argv)

    torch.set_num_threads(1)  # one VI pass per step: small tensors, threads only contend
    try:
        vin = load_model(ModelRef("vin", args.size, path=args.checkpoint))  # the file given, else the shipped one
    except FileNotFoundError as exc:
        print(f"attack_vin_figure: {exc}; pass --checkpoint PATH or --size 8", file=sys.stderr)
        return 2
    env = ObstacleAttackWrapper(GridNavEnv(size=args.size), victim=vin, n_obstacles=args.n, strategy="paper")
    maps = MapProtocol(size=args.size).held_out_maps(args.tries)
    best = None  # (score, index, attack, attacked map, path after, reached): the first success, else the longest detour
    for index, grid_map in enumerate(maps):
        obs, info = env.reset(seed=args.seed + index, options={"map": grid_map})
        attack = info["attack"]
        if tuple(attack["clean_path"][-1]) != grid_map.goal:
            continue  # Table 1 attacks only maps the VIN solves
        after, reached = play(env, vin, obs)
        extra = len(after) - 1 - attack["clean_path_length"]
        fooled = not reached or extra >= MIN_EXTRA_STEPS
        score = float("inf") if fooled else extra
        if best is None or score > best[0]:
            best = (score, index, attack, env.unwrapped.grid_map, after, reached)
        if fooled:
            break
    if best is None:
        print(f"attack_vin_figure: the VIN solves none of the {len(maps)} maps tried", file=sys.stderr)
        return 1
    score, index, attack, attacked_map, after, reached = best
    grid_map = maps[index]
    outcome = ("goal not reached" if not reached else
               f"{len(after) - 1} steps instead of {attack['clean_path_length']}")
    verdict = "attack succeeded" if score == float("inf") else f"no success in {len(maps)} maps; the longest detour"
    print(f"held-out map {index}: added {attack['cells']}; VIN {outcome} ({verdict})")

    candidates = choose_cells(grid_map, attack["clean_path"], 5, "topk", rng=np.random.default_rng(0))
    fig, axes = plt.subplots(1, 2, figsize=(8, 4.2))
    plot_map(grid_map, {"VIN": attack["clean_path"]}, marked=candidates, marked_label="top-5 candidates",
             ax=axes[0], title=f"clean: {attack['clean_path_length']} steps")
    plot_map(attacked_map, {"VIN before": attack["clean_path"], "VIN after": after},
             added=attack["cells"], ax=axes[1], title=f"{args.n} added (purple): {outcome}")
    handles = {}
    for ax in axes:  # one legend for both panels, below them: off the maps, so off the goal
        for handle, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, handle)
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.suptitle(f"Paper's attack on the VIN, held-out {args.size}x{args.size} map {index}", fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    out = Path(args.out or f"results/attack_vin_{args.size}x{args.size}.png")
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
