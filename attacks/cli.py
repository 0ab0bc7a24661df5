"""The ``gridnav`` command line.

It lives in ``attacks`` because that package is the top of the import graph
(``gridnav_env`` <- ``agents`` <- ``attacks``) and so can reach every
subcommand. User mistakes (bad arguments, unreadable files) print one line
``gridnav: error: ...`` and exit with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from gridnav_env.arguments import positive_int


def _size(text: str) -> int:
    value = positive_int(text)
    if value not in (8, 16, 28):
        raise argparse.ArgumentTypeError(f"size must be one of 8, 16, 28, got {value}")
    return value


def _float_list(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


# -- gridnav generate ----------------------------------------------------------
def cmd_generate(args: argparse.Namespace) -> int:
    from gridnav_env.generation import generate_maps

    maps = generate_maps(args.n, args.size, args.seed, progress=not args.quiet)
    maps.save(args.out)
    density = float(maps.obstacles[:, 1:-1, 1:-1].mean())
    print(f"wrote {len(maps)} maps of {args.size}x{args.size} to {args.out} (interior obstacle density {100 * density:.1f}%)")
    return 0


# -- gridnav train vin -------------------------------------------------------------
def cmd_train_vin(args: argparse.Namespace) -> int:
    from agents.training import VINTrainConfig, train_vin

    config = VINTrainConfig(
        size=args.size, train_maps=args.maps, starts_per_map=args.starts, epochs=args.epochs,
        maps_per_batch=args.batch_maps, max_grad_norm=args.max_grad_norm, ema_decay=args.ema_decay,
        seed=args.seed, threads=args.threads,
        device=args.device,
        out=args.out or f"vin_{args.size}x{args.size}.pt", progress=not args.quiet, resume=args.resume,
    )
    policy = train_vin(config)
    print(json.dumps(policy.metadata["validation"], indent=2))
    print(f"wrote {config.out}")
    return 0


# -- gridnav evaluate vin ------------------------------------------------------------
def cmd_evaluate_vin(args: argparse.Namespace) -> int:
    from agents.evaluation import evaluate_vin
    from agents.policy import VINPolicy
    from gridnav_env.datasets import MapDataset, load_vin_mat, vin_author_test_set
    from gridnav_env.generation import generate_maps

    policy = VINPolicy.load(args.checkpoint, size=args.size) if args.checkpoint else VINPolicy.pretrained(args.size)
    sets = {}
    if args.maps:
        path = Path(args.maps)
        sets[path.name] = load_vin_mat(path) if path.suffix == ".mat" else MapDataset.load(path)
    else:
        sets[f"authors' {args.size}x{args.size} test set"] = vin_author_test_set(args.size)
        # The attack experiment's held-out half: maps 10,000.. of the seeded 20,000.
        held = generate_maps(10_000 + args.held_out, args.size, 0)[10_000:]
        sets[f"generated held-out maps ({args.held_out})"] = held
    rows = {name: evaluate_vin(policy, maps) for name, maps in sets.items()}
    print("| maps | n | success | accuracy | optimal-action rate | trajectory difference |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, r in rows.items():
        print(f"| {name} | {r['maps']} | {100 * r['success']:.2f}% | {100 * r['accuracy']:.2f}% | "
              f"{100 * r['optimal_action_rate']:.2f}% | {r['trajectory_difference']:.3f} |")
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0


# -- gridnav reproduce -------------------------------------------------------------
def cmd_reproduce(args: argparse.Namespace) -> int:
    from .experiment import ReproduceConfig, reproduce

    config = ReproduceConfig(
        size=args.size, test_maps=args.test_maps, n_values=tuple(args.n), seed=args.seed,
        checkpoint=args.checkpoint, out_dir=args.out, figures=not args.no_figures, progress=not args.quiet,
        methods=tuple(args.methods.split(",")), attacks=args.attacks,
        **({"theta1": args.theta1} if args.theta1 is not None else {}),
        **({"theta2": args.theta2} if args.theta2 is not None else {}),
        **({"omega3": args.omega3} if args.omega3 is not None else {}),
    )
    reproduce(config, resume=args.resume)
    return 0


# -- gridnav sweep -------------------------------------------------------------------
def cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import SweepConfig, sweep

    config = SweepConfig(
        size=args.size, validation_maps=args.maps, theta1=tuple(args.theta1), theta2=tuple(args.theta2),
        omega3=tuple(args.omega3), checkpoint=args.checkpoint, out=args.out, progress=not args.quiet,
    )
    sweep(config, resume=args.resume)
    return 0


# -- gridnav robustness --------------------------------------------------------------
def cmd_robustness(args: argparse.Namespace) -> int:
    from .robustness import RobustnessConfig, run_robustness

    config = RobustnessConfig(
        agents=tuple(a for a in args.agents.split(",") if a), n_values=tuple(args.n),
        strategies=tuple(s for s in args.strategies.split(",") if s), size=args.size, maps=args.maps,
        transfer=not args.no_transfer, seed=args.seed, vin=args.vin, ppo=args.ppo, dqn=args.dqn,
        out_dir=args.out, figure=not args.no_figure,
    )
    run_robustness(config, log=None if args.quiet else print)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gridnav", description="Grid navigation, VIN agents and obstacle attacks.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("generate", help="draw maps with the VIN authors' generator and save them as .npz")
    p.add_argument("--size", type=_size, default=28)
    p.add_argument("--n", type=positive_int, default=20_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output .npz path")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("train", help="train an agent")
    tsub = p.add_subparsers(dest="agent", required=True, metavar="AGENT")
    t = tsub.add_parser("vin", help="train a VIN by imitation of the Dijkstra expert")
    t.add_argument("--size", type=_size, default=28)
    t.add_argument("--maps", type=positive_int, default=10_000, help="training maps (the first of the seeded 20,000)")
    t.add_argument("--starts", type=positive_int, default=7, help="random start states per map")
    t.add_argument("--epochs", type=positive_int, default=25)
    t.add_argument("--batch-maps", type=positive_int, default=16, help="maps per batch (one VI pass each)")
    t.add_argument("--max-grad-norm", type=float, default=10.0, help="gradient-norm clip")
    t.add_argument("--ema-decay", type=float, default=0.0, help="moving average of the weights (0: off)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=positive_int, default=2, help="torch CPU threads")
    t.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    t.add_argument("--out", default=None, help="checkpoint path (default vin_SIZExSIZE.pt)")
    t.add_argument("--resume", action="store_true", help="continue from the state saved beside --out")
    t.add_argument("--quiet", action="store_true")
    t.set_defaults(func=cmd_train_vin)
    _add_baseline_training(tsub)

    p = sub.add_parser("evaluate", help="evaluate an agent")
    esub = p.add_subparsers(dest="agent", required=True, metavar="AGENT")
    e = esub.add_parser("vin", help="accuracy, success and trajectory difference of a VIN")
    e.add_argument("--size", type=_size, default=28)
    e.add_argument("--checkpoint", default=None, help="a VIN checkpoint (default: the shipped one)")
    e.add_argument("--maps", default=None, help="a .npz dataset or an authors' .mat test set")
    e.add_argument("--held-out", type=positive_int, default=2_000, help="generated held-out maps to evaluate")
    e.add_argument("--json", action="store_true", help="also print the numbers as JSON")
    e.set_defaults(func=cmd_evaluate_vin)

    p = sub.add_parser("reproduce", help="the paper's Table 1 with the shipped VIN (the main job)")
    p.add_argument("--size", type=_size, default=28)
    p.add_argument("--test-maps", type=positive_int, default=5_000)
    p.add_argument("--n", type=positive_int, nargs="+", default=[1, 2, 3], help="numbers of obstacles")
    p.add_argument("--methods", default="paper,random-turning", help="comma-separated strategies")
    p.add_argument("--attacks", default="table1", choices=["table1", "all"],
                   help="'all' adds the exhaustive oracle, gradient, greedy/beam search and query-matched baselines")
    p.add_argument("--theta1", type=float, default=None)
    p.add_argument("--theta2", type=float, default=None)
    p.add_argument("--omega3", type=float, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--checkpoint", default=None, help="a VIN checkpoint (default: the shipped one)")
    p.add_argument("--out", default="results", help="output directory")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("sweep", help="choose theta1, theta2, omega3 on validation maps")
    p.add_argument("--size", type=_size, default=28)
    p.add_argument("--maps", type=positive_int, default=2_000, help="validation maps")
    p.add_argument("--theta1", type=_float_list, default=[0.5, 1.0, 2.0, 3.0])
    p.add_argument("--theta2", type=_float_list, default=[0.5, 1.0, 2.0, 3.0])
    p.add_argument("--omega3", type=_float_list, default=[0.0, 0.05])
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--out", default="results/sweep.json")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("robustness", help="VIN vs PPO vs DQN under the paper's attack and its random baseline")
    p.add_argument("--agents", default="vin,ppo,dqn", help="comma-separated agents among vin, ppo, dqn")
    p.add_argument("--n", type=positive_int, nargs="+", default=[1, 2, 3], help="numbers of obstacles")
    p.add_argument("--strategies", default="paper,random-turning", help="comma-separated strategies")
    p.add_argument("--size", type=_size, default=28)
    p.add_argument("--maps", type=positive_int, default=200, help="held-out maps (generate_maps(20000, size, 0)[10000:])")
    p.add_argument("--no-transfer", action="store_true", help="do not attack PPO/DQN with cells chosen on the VIN's path")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--vin", default=None, help="a VIN checkpoint (default: the shipped one)")
    p.add_argument("--ppo", default=None, help="a PPO model .zip (default: the shipped one)")
    p.add_argument("--dqn", default=None, help="a DQN model .zip (default: the shipped one)")
    p.add_argument("--out", default="results/robustness", help="output directory")
    p.add_argument("--no-figure", action="store_true")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_robustness)
    return parser


def _add_baseline_training(tsub) -> None:
    """``gridnav train ppo|dqn`` when the baselines module is present."""
    try:
        from agents import baselines
    except ImportError:
        return
    baselines.add_cli(tsub)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, TypeError, FileNotFoundError) as exc:
        print(f"gridnav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gridnav: interrupted; rerun with --resume to continue", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
