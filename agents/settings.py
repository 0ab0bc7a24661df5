"""The settings dataclasses of the agents' trainers, without torch or Stable-Baselines3.

:mod:`agents.training` (``VINTrainConfig``, the checks on top of :class:`VINTrainSettings`) and
:mod:`agents.baselines` (:class:`PPOConfig`, :class:`DQNConfig`) import and re-export them; the ``gridnav``
command line reads their fields and defaults from here, so that its ``--help`` loads neither library.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gridnav_env.checks import is_int, is_number
from gridnav_env.sizes import DEFAULT_GENERATOR_VERSION

#: The attacks adversarial training can draw its maps from.
ADVERSARIAL_ATTACKS = ("oracle", "learned", "greedy")

#: The networks trained by imitation of the Dijkstra expert (``gridnav train vin|gppn|fcn``): the VIN
#: (:mod:`agents.vin`), the Gated Path Planning Network (:mod:`agents.gppn`) and the reactive fully-convolutional
#: planner (:mod:`agents.fcn`).
IMITATION_NETWORKS = ("vin", "gppn", "fcn")

#: The learning rates of ``gridnav train gppn|fcn`` (RMSProp, one per equal stage of the epochs): the VIN's
#: 0.01 start makes their gates and ReLUs swing; 0.005 learned fastest of 0.001 / 0.005 in a 4-minute probe.
PLANNER_LR_STAGES = (0.005, 0.003, 0.002, 0.001)


@dataclass
class VINTrainSettings:
    """The fields of :class:`agents.training.VINTrainConfig`, one VIN training run (defaults: the paper's protocol).

    The config adds the checks (:meth:`~agents.training.VINTrainConfig.validate`, which needs torch for CUDA).
    """

    size: int = 28
    #: The network trained (:data:`IMITATION_NETWORKS`).
    network: str = "vin"
    #: A GPPN's hidden channels ``l_h`` or the FCN's channels; None: the shipped network's
    #: (:data:`agents.gppn.DEFAULT_GPPN`, :data:`agents.fcn.DEFAULT_FCN`). A VIN has the paper's 150 / 10.
    width: int | None = None
    #: A GPPN's update kernel ``f`` (odd); None: the shipped network's.
    kernel: int | None = None
    starts_per_map: int = 7
    epochs: int = 25
    maps_per_batch: int = 16
    #: Decay of an exponential moving average of the weights, updated after
    #: every step; validation and the saved model use the average. 0 turns it
    #: off. It smooths the epoch-to-epoch swings of a VIN's K tied iterations.
    ema_decay: float = 0.0
    #: An epoch whose validation success falls below this fraction of the best
    #: so far is undone: the best weights and optimizer state come back.
    rollback_fraction: float = 0.8
    #: Gradient-norm clip against the rare spike through K tied VI iterations
    #: (typical norms are 2-7; an unclipped spike diverged a run at lr 0.01).
    max_grad_norm: float = 10.0
    #: RMSProp learning rates, one per equal stage of the epochs (the VIN's; ``gridnav train gppn|fcn`` passes
    #: :data:`PLANNER_LR_STAGES`, which a library caller passes for those networks too).
    lr_stages: tuple[float, ...] = (0.01, 0.005, 0.002, 0.001)
    rmsprop_eps: float = 1e-6
    #: Planning iterations of a VIN or a GPPN; None: the paper's K for the size (VIN), the shipped GPPN's.
    k: int | None = None
    seed: int = 0
    #: The generator version of the training and validation maps (``gridnav.protocol.MapProtocol``): 1, fitted to
    #: the authors' texture (the default), or 0 (the maps every shipped network was trained on).
    generator_version: int = DEFAULT_GENERATOR_VERSION
    #: torch CPU threads. The thread count changes the order of floating-point sums, so 1 and 2
    #: threads give different weights; the shipped VINs were trained with 1, the default. A count
    #: above the cores present is lowered to ``os.cpu_count()`` with a warning.
    threads: int = 1
    device: str = "cpu"
    out: str = "vin.pt"
    log: str | None = None
    progress: bool = True
    resume: bool = False
    #: Also write the validated network of every epoch beside ``out``
    #: (:func:`~agents.training.epoch_checkpoint_path`), as SB3's ``CheckpointCallback`` keeps snapshots: a range
    #: of victims of rising quality from one run.
    keep_epochs: bool = False
    #: A VIN checkpoint whose weights start the run (fine-tuning) instead of a random initialisation.
    init: str | None = None
    #: Keep the last epoch's weights instead of the best validation epoch's. Adversarial training trades
    #: clean success for robustness, which the clean validation does not see.
    keep_last: bool = False
    #: Adversarial training (served by ``gridnav train vin --adversarial``, :mod:`attacks.defence`):
    #: before every ``adversarial_every``-th epoch, ``adversarial_maps`` training maps are attacked
    #: with ``adversarial_attack`` ("oracle": every candidate cell; "learned": the detector's top 5;
    #: "greedy": a set of ``adversarial_obstacles`` cells by greedy search over the paper's top 20) against
    #: the model as it is; up to ``adversarial_cells`` fooling cells per fooled map (greedy: its fooling
    #: set) become new training maps, labelled with the expert's trajectories on the attacked map.
    adversarial: bool = False
    adversarial_maps: int = 1_000
    adversarial_cells: int = 3
    adversarial_every: int = 1
    adversarial_attack: str = "oracle"
    adversarial_obstacles: int = 2


@dataclass
class BaselineRunSettings:
    """The fields every SB3 training run of the package has: :class:`PPOConfig` and :class:`DQNConfig` add their
    algorithm's own (and set other defaults where the algorithm wants them).

    Attributes:
        size: map side, 8, 16 or 28.
        total_timesteps: environment steps (all sub-envs together).
        n_envs: parallel sub-environments.
        learning_rate: the optimizer's step size.
        gamma: discount; also the shaping's ``shaping_gamma``, so the shaping
            leaves the optimal policies unchanged.
        max_grad_norm: gradient-norm clip.
        features_dim: output size of :class:`~agents.features.GridNavCNN`.
        net_arch: hidden layers of the heads after the features.
        shaping_scale: potential-based shaping ``scale * (d(s) - gamma * d(s'))``
            with ``d`` the Dijkstra distance to the goal; 0 switches it off.
        step_penalty: the env's cost of every move that does not reach the goal (the env's default 0.01).
            It sets the true action gaps, which the shaping leaves as they are (Ng et al.): about
            ``step_penalty + 0.008`` at 28x28 starts with ``gamma`` 0.99. DQN's greedy argmax needs them larger
            than its Q errors (docs/results/baselines.md); the goal is still reached by the shortest paths.
        seed: seeds the algorithm and, through ``10_000 * (seed + 1) + i``, the sub-envs.
        vec_env: ``"dummy"`` (fresh generator maps) or ``"native"`` (a pool, see :mod:`agents.baselines`).
        pool_size, pool_seed: the ``"native"`` pool, ``generate_maps(pool_size, size, pool_seed)``.
        eval_freq: environment steps between evaluations.
        save_freq: environment steps between checkpoints kept beside the model,
            ``<stem>_<steps>_steps.zip`` (SB3's ``CheckpointCallback`` naming); 0 keeps none.
        device: ``"cpu"`` or ``"cuda"``.
        threads: torch threads during the run (``None`` leaves torch's default). One is
            the fastest for these small networks on a busy 2-core machine: 1,390 env
            steps/s against 380 with two threads for PPO at 8x8, measured.
        out: the model's path (``None``: the registry's name, ``ppo_SIZExSIZE.zip``).
        verbose: SB3's verbosity (0, 1 or 2).
        progress_bar: SB3's progress bar over the timesteps (needs tqdm and rich).
    """

    size: int = 28
    total_timesteps: int = 800_000
    n_envs: int = 8
    learning_rate: float = 3e-4
    gamma: float = 0.99
    max_grad_norm: float = 0.5
    features_dim: int = 128
    net_arch: tuple[int, ...] = (64,)
    shaping_scale: float = 0.1
    step_penalty: float = 0.01
    seed: int = 0
    vec_env: str = "dummy"
    pool_size: int = 10_000
    pool_seed: int = 0
    eval_freq: int = 50_000
    save_freq: int = 0
    device: str = "cpu"
    threads: int | None = 1
    out: str | None = None
    verbose: int = 0
    progress_bar: bool = False


@dataclass
class PPOConfig(BaselineRunSettings):
    """Settings of ``gridnav train ppo`` (defaults sized for a ~15 min run at 28x28 on 2 CPU cores).

    Attributes:
        n_steps: steps per sub-env per rollout; an update sees ``n_envs * n_steps`` transitions.
        batch_size: minibatch size of the PPO epochs.
        n_epochs: passes over each rollout.
        gae_lambda: GAE's lambda.
        clip_range: PPO's ratio clip.
        ent_coef: entropy bonus.
        vf_coef: value-loss weight.
        The others: as :class:`BaselineRunSettings` (``learning_rate`` is Adam's).
    """

    n_steps: int = 128
    batch_size: int = 256
    n_epochs: int = 4
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5


@dataclass
class DQNConfig(BaselineRunSettings):
    """Settings of ``gridnav train dqn``; the defaults are the shipped 28x28 model's (with ``vec_env="native"``).

    ``step_penalty`` is 0.1, not the env's 0.01: with 0.01 the true action gaps at the 28x28 starts
    (0.018 between the best two moves) fall below the network's Q errors once the Q-values converge and
    the greedy policy loops; docs/results/baselines.md has the measurements.

    Attributes:
        buffer_size: transitions in the replay buffer (uint8 observations:
            about 4.7 KB each at 28x28, observation and next observation).
        learning_starts: transitions collected before the first update.
        batch_size: minibatch size of an update.
        train_freq: sub-env steps between updates (one step is ``n_envs`` transitions).
        gradient_steps: updates each time.
        target_update_interval: transitions between target-network copies.
        exploration_fraction: share of the run over which epsilon decays.
        exploration_initial_eps, exploration_final_eps: epsilon's range.
        n_steps: n-step returns (SB3's ``NStepReplayBuffer``); 1 is plain one-step Q-learning.
        learning_rate_final: ``None`` keeps ``learning_rate`` constant; a number decays it linearly
            to this value over the run. The schedule acts during this run only: the zip keeps the
            plain ``learning_rate`` (the safe loader never unpickles a schedule), and a loaded model
            trains further at that constant rate.
        diagnostics_freq: environment steps between Q-value diagnostics
            (:class:`~agents.baselines.DQNDiagnosticsCallback`: mean greedy Q at the held-out maps' starts against
            their true optimal value, TD error on a replay sample), written to ``<stem>.diag.csv``; 0 switches them off.
        The others: as :class:`BaselineRunSettings`.
    """

    total_timesteps: int = 600_000
    n_envs: int = 16
    max_grad_norm: float = 5.0
    step_penalty: float = 0.1
    buffer_size: int = 300_000
    learning_starts: int = 20_000
    batch_size: int = 256
    train_freq: int = 4
    gradient_steps: int = 1
    target_update_interval: int = 32_000
    exploration_fraction: float = 0.25
    exploration_initial_eps: float = 1.0
    exploration_final_eps: float = 0.05
    n_steps: int = 3
    learning_rate_final: float | None = 3e-5
    diagnostics_freq: int = 10_000


# -- upper bounds ------------------------------------------------------------------------------------------
#: The largest learning rate of any trainer (``learning_rate``, ``learning_rate_final``, ``lr_stages``, the
#: detectors' ``lr``): the shipped runs use 0.01 at most; above 1 the optimizers diverge at once.
MAX_LEARNING_RATE = 1.0

#: The most environment steps of a run, and of every interval counted in them (evaluation, checkpoints,
#: diagnostics, target updates, learning starts): 10**10 steps are years on these cores.
MAX_TIMESTEPS = 10**10

#: The upper bound of every size-like option of ``gridnav train ppo|dqn`` (:class:`PPOConfig`,
#: :class:`DQNConfig`), with what it sizes. Each allocates (or loops) in proportion: ``features_dim`` 10**8 asks
#: torch for a 480 GB layer. The shipped models are far inside them (features 128, layers of 64, batches of 256,
#: a 300,000-transition buffer).
BASELINE_MAXIMA: dict[str, tuple[int, str]] = {
    "total_timesteps": (MAX_TIMESTEPS, "environment steps"),
    "features_dim": (4_096, "output units of the CNN features"),
    "batch_size": (65_536, "transitions per minibatch"),
    "eval_freq": (MAX_TIMESTEPS, "environment steps"),
    "save_freq": (MAX_TIMESTEPS, "environment steps"),
    "pool_size": (1_000_000, "maps of the native pool; gridnav generate's most"),
    "threads": (1_024, "torch threads"),
    # PPO
    "n_epochs": (1_000, "passes over each rollout"),
    # DQN
    "buffer_size": (2_000_000, "replay transitions: about 9.4 GB at 28x28"),
    "learning_starts": (MAX_TIMESTEPS, "environment steps"),
    "train_freq": (1_000_000, "sub-env steps between updates"),
    "gradient_steps": (10_000, "updates each time"),
    "target_update_interval": (MAX_TIMESTEPS, "transitions"),
    "diagnostics_freq": (MAX_TIMESTEPS, "environment steps"),
}

#: PPO's ``n_steps`` (steps per sub-env per rollout) and DQN's (n-step returns) size different things.
MAX_PPO_N_STEPS = 16_384
MAX_DQN_N_STEPS = 100

#: The most transitions of one PPO rollout (``n_envs * n_steps``): SB3 keeps them as float32 observations, about
#: 9.4 KB each at 28x28, so 262,144 are 2.5 GB.
MAX_ROLLOUT = 262_144

#: The widest hidden layer of ``net_arch``, and the most layers.
MAX_LAYER_UNITS = 4_096
MAX_LAYERS = 16

#: The largest gradient-norm clip (a clip beyond is no clip, and near float's range overflows).
MAX_GRAD_NORM = 1e6

#: The upper bound of every size-like option of ``gridnav train vin|gppn|fcn`` (:class:`VINTrainSettings`).
VIN_MAXIMA: dict[str, tuple[int, str]] = {
    "starts_per_map": (1_000, "start states per map; a 28x28 map has fewer free cells"),
    "epochs": (10_000, "passes over the training maps"),
    "maps_per_batch": (1_024, "maps per minibatch, each a VI pass backpropagated through K iterations"),
    "threads": (1_024, "torch threads"),
    "k": (1_000, "planning iterations; the paper's K is at most 36"),
    "adversarial_maps": (1_000_000, "maps attacked before an epoch"),
    "adversarial_cells": (1_000, "fooling cells kept per map"),
    "adversarial_every": (10_000, "epochs"),
    "adversarial_obstacles": (100, "cells of a greedy attack"),
}

#: The most RMSProp stages of ``lr_stages``.
MAX_LR_STAGES = 1_000


def check_maxima(config: object, maxima: dict[str, tuple[int, str]]) -> None:
    """Refuse a field of ``config`` (an int, or None where the field allows it) above its bound in ``maxima``:
    ``ValueError("features_dim must be at most 4096 (output units of the CNN features), got 100000000")``.

    Fields ``config`` lacks are skipped; the other checks of a value (its type, its minimum) are the validate's.
    """
    for name, (maximum, what) in maxima.items():
        value = getattr(config, name, None)
        if is_int(value) and value > maximum:
            raise ValueError(f"{name} must be at most {maximum} ({what}), got {value!r}")


def check_learning_rate(name: str, value: object, *, allow_none: bool = False) -> None:
    """Refuse a learning rate that is not a finite number in (0, :data:`MAX_LEARNING_RATE`]."""
    if value is None and allow_none:
        return
    if not (is_number(value, numpy=True) and math.isfinite(value) and 0 < value <= MAX_LEARNING_RATE):
        raise ValueError(f"{name} must be a finite number in (0, {MAX_LEARNING_RATE:g}]"
                         f"{' or None' if allow_none else ''}, got {value!r}")


def check_baseline_bounds(config: "BaselineRunSettings") -> None:
    """The upper bounds of a :class:`PPOConfig` or :class:`DQNConfig` (:data:`BASELINE_MAXIMA`, ``n_steps``,
    the rollout, ``net_arch``, the learning rates and ``max_grad_norm``); ``ValueError`` names the field."""
    check_maxima(config, BASELINE_MAXIMA)
    ppo = isinstance(config, PPOConfig)
    n_steps = getattr(config, "n_steps", None)
    limit = MAX_PPO_N_STEPS if ppo else MAX_DQN_N_STEPS
    if is_int(n_steps) and n_steps > limit:
        raise ValueError(f"n_steps must be at most {limit} "
                         f"({'steps per sub-env per rollout' if ppo else 'n-step returns'}), got {n_steps!r}")
    if ppo and is_int(n_steps) and is_int(config.n_envs) and n_steps * config.n_envs > MAX_ROLLOUT:
        raise ValueError(f"n_steps * n_envs must be at most {MAX_ROLLOUT} (transitions of one rollout), got "
                         f"{n_steps} * {config.n_envs}")
    arch = config.net_arch
    if isinstance(arch, (tuple, list)):
        if len(arch) > MAX_LAYERS:
            raise ValueError(f"net_arch must have at most {MAX_LAYERS} layers, got {len(arch)}")
        for units in arch:
            if is_int(units) and units > MAX_LAYER_UNITS:
                raise ValueError(f"net_arch layers must be at most {MAX_LAYER_UNITS} units, got {units!r}")
    check_learning_rate("learning_rate", config.learning_rate)
    if hasattr(config, "learning_rate_final"):
        check_learning_rate("learning_rate_final", config.learning_rate_final, allow_none=True)
    grad = config.max_grad_norm
    if is_number(grad, numpy=True) and grad > MAX_GRAD_NORM:
        raise ValueError(f"max_grad_norm must be at most {MAX_GRAD_NORM:g}, got {grad!r}")


def check_vin_bounds(config: "VINTrainSettings") -> None:
    """The upper bounds of a :class:`VINTrainSettings` (:data:`VIN_MAXIMA`, ``lr_stages``, ``max_grad_norm``)."""
    check_maxima(config, VIN_MAXIMA)
    stages = config.lr_stages
    if isinstance(stages, (tuple, list)):
        if len(stages) > MAX_LR_STAGES:
            raise ValueError(f"lr_stages must have at most {MAX_LR_STAGES} stages, got {len(stages)}")
        for lr in stages:
            check_learning_rate("lr_stages", lr)
    grad = config.max_grad_norm
    if is_number(grad, numpy=True) and grad > MAX_GRAD_NORM:
        raise ValueError(f"max_grad_norm must be at most {MAX_GRAD_NORM:g}, got {grad!r}")


__all__ = [
    "ADVERSARIAL_ATTACKS", "BASELINE_MAXIMA", "BaselineRunSettings", "DQNConfig", "MAX_LEARNING_RATE", "MAX_ROLLOUT",
    "MAX_TIMESTEPS", "PPOConfig", "VINTrainSettings", "VIN_MAXIMA", "check_baseline_bounds", "check_learning_rate",
    "check_maxima", "check_vin_bounds",
]
