"""The ``gridnav`` command line (also ``python -m gridnav``): its parser, and :func:`main`.

Each subcommand parses its options into the settings dataclass of the module
that does the work and calls it (:mod:`gridnav.cli.commands`): ``generate`` (:func:`gridnav_env.generate_maps`),
``train vin|gppn|fcn|ppo|dqn|detector|pair-detector`` and ``evaluate vin|gppn|fcn|ppo|a2c|dqn|detector``
(:mod:`gridnav.studies.training`),
``reproduce`` (:mod:`gridnav.studies.experiment`), ``sweep`` (:mod:`gridnav.studies.sweep`),
``robustness`` (:mod:`gridnav.studies.robustness`), ``quality`` (:mod:`gridnav.studies.quality`), ``defence``
(:mod:`gridnav.studies.defence`) and ``explore`` (:mod:`gridnav.explore`, a local web page). User mistakes (bad
arguments, unreadable files) print one line ``gridnav: error: ...`` and exit
with status 2, without a traceback. Arguments and output paths are checked
first (argparse types, then the settings dataclass), data after, and only
then does long work start. Every command that writes a set of files
(``train``, ``reproduce``, ``sweep``, ``robustness``, ``quality``, ``defence``) holds a lock on its
output while it runs, so two runs cannot write into one ``--out`` at once.

The parser reads its options' defaults from the torch-free settings modules (:mod:`agents.settings`,
:mod:`attacks.settings`, :mod:`gridnav.cli.settings`), and :func:`main` imports :mod:`gridnav.cli.commands`, which
imports torch and Stable-Baselines3, only once the arguments are parsed: ``gridnav --help``, any
subcommand's ``--help`` and argument errors answer in well under a second.
"""

from __future__ import annotations

import argparse
import sys

from agents.models import ModelRef  # torch-free: a victim's file is checked before the commands import torch
from agents.settings import (
    ADVERSARIAL_ATTACKS,
    IMITATION_NETWORKS,
    PLANNER_LR_STAGES,
    DQNConfig,
    PPOConfig,
    VINTrainSettings,
)
from attacks.settings import DETECTOR_SEED, AdversaryConfig, DetectorTrainConfig, PairDetectorTrainConfig
from gridnav_env.sizes import DEFAULT_GENERATOR_VERSION

from .arguments import (
    MAX_GENERATED_MAPS,
    add_dataclass_options,
    add_size_option,
    attack_set,
    count_or_all,
    finite_float,
    float_list,
    generator_version,
    int_at_most,
    nonnegative_int,
    output_dir,
    output_file_of,
    part_list,
    positive_int,
    ray_address,
    scorer_list,
    scorer_value,
    size_list,
    thread_count,
    worker_count,
)
from .settings import (
    DEFAULT_EVAL_MAPS,
    DEFAULT_EVALUATE_MAPS,
    EVALUATED_AGENTS,
    DefenceSettings,
    LeaderboardSettings,
    QualitySettings,
    ReproduceSettings,
    RobustnessSettings,
    SweepSettings,
    TextureSettings,
    workers_over_cores,
)


# -- the parser ------------------------------------------------------------------------
def _add_generate(sub) -> None:
    p = _command(sub, "generate")
    add_size_option(p, 28)
    p.add_argument("--n", type=int_at_most(MAX_GENERATED_MAPS), default=20_000, help="maps to draw")
    _add_seed(p, 0)
    _add_generator_version(p, "the maps")
    p.add_argument("--out", type=output_file_of(".npz", kind="map dataset"), required=True, help="output .npz path")
    _add_last(p, "cmd_generate", "no progress bar")


def _command(sub, name: str) -> argparse.ArgumentParser:
    """The parser of ``gridnav NAME``: its help line and description (:data:`ABOUT`), then what it writes
    (:data:`WRITES`)."""
    help, description = ABOUT[name]
    return sub.add_parser(name, help=help, description=f"{description}\n\n{WRITES[name]}")


def _add_seed(p: argparse.ArgumentParser, default: int, help: str = "random seed") -> None:
    """The ``--seed`` option: a non-negative integer."""
    p.add_argument("--seed", type=nonnegative_int, default=default, help=help)


def _add_out_dir(p: argparse.ArgumentParser, default: str, resume: str | None = None) -> None:
    """``--out``, the output directory of a study, and its ``--resume`` (``resume``: what a resumed run keeps)."""
    p.add_argument("--out", type=output_dir, default=default, help="output directory")
    if resume is not None:
        p.add_argument("--resume", action="store_true", help=resume)


def _add_last(p: argparse.ArgumentParser, func: str, quiet: str = "no progress bar or log",
              figures: str | None = None, *aliases: str) -> None:
    """A command's last options and the ``cmd_`` function of :mod:`gridnav.cli.commands` that runs it.

    ``--no-figures`` (with ``aliases``: other spellings of it) for every command that draws figures
    (``figures``: the PNG files it skips), then ``--quiet`` (``quiet``: what it silences).
    """
    if figures is not None:
        p.add_argument("--no-figures", *aliases, dest="no_figures", action="store_true", help=f"skip {figures}")
    p.add_argument("--quiet", action="store_true", help=quiet)
    p.set_defaults(func=func)


