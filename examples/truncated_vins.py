"""Write the shipped VIN with fewer value iterations: victims of controlled competence, one file per K.

The same weights planning over a shorter horizon lose the maps whose goal lies far away, so a sweep of K
gives VINs of every clean success from about 65% (K = 16 at 28x28) to the shipped one's, for
``gridnav leaderboard`` and ``gridnav controls`` to match other planners against. Works from a checkout
without installing the package:

    python examples/truncated_vins.py --k 19,20,24,32 --out runs/controls     # vin_k19.pt, vin_k20.pt, ...
    gridnav leaderboard --agents vin,gppn,vin_k20=vin:runs/controls/vin_k20.pt --test-maps 500
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.policy import MAX_K, VINPolicy  # noqa: E402


def write_truncated(size: int, ks: list[int], out: Path) -> list[Path]:
    """``out/vin_kK.pt`` for every ``K`` of ``ks``: the shipped VIN of ``size`` planning with ``K`` iterations."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for k in ks:
        policy = VINPolicy.pretrained(size)
        policy.vin.k = k
        policy.metadata = {**policy.metadata, "note": f"the shipped {size}x{size} VIN planning with K = {k}"}
        path = out / f"vin_k{k}.pt"
        policy.save(path)
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, choices=(8, 16, 28), default=28, help="map side")
    parser.add_argument("--k", required=True, help=f"comma-separated iteration counts, each 1..{MAX_K}")
    parser.add_argument("--out", type=Path, default=Path("runs/controls"), help="output folder")
    args = parser.parse_args(argv)
    try:
        ks = [int(v) for v in args.k.split(",") if v.strip()]
    except ValueError:
        parser.error(f"--k must be comma-separated integers, got {args.k!r}")
    if not ks or any(not 1 <= k <= MAX_K for k in ks):
        parser.error(f"--k must name iteration counts in 1..{MAX_K}, got {args.k!r}")
    for path in write_truncated(args.size, ks, args.out):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
