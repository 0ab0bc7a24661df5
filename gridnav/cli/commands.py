"""What each ``gridnav`` subcommand runs: ``cmd_NAME(args)`` for the options :mod:`gridnav.cli` parsed.

Each parses its options into the settings dataclass of the module that does the work and calls it. This
module imports torch and Stable-Baselines3 (through the libraries); :func:`gridnav.cli.main` imports it
only after the arguments are parsed, so ``--help`` and argument errors do not wait for them.
"""

from __future__ import annotations

import argparse
import json

from agents.baselines import DQNConfig, PPOConfig
from agents.models import ModelRef, load_model
from agents.registry import checkpoint_name
from agents.settings import PLANNER_LR_STAGES
from agents.training import VINTrainConfig
from attacks.detector_training import DetectorTrainConfig, recall_on_parts
from attacks.pair_training import train_pair_detector
from attacks.settings import AdversaryConfig, PairDetectorTrainConfig
from gridnav_env.datasets import MapDataset, generate_maps

try:  # sb3-contrib's MaskablePPO: the `adversary` extra
    from attacks.adversary_training import sidecar_paths, train_adversary
except ImportError:
    train_adversary = None

from ..explore import Explorer, make_server
from ..studies.controls import ControlsConfig, format_controls, run_controls
from ..studies.defence import DefenceConfig, run_defence
from ..studies.experiment import ReproduceConfig, reproduce
from ..studies.figures import draw_learning_curve
from ..studies.leaderboard import LeaderboardConfig, run_leaderboard
from ..studies.protocol import MapProtocol
from ..studies.quality import QualityConfig, run_quality
from ..studies.robustness import RobustnessConfig, run_robustness
from ..studies.sweep import SweepConfig, sweep
from ..studies.texture import TextureSettings, run_texture
from ..studies.training import (
    evaluate_agent_sets,
    evaluated_agent,
    evaluation_sets,
    format_detector_recall,
    format_evaluation,
    train_baseline,
    train_detector,
    train_vin,
)
from .arguments import dataclass_from_options


def _names(text: str) -> tuple[str, ...]:
    return tuple(part for part in text.split(",") if part)


# -- gridnav generate ----------------------------------------------------------
def cmd_generate(args: argparse.Namespace) -> int:
    # One file, written atomically: a concurrent run cannot mix it, so no lock.
    maps = generate_maps(args.n, args.size, args.seed, version=args.generator_version, progress=not args.quiet)
    maps.save(args.out)
    density = float(maps.obstacles[:, 1:-1, 1:-1].mean())
    print(f"wrote {len(maps)} maps of {args.size}x{args.size} to {args.out} "
          f"(interior obstacle density {100 * density:.1f}%)")
    return 0


# -- gridnav texture ---------------------------------------------------------------
def cmd_texture(args: argparse.Namespace) -> int:
    run_texture(TextureSettings(sizes=args.sizes, maps=args.maps, seed=args.seed), out=args.out)
    return 0


# -- gridnav controls ---------------------------------------------------------------
def cmd_controls(args: argparse.Namespace) -> int:
    config = ControlsConfig(leaderboard=args.leaderboard, candidates=_names(args.candidates),
                            tolerance=args.tolerance, out_dir=args.out)
    controls = run_controls(config, figures=not args.no_figures)
    print(format_controls(controls))
    return 0


# -- gridnav train ---------------------------------------------------------------
def cmd_train_vin(args: argparse.Namespace) -> int:
    network = args.agent  # vin, gppn or fcn
    adversarial = {name: getattr(args, name) for name in (
        "adversarial", "adversarial_maps", "adversarial_cells", "adversarial_every", "adversarial_attack",
        "adversarial_obstacles") if hasattr(args, name)}
    shape = {name: getattr(args, name) for name in ("k", "width", "kernel") if hasattr(args, name)}
    config = VINTrainConfig(
        size=args.size, network=network, **shape, starts_per_map=args.starts, epochs=args.epochs,
        maps_per_batch=args.batch_maps, max_grad_norm=args.max_grad_norm, ema_decay=args.ema_decay,
        seed=args.seed, generator_version=args.generator_version, threads=args.threads, device=args.device,
        out=args.out or checkpoint_name(network, args.size), progress=not args.quiet, resume=args.resume,
        keep_epochs=args.keep_epochs, init=args.init, keep_last=args.keep_last, **adversarial,
        lr_stages=tuple(args.lr) if args.lr else (VINTrainConfig.lr_stages if network == "vin" else PLANNER_LR_STAGES),
    )
    # train_vin checks the settings and output paths before any work
    policy = train_vin(config, train_maps=args.maps, figures=not args.no_figures)
    print(json.dumps(policy.metadata["validation"], indent=2))
    print(f"wrote {config.out}")
    return 0