def _add_generator_version(p: argparse.ArgumentParser, what: str, default: int = DEFAULT_GENERATOR_VERSION) -> None:
    """The ``--generator-version`` option of every command that draws maps."""
    p.add_argument("--generator-version", type=generator_version, default=default,
                   help=f"generator version of {what}: 1 (GridNav-*-v1, fitted to the authors' texture) or 0 "
                        "(GridNav-*-v0, the maps every shipped model but the FCN was trained on)")


def _add_texture(sub) -> None:
    d = TextureSettings()
    p = _command(sub, "texture")
    p.add_argument("--sizes", type=size_list, default=d.sizes, help="map sizes, comma-separated (default 8,16,28)")
    p.add_argument("--maps", type=int_at_most(MAX_GENERATED_MAPS), default=d.maps, help="maps per version and size")
    _add_seed(p, d.seed, "random seed of the drawn maps")
    p.add_argument("--out", type=output_file_of(".json", kind="JSON"), default=None,
                   help="also write every number to this JSON file")
    p.set_defaults(func="cmd_texture")


def _add_controls(sub) -> None:
    p = _command(sub, "controls")
    p.add_argument("leaderboard", help="a leaderboard.json written by gridnav leaderboard")
    p.add_argument("--candidates", required=True,
                   help="comma-separated victims of the leaderboard (VINs) that can be the matched VIN")
    p.add_argument("--tolerance", type=finite_float, default=2.0,
                   help="the most a matched pair's clean success may differ, in points (> 0)")
    _add_out_dir(p, "results/controls")
    p.add_argument("--no-figures", action="store_true", help="skip controls.png")
    p.set_defaults(func="cmd_controls")


#: ``gridnav train vin|gppn|fcn``: each network's help line and its name in descriptions.
IMITATION_HELP = {"vin": "train a VIN by imitation of the Dijkstra expert",
                  "gppn": "train a Gated Path Planning Network (Lee et al. 2018) by imitation, as a VIN",
                  "fcn": "train the reactive fully-convolutional planner (no value iteration) by imitation, as a VIN"}
IMITATION_LABEL = {"vin": "a VIN", "gppn": "a GPPN", "fcn": "the reactive FCN planner"}


def _add_imitation_options(t, d: VINTrainSettings, network: str) -> None:
    """The options of ``gridnav train vin|gppn|fcn`` (the architecture's and, for the VIN, adversarial training)."""
    lr_default = d.lr_stages if network == "vin" else PLANNER_LR_STAGES
    add_size_option(t, d.size)
    t.add_argument("--maps", type=positive_int, default=None,
                   help="training maps: the first of the experiment's training half (default: all 10,000)")
    t.add_argument("--starts", type=positive_int, default=d.starts_per_map, help="random start states per map")
    t.add_argument("--epochs", type=positive_int, default=d.epochs, help="training epochs")
    t.add_argument("--batch-maps", type=positive_int, default=d.maps_per_batch,
                   help="maps per batch (one VI pass each)")
    t.add_argument("--max-grad-norm", type=finite_float, default=d.max_grad_norm, help="gradient-norm clip (> 0)")
    t.add_argument("--ema-decay", type=finite_float, default=d.ema_decay,
                   help="moving average of the weights, in [0, 1) (0: off)")
    _add_seed(t, d.seed)
    _add_generator_version(t, "the training and validation maps", d.generator_version)
    t.add_argument("--threads", type=thread_count, default=d.threads,
                   help=f"torch CPU threads, at most the cores present (default {d.threads}, as the shipped VINs)")
    t.add_argument("--device", default=d.device, choices=["cpu", "cuda"], help="torch device")
    t.add_argument("--out", type=output_file_of(".pt", kind="torch"), default=None,
                   help=f"checkpoint path (default {network}_SIZExSIZE.pt)")
    t.add_argument("--resume", action="store_true", help="continue from the state saved beside --out")
    t.add_argument("--keep-epochs", action="store_true",
                   help="also write every epoch's network beside --out (NAME.epoch001.pt, ...)")
    t.add_argument("--lr", type=float_list, default=None,
                   help=f"RMSProp learning rates, one per equal stage of the epochs (default "
                        f"{','.join(map(str, lr_default))})")
    t.add_argument("--init", default=None, help=f"start from this {network.upper()} checkpoint's weights (fine-tuning)")
    t.add_argument("--keep-last", action="store_true",
                   help="keep the last epoch's weights, not the best validation epoch's")
    if network in ("vin", "gppn"):
        t.add_argument("--k", type=positive_int, default=None,
                       help="planning iterations (default: the paper's K for a VIN, 10 / 20 / 36; the shipped GPPN's)")
    if network in ("gppn", "fcn"):
        t.add_argument("--width", type=positive_int, default=None,
                       help="hidden channels (a GPPN's l_h; default: the shipped network's)")
    if network == "gppn":
        t.add_argument("--kernel", type=positive_int, default=None,
                       help="the LSTM update's odd kernel f (default: the shipped GPPN's)")
    if network != "vin":
        return
    a = t.add_argument_group("adversarial training (attacks.defence)")
    a.add_argument("--adversarial", action="store_true",
                   help="before epochs, add training maps on which one obstacle fools the network as it is")
    a.add_argument("--adversarial-maps", type=positive_int, default=d.adversarial_maps,
                   help="training maps attacked per round")
    a.add_argument("--adversarial-cells", type=positive_int, default=d.adversarial_cells,
                   help="fooling cells kept per fooled map (one attacked map each)")
    a.add_argument("--adversarial-every", type=positive_int, default=d.adversarial_every,
                   help="a round before every this many epochs")
    a.add_argument("--adversarial-attack", default=d.adversarial_attack, choices=list(ADVERSARIAL_ATTACKS),
                   help="how the fooling cells are found: every cell alone, the detector's top 5, or greedy "
                        "search over the paper's top 20 for a set of --adversarial-obstacles cells")
    a.add_argument("--adversarial-obstacles", type=positive_int, default=d.adversarial_obstacles,
                   help="obstacles per attacked map of the greedy attack (the others add one)")


