"""``gridnav train`` and ``gridnav evaluate``: the libraries' trainers and evaluators on the protocol's maps.

* The VIN trains on the first maps of the experiment's training half and is
  validated on the protocol's own validation maps (:class:`~gridnav.studies.protocol.MapProtocol`).
* PPO and DQN train on fresh generator maps (or a pool inside the training
  half) and are evaluated on the first maps of the held-out half, which
  ``gridnav reproduce`` and ``gridnav robustness`` test on.
* Any agent, a VIN, PPO or DQN, is evaluated on the authors' test set and on held-out maps, or on a map
  file, with the same numbers (:func:`agents.evaluation.evaluate_agent`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from stable_baselines3.common.base_class import BaseAlgorithm
from tqdm.auto import tqdm

from agents.baselines import DQNConfig, PPOConfig, sidecar_paths, train_dqn, train_ppo, validate_config
from agents.evaluation import evaluate_agent
from agents.learned import LearnedPolicy
from agents.models import ModelRef, load_model
from agents.policy import VINPolicy
from agents.registry import checkpoint_name
from agents.training import VINTrainConfig, vin_output_paths
from agents.training import train_vin as train_vin_on
from attacks.defence import AdversarialAugment
from attacks.detector import HEADS, VulnerabilityDetector
from attacks.detector_training import DetectorTrainConfig
from attacks.detector_training import train_detector as train_detector_on
from attacks.wrapper import resolve_victim
from gridnav_env.datasets import MapDataset, load_vin_mat, vin_author_test_set
from gridnav_env.planners import Planner, SupportsPredict
from gridnav_env.storage import check_output_dir, check_output_file, output_lock

from ..cli.settings import DEFAULT_EVAL_MAPS, DEFAULT_EVALUATE_MAPS, EVALUATED_AGENTS
from .figures import draw_learning_curve
from .protocol import MapProtocol


def train_vin(config: VINTrainConfig, train_maps: int | None = None, figures: bool = True) -> LearnedPolicy:
    """Train a VIN (or ``config.network``: a GPPN, the FCN) on the first ``train_maps`` maps (default: all) of the
    training half of ``config.size``'s protocol.

    The settings and every output path (the checkpoint, its ``.state`` and its log) are checked before
    the maps are drawn; the checkpoint is locked for the run. With ``config.adversarial`` the run adds,
    before every ``config.adversarial_every``-th epoch, maps that fool the network as it is
    (:class:`attacks.defence.AdversarialAugment`, drawn from the same training maps). ``figures``: draw the
    learning curve ``NAME.curve.png``.
    """
    config.validate()
    for name, path in vin_output_paths(config).items():  # the checkpoint: a .pt, replacing only a torch file
        check_output_file(path, "--out", **({"suffixes": (".pt",), "kind": "torch"} if name == "checkpoint" else {}))
    protocol = MapProtocol(size=config.size, version=config.generator_version)
    curve = curve_png(config.out)
    check_output_file(curve, "--out")
    with output_lock(config.out, is_dir=False):
        maps = protocol.train_maps(train_maps, progress=config.progress)
        augment = None
        if config.adversarial:
            augment = AdversarialAugment(maps, sample=config.adversarial_maps, cells_per_map=config.adversarial_cells,
                                         every=config.adversarial_every, attack=config.adversarial_attack,
                                         obstacles=config.adversarial_obstacles, seed=config.seed)
        policy = train_vin_on(config, maps, protocol.vin_validation_maps(), augment)
        if augment is not None:
            policy.metadata["training"]["adversarial_rounds"] = augment.rounds
            policy.save(config.out)
        history = policy.metadata["history"]
        if figures:
            draw_learning_curve([r["epoch"] for r in history], [r["val_success"] for r in history], curve,
                                xlabel="epoch", title=f"{type(policy).LABEL} {config.size}x{config.size}: success on "
                                f"{policy.metadata['validation']['maps']:,} validation maps")
        return policy


def train_detector(config: DetectorTrainConfig, victim: str | None = None,
                   figures: bool = True) -> VulnerabilityDetector:
    """Train a vulnerability detector against a VIN (``victim``: a checkpoint file; default the shipped one).

    Its maps are never any of the protocol's maps (the VIN's training maps, the held-out maps the
    experiments test on) nor the VIN's validation maps: a fresh map equal to one of them (by
    :func:`gridnav_env.datasets.map_ids`; small maps recur by chance) is dropped before training. ``figures``:
    draw the learning curve ``NAME.curve.png``.
    """
    config.validate()
    check_output_file(config.out, "--out", suffixes=(".pt",), kind="torch")
    check_output_dir(config.labels, "--labels")
    policy = load_model(ModelRef("vin", config.size, path=victim))
    protocol = MapProtocol(size=config.size)
    excluded = [protocol.train_maps(), protocol.held_out_maps(), protocol.vin_validation_maps()]
    with output_lock(config.out, is_dir=False):
        detector = train_detector_on(config, policy, excluded, log=print if config.progress else None)
        history = detector.metadata["history"]
        if figures:
            draw_learning_curve([r["epoch"] for r in history], [r["val_recall"] for r in history],
                                curve_png(config.out), xlabel="epoch", title=f"detector {config.size}x{config.size}: "
                                "validation recall (oracle-fooled maps found within 5 queries)")
        return detector


def curve_png(out: str | Path) -> Path:
    """Where a training run draws its learning curve: beside the model, ``NAME.curve.png``."""
    out = Path(out)
    return out.with_name(out.with_suffix("").name + ".curve.png")


def check_pool(config: PPOConfig | DQNConfig, protocol: MapProtocol) -> None:
    """The native vector env's pool must not reach the held-out maps the baselines are evaluated and attacked on."""
    if config.vec_env == "native" and config.pool_seed == protocol.seed and config.pool_size > protocol.train:
        raise ValueError(
            f"pool_size must be at most {protocol.train} with pool_seed {protocol.seed}, so that the pool stays "
            f"in the experiment's training half, got {config.pool_size}"
        )