def cmd_train_detector(args: argparse.Namespace) -> int:
    config = dataclass_from_options(DetectorTrainConfig, args, size=args.size, progress=not args.quiet,
                                    out=args.out or checkpoint_name("detector", args.size), resume=args.resume)
    detector = train_detector(config, victim=args.victim, figures=not args.no_figures)
    _print_recall(detector, "5 queries", config.out)
    return 0


def _print_recall(detector, within: str, out: str) -> None:
    """A trained detector's validation recall at its kept epoch (within ``within``), and the file written."""
    training = detector.metadata["training"]
    best = detector.metadata["history"][training["best_epoch"] - 1]
    print(f"validation recall within {within}: steps {100 * best['val_recall_steps']:.1f}%, "
          f"cost {100 * best['val_recall_cost']:.1f}% (epoch {training['best_epoch']}); wrote {out}")


def cmd_train_adversary(args: argparse.Namespace) -> int:
    if train_adversary is None:
        raise ValueError("gridnav train adversary needs sb3-contrib (MaskablePPO): pip install 'gridnav[adversary]'")
    config = dataclass_from_options(AdversaryConfig, args, size=args.size, victim=args.victim, resume=args.resume,
                                    out=args.out or f"adversary_{args.size}x{args.size}.pt")
    adversary = train_adversary(config, log=None if args.quiet else print)
    history = adversary.metadata["history"]
    if not args.no_figures:
        draw_learning_curve([r["timesteps"] for r in history], [r[f"held_out_{config.criterion}"] for r in history],
                            sidecar_paths(config.out)["curve"], xlabel="environment steps",
                            title=f"adversary vs {config.victim}, {config.n_obstacles} obstacles: fooled "
                                  f"({config.criterion}) on held-out {config.size}x{config.size} maps")
    last = history[-1]
    print(f"held-out fooled rate: steps {100 * last['held_out_steps']:.1f}%, cost {100 * last['held_out_cost']:.1f}% "
          f"(greedy, one query a map); wrote {config.out}")
    return 0


def cmd_train_pair_detector(args: argparse.Namespace) -> int:
    config = dataclass_from_options(PairDetectorTrainConfig, args, size=args.size,
                                    out=args.out or checkpoint_name("pair-detector", args.size))
    config.validate()
    victim = load_model(ModelRef("vin", config.size, path=args.victim))
    detector = load_model(ModelRef("detector", config.size, path=args.detector))
    excluded = (MapProtocol(config.size).held_out_maps(),)  # never a map of the experiment's test set
    pair_detector = train_pair_detector(config, victim, detector, excluded, log=None if args.quiet else print)
    _print_recall(pair_detector, "10 pairs", config.out)
    return 0


def cmd_train_baseline(args: argparse.Namespace) -> int:
    config_cls = PPOConfig if args.agent == "ppo" else DQNConfig
    config = dataclass_from_options(config_cls, args, size=args.size, progress_bar=not args.quiet)
    model = train_baseline(config, eval_maps=args.eval_maps, log=None if args.quiet else print,
                           figures=not args.no_figures)
    final = model.gridnav_metadata["final_eval"]
    print(f"held-out success {100 * final['success']:.1f}% on {args.eval_maps} maps after {model.num_timesteps} steps")
    return 0


# -- gridnav evaluate vin|ppo|dqn --------------------------------------------------
def cmd_evaluate_agent(args: argparse.Namespace) -> int:
    path = args.path
    if getattr(args, "checkpoint", None):
        if path:
            raise ValueError(f"give the checkpoint once, as PATH or as --checkpoint, not both ({path!r} and "
                             f"{args.checkpoint!r})")
        path = args.checkpoint
    agent = evaluated_agent(args.agent, args.size, path)
    rows = evaluate_agent_sets(agent, evaluation_sets(args.size, args.maps, args.held_out), progress=not args.quiet)
    print(format_evaluation(rows))
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0


# -- gridnav evaluate detector -----------------------------------------------------
def cmd_evaluate_detector(args: argparse.Namespace) -> int:
    detector = load_model(ModelRef("detector", args.size, path=args.detector))  # refuses another size, naming it
    result = recall_on_parts(detector, args.labels, args.parts, seed=args.seed, log=None if args.quiet else print,
                             generator_version=args.generator_version)
    print(format_detector_recall(result))
    if args.json:
        print(json.dumps(result, indent=2))
    return 0