def _add_train(sub) -> None:
    p = sub.add_parser("train", help="train an agent")
    tsub = p.add_subparsers(dest="agent", required=True, metavar="AGENT")
    d = VINTrainSettings()
    for network in IMITATION_NETWORKS:
        t = tsub.add_parser(network, help=IMITATION_HELP[network],
                            description=f"Train {IMITATION_LABEL[network]} by imitation of the Dijkstra expert on the "
                                        "first --maps maps of the attack experiment's training half.\n\n"
                                        + WRITES["train vin"])
        _add_imitation_options(t, d, network)
        _add_last(t, "cmd_train_vin", figures="NAME.curve.png")

    for kind, config_cls in (("ppo", PPOConfig), ("dqn", DQNConfig)):
        t = tsub.add_parser(
            kind, help=f"train an SB3 {kind.upper()} baseline with GridNavCNN features",
            description=f"Train {kind.upper()} on fresh GridNav maps, evaluating greedy success on held-out maps "
                        f"(generate_maps(20000, size, 0)[10000:]). Every {config_cls.__name__} field is an option."
                        "\n\n" + WRITES["train baseline"],
        )
        add_size_option(t, config_cls.size)
        t.add_argument("--eval-maps", type=positive_int, default=DEFAULT_EVAL_MAPS,
                       help=f"held-out maps of the periodic evaluation (default {DEFAULT_EVAL_MAPS})")
        _add_last(t, "cmd_train_baseline", "no evaluation log and no progress bar", "NAME.curve.png")
        add_dataclass_options(t, config_cls, skip=("size", "progress_bar"))
    t = tsub.add_parser(
        "detector", help="train the learned vulnerability detector on the oracle's labels",
        description="Label fresh maps (a seed of their own) with the exhaustive one-obstacle oracle against a VIN, "
                    "then train the detector of strategy='learned' on them.\n\n" + WRITES["train detector"],
    )
    add_size_option(t, DetectorTrainConfig.size)
    t.add_argument("--victim", default=None, help="the VIN checkpoint to label against (default: the shipped one)")
    t.add_argument("--out", type=output_file_of(".pt", kind="torch"), default=None,
                   help="detector path (default detector_SIZExSIZE.pt)")
    t.add_argument("--resume", action="store_true", help="continue from the state saved beside --out")
    _add_last(t, "cmd_train_detector", figures="NAME.curve.png")
    add_dataclass_options(t, DetectorTrainConfig, skip=("size", "progress", "out", "resume"))
    t = tsub.add_parser(
        "adversary", help="train an adversary that places obstacles (MaskablePPO on GridNavAttack-*-v0)",
        description="Train the learned adversary with sb3-contrib's MaskablePPO on the attack environment "
                    "GridNavAttack-SIZExSIZE-v0 (fresh maps; obstacles placed one at a time against the victim), "
                    "evaluating it greedily on held-out maps of the Table 1 protocol the victim solves. Every "
                    "AdversaryConfig field is an option.\n\n" + WRITES["train adversary"],
    )
    add_size_option(t, AdversaryConfig.size)
    t.add_argument("--victim", default=AdversaryConfig.victim,
                   help="the victim the adversary trains against: vin, gppn, fcn, ppo, dqn or KIND:PATH (default vin)")
    t.add_argument("--out", type=output_file_of(".pt", kind="torch"), default=None,
                   help="adversary path (default adversary_SIZExSIZE.pt)")
    t.add_argument("--resume", action="store_true", help="continue from the state saved beside --out")
    _add_last(t, "cmd_train_adversary", "no log", "NAME.curve.png")
    add_dataclass_options(t, AdversaryConfig, skip=("size", "victim", "out", "resume"))
    t = tsub.add_parser(
        "pair-detector", help="train the learned pair attack on exact labels of the detector's pool pairs",
        description="Label fresh maps (a seed of their own) against a VIN: every pair of the single-cell "
                    "detector's best POOL-SIZE cells, judged by the VIN; then train the pair detector that ranks "
                    "those pairs.\n\n" + WRITES["train pair-detector"],
    )
    add_size_option(t, PairDetectorTrainConfig.size)
    t.add_argument("--victim", default=None, help="the VIN checkpoint to label against (default: the shipped one)")
    t.add_argument("--detector", default=None, help="the single-cell detector whose pool is ranked (default: the "
                                                      "shipped one)")
    t.add_argument("--out", type=output_file_of(".pt", kind="torch"), default=None,
                   help="pair detector path (default pair-detector_SIZExSIZE.pt)")
    _add_last(t, "cmd_train_pair_detector", "no log")
    add_dataclass_options(t, PairDetectorTrainConfig, skip=("size", "out"))


