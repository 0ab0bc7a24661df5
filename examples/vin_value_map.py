"""Draw what the VIN sees on one map: its reward map, value map and greedy actions, before and after an attack.

The map is map ``--index`` of a ``.npz`` dataset (``--maps``, as written by
``gridnav generate`` or ``MapDataset.save``) or, by default, of the VIN
authors' test set of ``--size``. The attack adds ``--n`` cells chosen by the
paper's method (``--n`` of its top-5 cells at random, seeded by ``--seed``)
against the VIN's clean path, or the cells given with ``--cells``. The
figure has the clean map in its first row and the attacked one in its
second: the reward map ``r``, the value map ``max_c q`` after the K
iterations, and the greedy action at every cell (arrows; red where the added
cells changed it) with the VIN's path. Works from a checkout without
installing the package:

    python examples/vin_value_map.py                                 # authors' 28x28 test map 0
    python examples/vin_value_map.py --size 8 --index 5 --out /tmp/vin_8x8.png
    python examples/vin_value_map.py --maps maps.npz --index 12 --cells 3,4 5,6
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from agents.models import ModelRef, load_model  # noqa: E402
from attacks import choose_cells  # noqa: E402
from gridnav.studies.figures import draw_value_map  # noqa: E402
from gridnav_env.datasets import MapDataset, vin_author_test_set  # noqa: E402
from gridnav_env.generation import SUPPORTED_SIZES  # noqa: E402


def cell(text: str) -> tuple[int, int]:
    """``"ROW,COL"`` as a cell (argparse type)."""
    try:
        r, c = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"a cell is ROW,COL (two ints), got {text!r}") from None
    return r, c


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", default=None, help="a .npz map dataset (default: the authors' test set of --size)")
    parser.add_argument("--size", type=int, default=28, choices=SUPPORTED_SIZES,
                        help="map side of the authors' test set (ignored with --maps: the dataset's own)")
    parser.add_argument("--index", type=int, default=0, help="which map of the set")
    parser.add_argument("--checkpoint", default=None, help="a VIN checkpoint (default: the shipped one)")
    parser.add_argument("--n", type=int, default=2, help="cells the paper's method adds")
    parser.add_argument("--cells", type=cell, nargs="+", default=None, help="add these ROW,COL cells instead")
    parser.add_argument("--seed", type=int, default=0, help="seed of the paper's random pick among its top 5")
    parser.add_argument("--out", default=None, help="PNG path (default results/vin_value_map_SIZExSIZE.png)")
    args = parser.parse_args(argv)

    torch.set_num_threads(1)  # two VI passes on small tensors: threads only contend
    try:
        maps = MapDataset.load(args.maps) if args.maps else vin_author_test_set(args.size)
    except (OSError, ValueError) as exc:
        print(f"vin_value_map: cannot read --maps {args.maps!r}: {exc}", file=sys.stderr)
        return 2
    if not 0 <= args.index < len(maps):
        print(f"vin_value_map: --index must be in 0..{len(maps) - 1} for these {len(maps)} maps, got {args.index}",
              file=sys.stderr)
        return 2
    size = maps.obstacles.shape[1]
    try:
        vin = load_model(ModelRef("vin", size, path=args.checkpoint))  # the file given, else the shipped one
    except (FileNotFoundError, ValueError) as exc:
        print(f"vin_value_map: {exc}", file=sys.stderr)
        return 2
    grid_map = maps[args.index]
    clean = vin.plan([grid_map])[0]
    try:
        if args.cells:
            cells = np.array(args.cells, dtype=np.int64)
            grid_map.with_obstacles(args.cells)  # checks the cells: inside the grid, not the start or goal
            how = "the cells given"
        else:
            cells = choose_cells(grid_map, clean.cells, args.n, "paper", rng=np.random.default_rng(args.seed))
            how = f"the paper's attack, n = {args.n}, seed {args.seed}"
    except ValueError as exc:
        print(f"vin_value_map: {exc}", file=sys.stderr)
        return 2
    where = (
        f"{Path(args.maps).name} map {args.index}" if args.maps else f"the authors' {size}x{size} test map {args.index}"
    )
    added = ", ".join(f"({r}, {c})" for r, c in cells)
    after = vin.plan([grid_map.with_obstacles(cells.tolist())])[0]
    print(f"{where}: clean {clean.steps} moves{'' if clean.reached else ' (goal not reached)'}; with {added} added "
          f"({how}): {after.steps} moves{'' if after.reached else ' (goal not reached)'}")
    out = Path(args.out or f"results/vin_value_map_{size}x{size}.png")
    draw_value_map(vin, grid_map, cells, out, title=f"What the VIN sees on {where}, before and after adding {added} "
                                                    f"({how})")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