def train_baseline(
    config: PPOConfig | DQNConfig, eval_maps: int = DEFAULT_EVAL_MAPS, log: Callable[[str], None] | None = print,
    figures: bool = True,
) -> BaseAlgorithm:
    """Train PPO or DQN (by the config's type), evaluated on the first ``eval_maps`` held-out maps (``figures``:
    draw the learning curve ``NAME.curve.png``)."""
    validate_config(config)
    protocol = MapProtocol(size=config.size)
    check_pool(config, protocol)
    kind = "ppo" if isinstance(config, PPOConfig) else "dqn"
    out = config.out or checkpoint_name(kind, config.size)
    paths = {**sidecar_paths(out), "curve_png": curve_png(out)}
    for name, path in paths.items():
        if name == "tensorboard":
            check_output_dir(path, "--out")
        else:  # the model: a .zip, replacing only an SB3 zip (as train ppo always demanded)
            model = {"suffixes": (".zip",), "kind": "SB3 model"} if name == "model" else {}
            check_output_file(path, "--out", **model)
    with output_lock(out, is_dir=False):
        maps = protocol.held_out_maps(eval_maps)
        model = (train_ppo if isinstance(config, PPOConfig) else train_dqn)(config, maps, log=log)
        curve = model.gridnav_metadata["curve"]
        if figures:
            draw_learning_curve([r["timesteps"] for r in curve], [r["success"] for r in curve], paths["curve_png"],
                                xlabel="environment steps", title=f"{kind.upper()} {config.size}x{config.size}: "
                                f"greedy success on {len(maps):,} held-out maps")
        return model