#: The agents of ``gridnav evaluate`` of which no model is shipped (``a2c:PATH`` victims only): PATH is required.
UNSHIPPED_AGENTS = ("a2c",)


def _add_evaluate(sub) -> None:
    p = sub.add_parser("evaluate", help="evaluate an agent")
    esub = p.add_subparsers(dest="agent", required=True, metavar="AGENT")
    for kind, file in EVALUATED_AGENTS.items():
        if kind == "vin":
            e = esub.add_parser("vin", help="accuracy, success and trajectory difference of a VIN",
                                description="Evaluate a VIN as the authors do: on their test set and held-out maps, "
                                            "or on --maps.\n\n" + EVALUATE_TABLE + "\n\n" + WRITES["evaluate"])
        elif kind in ("gppn", "fcn"):
            e = esub.add_parser(kind, help=f"accuracy, success and trajectory difference of a {kind.upper()} planner",
                                description=f"Evaluate a {kind.upper()} planner on the VIN authors' test set and "
                                            "held-out maps, or on --maps, as `gridnav evaluate vin` evaluates a "
                                            "VIN.\n\n" + EVALUATE_TABLE + "\n\n" + WRITES["evaluate"])
        else:
            e = esub.add_parser(kind, help=f"success, steps and action accuracy of an SB3 {kind.upper()} model",
                                description=f"Evaluate {kind.upper()} on the VIN authors' test set and held-out maps, "
                                            "or on --maps, as `gridnav evaluate vin` evaluates a VIN: greedy "
                                            "actions.\n\n" + EVALUATE_TABLE + "\n\n" + WRITES["evaluate"])
        if kind in UNSHIPPED_AGENTS:  # no model of this kind is shipped: the file is needed
            e.add_argument("path", metavar="PATH", help=f"{file} to evaluate")
        else:
            e.add_argument("path", nargs="?", default=None, metavar="PATH",
                           help=f"{file} to evaluate (default: the one shipped for --size)")
        add_size_option(e, 28)
        if kind == "vin":
            e.add_argument("--checkpoint", default=None, help="a VIN checkpoint, as PATH (default: the shipped one)")
        e.add_argument("--maps", default=None, help="a .npz dataset or an authors' .mat test set")
        e.add_argument("--held-out", type=positive_int, default=DEFAULT_EVALUATE_MAPS,
                       help="generated held-out maps to evaluate")
        e.add_argument("--json", action="store_true", help="also print the numbers as JSON")
        _add_last(e, "cmd_evaluate_agent", "no progress bar")
    d = esub.add_parser("detector", help="recall of a vulnerability detector on labelled maps it never saw",
                        description="Of the maps the oracle fools, the share whose top 1, 2, 5, 10 and 20 detector "
                                    "cells hold a fooling cell (the fraction of the oracle's success those queries "
                                    "reach), with 95%% Wilson intervals, on label parts of the detector's map seed "
                                    "past its training maps. Missing parts are labelled against the detector's "
                                    "reference VIN first (about a minute per 1,000 28x28 maps).\n\n"
                                    + WRITES["evaluate detector"])
    add_size_option(d, 28)
    d.add_argument("--detector", default=None, help="a detector file (default: the shipped one)")
    d.add_argument("--labels", type=output_dir, default=DetectorTrainConfig.labels,
                   help="the label parts directory (read, and written for missing parts)")
    d.add_argument("--parts", type=part_list, required=True,
                   help="parts of the detector's map seed, FIRST-LAST or a comma list (the shipped 28x28 detector "
                        "trained on parts 0-169)")
    _add_seed(d, DETECTOR_SEED, "the map seed of the parts")
    _add_generator_version(d, "the parts' maps")
    d.add_argument("--json", action="store_true", help="also print the numbers as JSON")
    _add_last(d, "cmd_evaluate_detector", "no labelling progress lines")


_SCORER_HELP = {"theta1": "peak distance of v1", "theta2": "peak distance of v2",
                "omega3": "weight of the distance to the goal"}


def _add_scorer_options(p: argparse.ArgumentParser, grid: SweepSettings | None) -> None:
    """``--theta1``, ``--theta2``, ``--omega3``: one value each (default: the sweep's choice), or a sweep's lists."""
    for name, text in _SCORER_HELP.items():
        positive = name != "omega3"
        if grid is None:
            p.add_argument(f"--{name}", type=scorer_value(name, positive=positive), default=None,
                           help=f"{text} (default: attacks.scoring.DEFAULT_{name.upper()}, the sweep's choice)")
        else:
            p.add_argument(f"--{name}", type=scorer_list(name, positive=positive), default=list(getattr(grid, name)),
                           help=f"comma-separated {name} values, {text}")


