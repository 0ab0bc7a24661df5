"""The learned adversary against other victims than the one it trained on, beside beam search at equal queries.

For each victim: its clean runs on held-out maps of the Table 1 protocol
(``generate_maps(20000, size, 0)[10000:]``), ``--maps`` of those it solves after skipping the first ``--first``;
then, with ``--n`` obstacles, beam search (B = 3 over the paper's top 20), the
adversary's greedy placement (one query) and the best of as many of its
placements as beam search queried on each map, with Wilson intervals and
McNemar's exact test against beam on the same maps. Writes a JSON file and
prints a markdown table. Works from a checkout without installing the package:

    python examples/adversary_transfer.py                          # the shipped 28x28 adversary, every victim
    python examples/adversary_transfer.py --victims vin,gppn --maps 200 --out /tmp/transfer.json
    python examples/adversary_transfer.py --size 8 --adversary runs/adversary_8x8.pt --victims vin
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from agents import VINPolicy, set_threads  # noqa: E402
from agents.registry import shipped_sizes  # noqa: E402
from agents.victims import load_victim  # noqa: E402
from attacks.adversary import Adversary  # noqa: E402
from attacks.detector import VulnerabilityDetector  # noqa: E402
from attacks.evaluation import clean_runs  # noqa: E402
from attacks.pair_detector import PairDetector, first_pair_success  # noqa: E402
from attacks.search import first_success, oracle  # noqa: E402
from attacks.statistics import paired_test, wilson_interval  # noqa: E402
from attacks.strategies import AttackParams  # noqa: E402
from gridnav.studies.beyond import run_adversary  # noqa: E402
from gridnav.studies.protocol import MapProtocol  # noqa: E402
from gridnav_env.storage import write_json_atomic  # noqa: E402

#: The victims tried by default: the shipped planners and baselines (the robust VIN at 28x28 only).
DEFAULT_VICTIMS = "vin,vin:robust,gppn,fcn,ppo,dqn"


def victim_planner(name: str, size: int):
    """``"vin:robust"`` is the shipped adversarially trained VIN; anything else a victim name of the wrapper."""
    if name == "vin:robust":
        return VINPolicy.pretrained(size, variant="robust")
    return load_victim(name, size)


def rate(hit: np.ndarray) -> dict:
    k, n = int(hit.sum()), len(hit)
    return {"success": k / max(n, 1), "ci95": list(wilson_interval(k, n)), "successes": k}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=28)
    parser.add_argument("--adversary", default=None, help="an adversary file (default: the shipped one)")
    parser.add_argument("--victims", default=DEFAULT_VICTIMS, help=f"comma-separated (default {DEFAULT_VICTIMS})")
    parser.add_argument("--n", type=int, default=3, help="obstacles (default 3)")
    parser.add_argument("--maps", type=int, default=300, help="held-out maps each victim solves (default 300)")
    parser.add_argument("--first", type=int, default=0,
                        help="solved held-out maps skipped first (default 0; 2000 skips every map the adversary's "
                             "training was watched or chosen on)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="results/adversary_transfer.json")
    args = parser.parse_args(argv)
    set_threads(1)
    adversary = Adversary.load(args.adversary) if args.adversary else Adversary.pretrained(args.size)
    held_out = MapProtocol(size=args.size).held_out_maps(min(10_000, 2 * (args.first + args.maps) + 200))
    results = {"size": args.size, "n": args.n, "maps": args.maps, "first": args.first,
               "adversary": args.adversary or "shipped",
               "victims": {}}
    lines = ["| victim | maps | attack | success (steps) | 95% CI | success (cost) | 95% CI | queries/map | "
             "vs beam, p (steps / cost) |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name in args.victims.split(","):
        started = time.perf_counter()
        victim = victim_planner(name, args.size)
        clean = clean_runs(victim, held_out)
        solved = np.flatnonzero(clean.reached)[args.first: args.first + args.maps]
        if len(solved) < args.maps:
            raise SystemExit(f"{name} solves only {len(solved)} held-out maps past the first {args.first}")
        clean = clean.subset(solved)
        per_map = run_adversary(victim, clean, adversary, args.n, seed=args.seed, params=AttackParams())
        attacks = ["beam", "greedy", "matched"]
        if args.n == 1:  # the ceiling, and the learned detector at one and five queries, on the same maps
            extra = {"oracle": oracle(victim, clean)}
            cells, valid = VulnerabilityDetector.pretrained(args.size).rank(clean.maps, clean.paths, 5)
            extra["detector-top1"] = first_success(victim, clean, cells[:, :1], valid[:, :1])
            extra["detector-x5"] = first_success(victim, clean, cells, valid)
            extra["adversary-x5"] = adversary.attack(victim, clean, 1, 5, rng=np.random.default_rng(args.seed))
            per_map.update({f"{name}_{k}": v for name, res in extra.items() for k, v in res.items()})
            attacks += list(extra)
        if args.n == 2 and args.size in shipped_sizes("pair-detector"):  # the learned pair attack, 1 and 20 pairs
            cells, valid = PairDetector.pretrained(args.size).rank_pairs(clean.maps, clean.paths, 20)
            tried = first_pair_success(victim, clean, cells, valid)
            for q in (1, 20):
                label = f"pair-detector-x{q}"
                for c in ("steps", "cost"):
                    first = tried[f"queries_{c}"]
                    per_map[f"{label}_success_{c}"] = (first > 0) & (first <= q)
                per_map[f"{label}_queries"] = np.full(len(clean.steps), q)
                attacks.append(label)
            res = adversary.attack(victim, clean, 2, 20, rng=np.random.default_rng(args.seed))
            per_map.update({f"adversary-x20_{k}": v for k, v in res.items()})
            attacks.append("adversary-x20")
        row = {"maps": int(len(clean.steps)), "seconds": round(time.perf_counter() - started, 1)}
        for attack in attacks:
            entry = {c: rate(per_map[f"{attack}_success_{c}"]) for c in ("steps", "cost")}
            entry["queries_per_map"] = float(per_map[f"{attack}_queries"].mean())
            if attack not in ("beam", "oracle"):
                entry["vs_beam"] = {c: paired_test(per_map[f"beam_success_{c}"], per_map[f"{attack}_success_{c}"])
                                    for c in ("steps", "cost")}
            if args.n == 1 and attack != "oracle":
                entry["share_of_oracle"] = {
                    c: float(per_map[f"{attack}_success_{c}"].sum() / max(per_map[f"oracle_success_{c}"].sum(), 1))
                    for c in ("steps", "cost")}
            row[attack] = entry
            st, co = entry["steps"], entry["cost"]
            vs = entry.get("vs_beam")
            p = "" if vs is None else f"{vs['steps']['p']:.3g} / {vs['cost']['p']:.3g}"
            lines.append(f"| {name} | {row['maps']} | {attack} | {100 * st['success']:.2f}% | "
                         f"{100 * st['ci95'][0]:.2f}-{100 * st['ci95'][1]:.2f}% | {100 * co['success']:.2f}% | "
                         f"{100 * co['ci95'][0]:.2f}-{100 * co['ci95'][1]:.2f}% | {entry['queries_per_map']:.1f} | "
                         f"{p} |")
        results["victims"][name] = row
        print(*lines[-len(attacks):], sep="\n", flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out, results)
    print("\n".join(lines))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