def evaluation_sets(
    size: int, maps_path: str | None = None, held_out: int = DEFAULT_EVALUATE_MAPS
) -> dict[str, MapDataset]:
    """The map sets of ``gridnav evaluate``.

    A file (``.mat`` or ``.npz``) of ``size x size`` maps, or the authors' test set and held-out maps.
    """
    if maps_path:
        path = Path(maps_path)
        maps = load_vin_mat(path) if path.suffix == ".mat" else MapDataset.load(path)
        if maps.size != size:
            raise ValueError(f"--maps {str(path)!r} holds {maps.size}x{maps.size} maps, not --size {size}")
        return {path.name: maps}
    return {
        f"authors' {size}x{size} test set": vin_author_test_set(size),
        f"generated held-out maps ({held_out})": MapProtocol(size=size).held_out_maps(held_out),
    }


def evaluated_agent(kind: str, size: int, path: str | None = None) -> Planner:
    """The agent of ``gridnav evaluate KIND [PATH]``: the ``kind`` model in ``path``, or the one shipped for ``size``.

    Loaded as :func:`attacks.wrapper.resolve_victim` loads the victims ``"ppo"`` or ``"ppo:PATH"``: a
    :class:`~agents.policy.VINPolicy` (``kind`` "vin", a checkpoint ``.pt``), or an SB3 zip read without
    unpickling, as a :class:`~gridnav_env.planners.PredictPlanner`. A missing file, a file of another kind and
    a model for another map size are errors that say so.
    """
    if kind not in EVALUATED_AGENTS:
        raise ValueError(f"kind must be one of {list(EVALUATED_AGENTS)}, got {kind!r}")
    return resolve_victim(f"{kind}:{path}" if path else kind, size)


def evaluate_agent_sets(
    agent: VINPolicy | SupportsPredict, sets: dict[str, MapDataset], progress: bool = False
) -> dict[str, dict[str, float]]:
    """:func:`agents.evaluation.evaluate_agent` on each named set."""
    return {name: evaluate_agent(agent, sets[name])
            for name in tqdm(sets, desc="evaluating", unit="set", disable=not progress)}


#: The name of :func:`evaluate_agent_sets` from when ``gridnav evaluate`` evaluated VINs only.
evaluate_vin_sets = evaluate_agent_sets


def format_evaluation(rows: dict[str, dict[str, float]]) -> str:
    """The markdown table of ``gridnav evaluate``, the same for every agent (steps: moves of the successful runs)."""
    lines = [
        "| maps | n | success | mean steps | extra steps | trajectory difference | accuracy | optimal-action rate |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in rows.items():
        lines.append(
            f"| {name} | {r['maps']} | {100 * r['success']:.2f}% | {r['mean_steps']:.2f} | {r['extra_steps']:.2f} | "
            f"{r['trajectory_difference']:.3f} | {100 * r['accuracy']:.2f}% | {100 * r['optimal_action_rate']:.2f}% |"
        )
    return "\n".join(lines)


def format_detector_recall(result: dict) -> str:
    """The markdown table of ``gridnav evaluate detector``: recall (of the oracle) per criterion and query budget."""
    heads = [h for h in HEADS if h in result]
    budgets = list(result[heads[0]]["queries"]) if heads else []
    lines = [f"{result['maps']} maps, {result['seen']} of them the detector's own (left out), {result['solved']} "
             "others solved clean; oracle-fooled: "
             + ", ".join(f"{result[h]['fooled']} ({h})" for h in heads), "",
             "| queries | " + " | ".join(f"of oracle ({h}) | 95% interval" for h in heads) + " |",
             "| --- |" + " --- | --- |" * len(heads)]
    for k in budgets:
        cells = []
        for h in heads:
            row = result[h]["queries"][k]
            lo, hi = row["interval"]
            if row["recall"] is None:
                cells.append("no fooled map | -")
            else:
                cells.append(f"{100 * row['recall']:.1f}% ({row['found']}) | {100 * lo:.1f}-{100 * hi:.1f}%")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


__all__ = [
    "DEFAULT_EVALUATE_MAPS", "DEFAULT_EVAL_MAPS", "EVALUATED_AGENTS", "check_pool", "evaluate_agent_sets",
    "evaluate_vin_sets", "evaluated_agent", "evaluation_sets", "format_detector_recall", "format_evaluation",
    "train_baseline", "train_vin",
]