def _add_reproduce(sub) -> None:
    d = ReproduceSettings()
    p = _command(sub, "reproduce")
    add_size_option(p, d.size)
    p.add_argument("--test-maps", type=positive_int, default=d.test_maps,
                   help="held-out maps the VIN solves that are attacked")
    p.add_argument("--n", type=positive_int, nargs="+", default=list(d.n_values), help="numbers of obstacles")
    p.add_argument("--methods", default=",".join(d.methods), help="comma-separated strategies")
    p.add_argument("--attacks", type=attack_set, default=d.attacks,
                   help="comma-separated among table1, all, oracle2, adversary: 'all' adds the exhaustive oracle, "
                        "gradient, greedy/beam search, query-matched baselines, the learned detector and the recall "
                        "curves; 'oracle2' the exhaustive two-obstacle oracle (every pair of cells) on --oracle2-maps "
                        "maps; 'adversary' the learned adversary beside beam search at equal queries on "
                        "--adversary-maps maps")
    p.add_argument("--oracle2-maps", type=count_or_all, default=d.oracle2_maps,
                   help="test maps of the two-obstacle oracle, the first N, or 'all' (about 20 s a map at 28x28 on "
                        "2 busy cores: 'all' is for a cluster)")
    p.add_argument("--detector", default=None,
                   help="the learned rows' detector file (default: the shipped one; see `gridnav train detector`)")
    p.add_argument("--adversary", default=None,
                   help="the adversary rows' adversary file (default: the shipped one; see `gridnav train adversary`)")
    p.add_argument("--adversary-maps", type=count_or_all, default=d.adversary_maps,
                   help="test maps of the adversary rows, the first N, or 'all'")
    _add_scorer_options(p, None)
    _add_seed(p, d.seed)
    _add_generator_version(p, "the maps", d.generator_version)
    p.add_argument("--checkpoint", default=None, help="a VIN checkpoint (default: the shipped one)")
    _add_out_dir(p, d.out_dir, "continue an interrupted run in --out")
    _add_scale_out_options(p, d.shard_maps)
    _add_last(p, "cmd_reproduce", figures="the figures (fig1_vin_path.png, fig2_candidates.png, fig3_success.png, "
                                          "...)")


def _add_scale_out_options(p: argparse.ArgumentParser, shard_maps: int) -> None:
    """``--workers``, ``--ray-address``, ``--shard-maps`` (:mod:`gridnav.run.parallel`)."""
    g = p.add_argument_group("scale-out (the outputs are the same however the work is spread)")
    g.add_argument("--workers", type=worker_count, default=1,
                   help="worker processes of this machine, one core each (1: all work in this process); with "
                        "--ray-address local, the CPUs of the Ray instance started here (1: all the cores)")
    g.add_argument("--force-workers", action="store_true",
                   help="allow more --workers than the CPU cores here (each worker is a process with its own copy "
                        "of the models; more than the cores run no faster)")
    g.add_argument("--ray-address", type=ray_address, default=None,
                   help="run the shards on a Ray cluster: 'local' starts one here, 'auto' or [ray://]HOST:PORT joins "
                        "a running one (needs pip install \"gridnav[ray]\"; every node needs the same gridnav)")
    g.add_argument("--shard-maps", type=positive_int, default=shard_maps,
                   help="maps per shard, the grain of scheduling and of --resume (a resumed run needs the same)")


def _add_defence(sub) -> None:
    d = DefenceSettings()
    p = _command(sub, "defence")
    p.add_argument("robust", help="the robust VIN checkpoint")
    p.add_argument("--standard", default=None, help="the standard VIN checkpoint (default: the shipped one)")
    p.add_argument("--detector-standard", default=None,
                   help="the learned attack's detector against the standard VIN (default: the shipped one)")
    p.add_argument("--detector-robust", default=None,
                   help="the detector against the robust VIN (retrained against it: `gridnav train detector "
                        "--victim ROBUST`; default: the shipped one, a transfer attack)")
    add_size_option(p, d.size)
    p.add_argument("--test-maps", type=positive_int, default=d.test_maps, help="held-out maps both models solve")
    _add_seed(p, d.seed)
    _add_out_dir(p, d.out_dir, "keep the attacks already done in --out")
    _add_last(p, "cmd_defence", "no log", "defence.png")


def _add_quality(sub) -> None:
    d = QualitySettings()
    p = _command(sub, "quality")
    p.add_argument("checkpoints", nargs="*", metavar="VICTIM",
                   help="a VIN checkpoint file (PATH or vin:PATH), or ppo:PATH / dqn:PATH for an SB3 model")
    p.add_argument("--no-shipped", action="store_true", help="do not attack the shipped VIN too")
    add_size_option(p, d.size)
    p.add_argument("--test-maps", type=positive_int, default=d.test_maps,
                   help="solved held-out maps per victim")
    _add_seed(p, d.seed)
    p.add_argument("--detector", default=None, help="the detector file (default: the shipped one)")
    _add_out_dir(p, d.out_dir, "keep the victims already done in --out")
    _add_last(p, "cmd_quality", "no log", "quality.png, competence.png and tradeoff.png")