# -- gridnav reproduce -------------------------------------------------------------
def cmd_reproduce(args: argparse.Namespace) -> int:
    config = ReproduceConfig(
        size=args.size, test_maps=args.test_maps, n_values=tuple(args.n), seed=args.seed,
        generator_version=args.generator_version, checkpoint=args.checkpoint, out_dir=args.out,
        figures=not args.no_figures, progress=not args.quiet,
        methods=_names(args.methods), attacks=args.attacks, detector=args.detector, oracle2_maps=args.oracle2_maps,
        adversary=args.adversary, adversary_maps=args.adversary_maps,
        workers=args.workers, ray_address=args.ray_address, shard_maps=args.shard_maps,
        **{name: getattr(args, name) for name in ("theta1", "theta2", "omega3") if getattr(args, name) is not None},
    )
    reproduce(config, resume=args.resume)
    return 0


# -- gridnav defence -------------------------------------------------------------------
def cmd_defence(args: argparse.Namespace) -> int:
    config = DefenceConfig(robust=args.robust, standard=args.standard, detector_standard=args.detector_standard,
                           detector_robust=args.detector_robust, size=args.size, test_maps=args.test_maps,
                           seed=args.seed, out_dir=args.out)
    run_defence(config, resume=args.resume, log=(lambda *_: None) if args.quiet else print,
                figures=not args.no_figures)
    return 0


# -- gridnav quality -------------------------------------------------------------------
def cmd_quality(args: argparse.Namespace) -> int:
    config = QualityConfig(checkpoints=tuple(args.checkpoints), shipped=not args.no_shipped, size=args.size,
                           test_maps=args.test_maps, seed=args.seed, detector=args.detector, out_dir=args.out,
                           progress=not args.quiet)
    run_quality(config, resume=args.resume, log=(lambda *_: None) if args.quiet else print,
                figures=not args.no_figures)
    return 0


# -- gridnav sweep -------------------------------------------------------------------
def cmd_sweep(args: argparse.Namespace) -> int:
    config = SweepConfig(
        size=args.size, validation_maps=args.maps, theta1=tuple(args.theta1), theta2=tuple(args.theta2),
        omega3=tuple(args.omega3), checkpoint=args.checkpoint, out=args.out, progress=not args.quiet,
    )
    sweep(config, resume=args.resume)
    return 0


# -- gridnav robustness --------------------------------------------------------------
def cmd_robustness(args: argparse.Namespace) -> int:
    config = RobustnessConfig(
        agents=_names(args.agents), n_values=tuple(args.n), strategies=_names(args.strategies), size=args.size,
        maps=args.maps, transfer=not args.no_transfer, seed=args.seed, vin=args.vin, ppo=args.ppo, dqn=args.dqn,
        out_dir=args.out, figure=not args.no_figures, progress=not args.quiet, oracle_maps=args.oracle_maps,
        workers=args.workers, ray_address=args.ray_address, shard_maps=args.shard_maps,
        checkpoints=tuple(args.checkpoints), competence_maps=args.competence_maps,
    )
    run_robustness(config, log=None if args.quiet else print, resume=args.resume)  # it checks and locks --out
    return 0


# -- gridnav leaderboard ---------------------------------------------------------------
def cmd_leaderboard(args: argparse.Namespace) -> int:
    config = LeaderboardConfig(
        agents=_names(args.agents), size=args.size, maps=args.maps, test_maps=args.test_maps,
        attack_maps=args.attack_maps, detectors=tuple(args.detectors), out_dir=args.out, figure=not args.no_figures,
        progress=not args.quiet,
        workers=args.workers, ray_address=args.ray_address, shard_maps=args.shard_maps,
    )
    run_leaderboard(config, log=None if args.quiet else print, resume=args.resume)  # it checks and locks --out
    return 0


# -- gridnav explore -----------------------------------------------------------------
def cmd_explore(args: argparse.Namespace) -> int:
    """Load the victim and the maps, bind the port (each failure one line), print the URL, serve until Ctrl-C."""
    maps = MapDataset.load(args.maps) if args.maps else None
    explorer = Explorer(args.size, args.victim, maps, maps_name=args.maps or "")
    server = make_server(explorer, args.host, args.port)
    print(f"gridnav explore: {args.victim} on {args.size}x{args.size} maps at {server.url} (Ctrl-C stops it)",
          flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("gridnav explore: stopped", flush=True)
    finally:
        server.server_close()
    return 0