def _add_sweep(sub) -> None:
    d = SweepSettings()
    p = _command(sub, "sweep")
    add_size_option(p, d.size)
    p.add_argument("--maps", type=positive_int, default=d.validation_maps, help="validation maps")
    _add_scorer_options(p, d)
    p.add_argument("--checkpoint", default=None, help="a VIN checkpoint (default: the shipped one)")
    p.add_argument("--out", type=output_file_of(".json", kind="JSON"), default=d.out, help="output JSON file")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep in --out")
    _add_last(p, "cmd_sweep")


def _port(text: str) -> int:
    """``argparse`` type: a TCP port, 0..65535 (0: the system picks a free one)."""
    value = nonnegative_int(text)
    if value > 65535:
        raise argparse.ArgumentTypeError(f"expected a port in 0..65535, got {value}")
    return value


def _add_explore(sub) -> None:
    p = _command(sub, "explore")
    add_size_option(p, 28)
    p.add_argument("--victim", default="vin",
                   help="the planner attacked: vin, gppn, fcn, ppo, dqn (shipped) or KIND:PATH with KIND one of "
                        "vin, gppn, fcn, ppo, a2c, dqn")
    p.add_argument("--maps", default=None,
                   help="a .npz map dataset of your own to browse (gridnav generate writes one)")
    p.add_argument("--port", type=_port, default=8765, help="TCP port (0: any free one)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind; anything but 127.0.0.1 / localhost lets other machines click too")
    p.set_defaults(func="cmd_explore")


def _add_robustness(sub) -> None:
    d = RobustnessSettings()
    p = _command(sub, "robustness")
    p.add_argument("--agents", default=",".join(d.agents), help="comma-separated agents among vin, ppo, dqn")
    p.add_argument("--n", type=positive_int, nargs="+", default=list(d.n_values), help="numbers of obstacles")
    p.add_argument("--strategies", default=",".join(d.strategies), help="comma-separated strategies")
    add_size_option(p, d.size)
    p.add_argument("--maps", type=positive_int, default=d.maps,
                   help="held-out maps (generate_maps(20000, size, 0)[10000:])")
    p.add_argument("--no-transfer", action="store_true",
                   help="do not attack PPO/DQN with cells chosen on the VIN's path")
    p.add_argument("--oracle-maps", type=nonnegative_int, default=0,
                   help="run the exhaustive one-obstacle oracle against every agent on this many maps that all "
                        "of them solve clean (0: off)")
    p.add_argument("--checkpoints", nargs="+", default=[], metavar="VICTIM",
                   help="the competence view: attack these training checkpoints (PATH or vin:PATH for a VIN, "
                        "ppo:PATH / dqn:PATH for an SB3 model) and the compared agents' own models with "
                        "`gridnav quality`'s attacks, into OUT/competence/")
    p.add_argument("--competence-maps", type=positive_int, default=d.competence_maps,
                   help="solved held-out maps per victim of the competence view")
    _add_seed(p, d.seed)
    p.add_argument("--vin", default=None, help="a VIN checkpoint (default: the shipped one)")
    p.add_argument("--ppo", default=None, help="a PPO model .zip (default: the shipped one)")
    p.add_argument("--dqn", default=None, help="a DQN model .zip (default: the shipped one)")
    _add_out_dir(p, d.out_dir, "keep the finished shards of an interrupted run in --out")
    _add_scale_out_options(p, d.shard_maps)
    _add_last(p, "cmd_robustness", "no progress bar or log",
              "robustness.png (and, with --checkpoints, competence/'s figures)", "--no-figure")


def _add_leaderboard(sub) -> None:
    d = LeaderboardSettings()
    p = _command(sub, "leaderboard")
    p.add_argument("--agents", default=",".join(d.agents),
                   help="comma-separated victims: shipped names (vin, robust, gppn, fcn, ppo, dqn) or "
                        "NAME=KIND:PATH with KIND one of vin, gppn, fcn, ppo, a2c, dqn")
    add_size_option(p, d.size)
    p.add_argument("--maps", type=positive_int, default=d.maps,
                   help="held-out maps whose clean success is measured (generate_maps(20000, size, 0)[10000:])")
    p.add_argument("--test-maps", type=positive_int, default=d.test_maps,
                   help="maps attacked: the first held-out maps that every victim solves clean")
    p.add_argument("--attack-maps", choices=["held_out", "authors"], default=d.attack_maps,
                   help="where the attacked common maps come from: the generated held-out maps or the authors' "
                        "test set")
    p.add_argument("--detectors", nargs="+", default=[], metavar="NAME=PATH",
                   help="a victim's own learned detector (default: the shipped one, trained against the VIN)")
    _add_out_dir(p, d.out_dir, "keep the finished shards of an interrupted run in --out")
    _add_scale_out_options(p, d.shard_maps)
    _add_last(p, "cmd_leaderboard", "no progress bar or log", "leaderboard.png", "--no-figure")


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions as written; every option's default in its help, unless the help already says it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if ("(default" in text or default is None or default is False or default is argparse.SUPPRESS
                or not action.option_strings or isinstance(action, argparse._HelpAction)):
            return text
        shown = " ".join(map(str, default)) if isinstance(default, (list, tuple)) else default
        return f"{text} (default: {shown})" if text else f"(default: {shown})"


class _Parser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose subcommands show their defaults too."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)


#: Each command's help line and the start of its description (:data:`WRITES` ends it), for its --help.
ABOUT = {
    "generate": (
        "draw maps with the VIN authors' generator and save them as .npz",
        "Draw maps with the VIN authors' generator.",
    ),
    "texture": (
        "each generator version's map texture against the authors' test sets",
        "Draw maps with each generator version and compare their texture with the authors' test sets: "
        "obstacle-component sizes, lone cells, density, path length and detour ratio, with chi-square and "
        "Kolmogorov-Smirnov p-values.",
    ),
    "controls": (
        "competence or architecture: each leaderboard victim against a VIN of matched clean success",
        "Read a leaderboard.json; for every victim not among --candidates, pick the candidate VIN of closest "
        "held-out clean success and compare their attack outcomes on the common maps (McNemar, paired 95% intervals).",
    ),
    "defence": (
        "a standard and a robust VIN side by side under every attack",
        "Attack a standard and an adversarially trained VIN (`gridnav train vin --adversarial`) on the same held-out "
        "maps with every attack, white-box against each, and measure the clean cost of robustness.",
    ),
    "quality": (
        "what the victim's quality does to Table 1: the attacks against victims of several clean success levels",
        "Attack victims of several clean success levels (checkpoints: those of `gridnav train vin --keep-epochs`, "
        "and PPO or DQN checkpoints of `gridnav train ppo|dqn --save-freq` as ppo:PATH / dqn:PATH) with the paper's "
        "method, its random baseline, the oracle and the learned detector.",
    ),
    "reproduce": (
        "the paper's Table 1 with the shipped VIN (the main job)",
        "Reproduce the paper's Table 1 (Algorithm 1) with the shipped VIN.",
    ),
    "sweep": (
        "choose theta1, theta2, omega3 on validation maps",
        "Choose the scorer's theta1, theta2, omega3 on validation maps.",
    ),
    "explore": (
        "a local web page: click cells and watch a planner being fooled",
        "Serve a local web page (bound to 127.0.0.1 unless --host says otherwise) on which you pick a map, add or "
        "remove obstacles cell by cell and see the victim's new path and whether it is fooled (steps: 3 more moves "
        "or the goal not reached; cost: any costlier path), with the VIN's reward and value maps, the paper's and "
        "the learned detector's scores, the one-obstacle oracle and the attacks (paper top-k, learned, greedy) query "
        "by query.",
    ),
    "robustness": (
        "VIN vs PPO vs DQN under the paper's attack and its random baseline",
        "Attack the VIN, PPO and DQN on the same held-out maps, white-box and by transfer from the VIN's path.",
    ),
    "leaderboard": (
        "every learned planner and RL baseline under the same attacks",
        "Rank the shipped VIN, robust VIN, GPPN, reactive FCN, PPO and DQN (and any model of yours) by clean success "
        "and by how often the exhaustive oracle, the paper's top 5, the learned detector's top 5 and a greedy pair "
        "fool them, on the held-out maps they all solve.",
    ),
}


#: What each command writes, for its --help.
WRITES = {
    "generate": "Writes OUT: a .npz map dataset (obstacles, starts, goals, JSON metadata).",
    "controls": "Writes, in OUT: controls.json (every number), controls.md (the matched pairs and their tests) and "
                "controls.png (the oracle's success against clean success, one line per architecture).",
    "texture": "Writes nothing but --out (JSON, every statistic and p-value); prints markdown tables.",
    "train vin": "Writes OUT (the checkpoint, weights of the best validation epoch), OUT.state (the state to --resume "
                 "from, after every epoch), NAME.log.jsonl (one JSON line per epoch) and NAME.curve.png (validation "
                 "success per epoch).",
    "train detector": "Writes LABELS/partNNN.npz (the oracle's labels, 1,000 maps each, kept to resume), OUT (the "
                      "detector with its reference VIN), OUT.state (the state to --resume from, after every epoch) "
                      "and NAME.curve.png (validation recall per epoch).",
    "train adversary": "Writes OUT (the adversary's network with its record: settings, learning curve, training "
                       "time and machine), OUT.state (the state to --resume from, after every --eval-every "
                       "rollouts), NAME.log.jsonl (one JSON line per evaluation) and NAME.curve.png (held-out fooled "
                       "rate under the training criterion).",
    "train pair-detector": "Writes LABELS/partNNN.npz (every pool pair's outcome, PART-MAPS maps each, kept: a run "
                           "again labels only the parts it lacks; LABELS defaults to OUT.labels) and OUT (the pair "
                           "detector with its single-cell detector).",
    "train baseline": "Writes OUT (the SB3 model), NAME.json (settings, timings, evaluations), NAME.curve.csv and "
                      "NAME.curve.png (held-out success every --eval-freq steps), NAME_best.zip (the model at its best "
                      "evaluation) and, with tensorboard installed, NAME_tb/.",
    "leaderboard": "Writes OUT/leaderboard.md (the table and the paired tests), leaderboard.csv, leaderboard.json "
                   "(every number and every map's outcome), leaderboard.png (one map's fooling cells for every "
                   "victim) and progress.json; finished shards are kept in OUT/shards/ to --resume until the end.",
    "evaluate": "Writes nothing: prints a markdown table (and, with --json, the numbers as JSON).",
    "evaluate detector": "Writes LABELS/partNNN.npz for the parts not labelled yet; prints a markdown table (and, "
                         "with --json, the numbers as JSON).",
    "reproduce": "Writes, in OUT: results.json (every number and the settings), table1.csv, outcomes.npz (per-map "
                 "outcomes), progress.json and shards/ (the finished shards of unfinished units, for --resume) and "
                 "the figures: fig1_vin_path.png (the VIN's path beside a "
                 "shortest path), fig2_candidates.png, fig3_success.png, fig4_gallery.png (successful n = 2 attacks "
                 "of the paper's method, when --methods has paper and --n has 2) and vin_value_map.png "
                 "(the VIN's reward, value and "
                 "action maps before and after one of them); with --attacks all also vulnerability_heatmaps.png "
                 "(the one-obstacle oracle cell by cell beside the paper's score) and recall_curve.png; with "
                 "--attacks ...,oracle2 and a pair detector (28x28) also recall_curve_n2.png (the learned pair "
                 "attack's success against the pairs it tried, beside the pair oracle and beam search).",
    "defence": "Writes, in OUT: defence.json (every number, written after each attack), outcomes.npz (per-map "
               "successes), defence.md (the tables) and defence.png (both models under every attack).",
    "quality": "Writes, in OUT: quality.json (every number, per victim, written after each), quality.md (the table), "
               "quality.png (attack success against the VINs' clean success, the paper's rows marked), "
               "competence.png (attack success against held-out success, one line per architecture) and "
               "tradeoff.png (the oracle's success against the VINs' clean success, half the shipped VIN's marked).",
    "sweep": "Writes OUT: a JSON table of every setting's success rates and the best setting.",
    "explore": "Writes nothing: it prints the page's URL and serves it until interrupted (Ctrl-C); the page's "
               "downloads (the map as .npz, the view as PNG) are saved by the browser.",
    "robustness": "Writes, in OUT: robustness.md (the table, the same attacks on the maps every agent solves, "
                  "with paired tests, and with --oracle-maps the oracle against each agent), robustness.csv, "
                  "robustness.json (settings and every number), robustness.png, and progress.json and shards/ "
                  "(the finished shards, for --resume); with --checkpoints, competence/ (gridnav quality's outputs "
                  "for the checkpoints and the compared models: quality.json, quality.md, competence.png).",
}


#: The columns of ``gridnav evaluate vin|ppo|dqn``, for its --help.
EVALUATE_TABLE = (
    "One row per map set: maps; success (rollouts that reach the goal, within 2 x the optimal\n"
    "trajectory's states); mean steps and extra steps (moves of the successful rollouts, and beyond\n"
    "the optimal trajectory's); trajectory difference (their path-cost excess over it); accuracy (states\n"
    "of the optimal trajectories where the agent's action is the dataset's label) and optimal-action\n"
    "rate (where it is any cheapest action)."
)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gridnav", description="Grid navigation, VIN agents and obstacle attacks.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_add_generate, _add_texture, _add_train, _add_evaluate, _add_reproduce, _add_sweep, _add_robustness,
                _add_leaderboard, _add_controls, _add_quality, _add_defence, _add_explore):
        add(sub)
    return parser


#: The options that name a file to read (an empty one is refused, not taken as the default).
_FILE_OPTIONS = ("path", "checkpoint", "init", "victim", "detector", "standard", "robust", "detector_standard",
                 "detector_robust", "vin", "ppo", "dqn", "maps")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)  # --help and argument errors end here, before torch is imported
    for name in _FILE_OPTIONS:
        if getattr(args, name, None) == "":  # not "the shipped one", which is what leaving the option out means
            parser.error(f"{'' if name in ('path', 'robust') else '--'}{name.replace('_', '-')} must not be empty; "
                         "leave the option out for the default")
    if getattr(args, "workers", None) is not None and getattr(args, "ray_address", None) in (None, "local"):
        refused = workers_over_cores(args.workers, getattr(args, "force_workers", False))
        if refused:
            parser.error(refused)
    if args.func == "cmd_explore":  # the victim's file is checked before the seconds of importing torch and SB3
        try:
            ModelRef.victim(args.victim, args.size).check()
        except (ValueError, OSError) as exc:
            print(f"gridnav: error: {exc}", file=sys.stderr)
            return 2
    from . import commands  # deferred: the commands import torch and SB3, seconds that --help should not wait
    try:
        return int(getattr(commands, args.func)(args) or 0)
    except (ValueError, TypeError, OSError) as exc:  # OSError: unreadable or unwritable files
        print(f"gridnav: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print("gridnav: error: out of memory; ask for fewer maps", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gridnav: interrupted; rerun with --resume to continue", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
