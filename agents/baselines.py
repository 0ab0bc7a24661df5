"""Stable-Baselines3 PPO and DQN baselines for GridNav: settings, training, evaluation, files.

The hyper-parameters of each algorithm are in one dataclass, :class:`PPOConfig` and
:class:`DQNConfig` (defined, without torch, in :mod:`agents.settings`); :func:`train_ppo` and
:func:`train_dqn` run them. Both algorithms use :class:`~agents.features.GridNavCNN`
(egocentric convolutions that work at 8x8, 16x16 and 28x28).

Maps:

* Training (``vec_env="dummy"``, the default): fresh maps from the authors'
  generator at every reset (``GridNavEnv(maps=None)``, SB3's ``make_vec_env``
  over ``DummyVecEnv``). Sub-env ``i`` is seeded with
  ``10_000 * (seed + 1) + i`` (:func:`train_env_seed`): a ``GridNavEnv``
  seeded with ``s`` draws exactly the maps of ``generate_maps(..., seed=s)``,
  so small seeds, which experiments use for their map sets, are never replayed.
  ``vec_env="native"`` uses :class:`~agents.vec_env.GridNavSB3VecEnv` instead:
  faster resets, maps drawn from the pool ``generate_maps(pool_size, size, pool_seed)``.
* Evaluation: the ``eval_maps`` the caller passes (``gridnav train`` passes
  held-out maps of the attack experiment, see :mod:`gridnav.protocol`).

Every run writes, beside the model ``out`` (an SB3 zip): ``<stem>.json`` (the
settings, timings, versions and the final and best evaluation),
``<stem>.curve.csv`` (deterministic held-out success every ``eval_freq`` env
steps), ``<stem>_best.zip`` (the model at its best evaluation), and TensorBoard
logs in ``<stem>_tb/`` when tensorboard is installed.

The zip format is :mod:`agents.sb3_files` (:func:`~agents.sb3_files.load_baseline_file` loads any SB3 PPO,
A2C or DQN zip of a GridNav model without unpickling it; :func:`~agents.sb3_files.save_model` writes one
atomically); its names are importable from here as well.
"""

from __future__ import annotations

import csv
import importlib.util
import io
import sys
import time
from dataclasses import asdict
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import HumanOutputFormat, Logger
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

import gridnav_env  # noqa: F401  (registers the GridNav ids for make_vec_env)
from gridnav_env.checks import check_int, check_number, is_int
from gridnav_env.datasets import MapDataset
from gridnav_env.generation import check_size
from gridnav_env.planners import PredictPlanner
from gridnav_env.planning import distances_to_goal_batch
from gridnav_env.rollouts import optimal_steps
from gridnav_env.storage import write_json_atomic, write_text_atomic

from .evaluation import observations_at
from .features import GridNavCNN
from .registry import checkpoint_name, model_path
from .sb3_files import (
    LOADABLE_ALGORITHMS,
    SERIALIZED_FIELDS,
    UnsafeModelError,
    load_baseline_file,
    save_model,
    sidecar_paths,
)
from .settings import DQNConfig, PPOConfig, check_baseline_bounds
from .threads import torch_threads  # noqa: F401  (one home: agents.threads; imported from here too)
from .vec_env import GridNavSB3VecEnv

#: The algorithms gridnav trains and ships models of (files of these and of A2C load: ``LOADABLE_ALGORITHMS``).
ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "dqn": DQN}


#: Fields of both configs that are the run's, not the algorithm's.
_RUN_FIELDS = (
    "size", "total_timesteps", "n_envs", "features_dim", "net_arch", "shaping_scale", "seed", "vec_env",
    "pool_size", "pool_seed", "eval_freq", "save_freq", "device", "threads", "out", "verbose", "progress_bar",
    "learning_rate_final", "diagnostics_freq", "step_penalty",
)


def _kind_of(config: PPOConfig | DQNConfig) -> str:
    if isinstance(config, PPOConfig):
        return "ppo"
    if isinstance(config, DQNConfig):
        return "dqn"
    raise TypeError(f"config must be a PPOConfig or a DQNConfig, got {type(config).__name__}")


#: The largest ``shaping_scale`` and ``step_penalty``: the goal's reward is 1, and shaping distances are at most a
#: few hundred cells, so anything larger only swamps the goal (and, near float32's range, overflows).
MAX_REWARD_SCALE = 1e3

#: The most sub-environments of one training run: each is an environment object (and, with ``--vec-env subproc``,
#: a process) and one row of every rollout; 1,024 is far past where more envs speed PPO or DQN up here, while
#: 100,000 spends minutes building environments before the first line of output.
MAX_N_ENVS = 1_024


def validate_config(config: PPOConfig | DQNConfig) -> None:
    """Check a config's values; ``ValueError`` names the field, the value and what is allowed."""
    _kind_of(config)
    check_size(config.size)
    positive = ["total_timesteps", "n_envs", "batch_size", "features_dim", "eval_freq", "pool_size"]
    positive += ["n_steps", "n_epochs"] if isinstance(config, PPOConfig) else [
        "buffer_size", "train_freq", "gradient_steps", "target_update_interval", "n_steps"]
    for name in positive:
        value = getattr(config, name)
        check_int(name, value, minimum=1)
    check_int("n_envs", config.n_envs, minimum=1, maximum=MAX_N_ENVS, note="sub-environments (MAX_N_ENVS)")
    check_baseline_bounds(config)  # the upper bounds of the sizes and learning rates (agents.settings)
    check_int("save_freq", config.save_freq, minimum=0, note="0 keeps no checkpoints")
    if isinstance(config, DQNConfig) and (isinstance(config.learning_starts, bool) or config.learning_starts < 0):
        raise ValueError(f"learning_starts must be a non-negative int, got {config.learning_starts!r}")
    check_int("seed", config.seed, minimum=0)
    check_int("pool_seed", config.pool_seed, minimum=0)
    if not 0.0 < config.gamma <= 1.0:
        raise ValueError(f"gamma must lie in (0, 1], got {config.gamma!r}")
    if not (np.isfinite(config.learning_rate) and config.learning_rate > 0):
        raise ValueError(f"learning_rate must be a positive number, got {config.learning_rate!r}")
    if isinstance(config, DQNConfig):
        final = config.learning_rate_final
        if final is not None and (isinstance(final, bool) or not np.isfinite(final) or final <= 0):
            raise ValueError(f"learning_rate_final must be a positive number or None, got {final!r}")
        check_int("diagnostics_freq", config.diagnostics_freq, minimum=0)
    for name in ("shaping_scale", "step_penalty"):  # a reward beyond this swamps the goal's and overflows float32
        check_number(name, getattr(config, name), minimum=0, maximum=MAX_REWARD_SCALE)
    check_number("max_grad_norm", config.max_grad_norm, above=0)
    if isinstance(config, PPOConfig):
        check_number("gae_lambda", config.gae_lambda, minimum=0, maximum=1)
        check_number("clip_range", config.clip_range, above=0)
        check_number("ent_coef", config.ent_coef, minimum=0)
        check_number("vf_coef", config.vf_coef, minimum=0)
        if config.n_steps * config.n_envs < 2:  # SB3 asserts this (GAE needs two steps of a rollout)
            raise ValueError(f"n_steps * n_envs must be at least 2, got {config.n_steps} * {config.n_envs}")
        check_int("batch_size", config.batch_size, minimum=2, note="SB3's PPO normalises advantages per minibatch")
    else:
        for name in ("exploration_initial_eps", "exploration_final_eps"):
            check_number(name, getattr(config, name), minimum=0, maximum=1)
        # SB3 divides by it (the share of training over which epsilon falls): 0 would be a division by zero
        check_number("exploration_fraction", config.exploration_fraction, above=0, maximum=1)
    if not config.net_arch or any(not is_int(u, numpy=False) or u < 1 for u in config.net_arch):
        raise ValueError(f"net_arch must be a non-empty sequence of positive ints, got {config.net_arch!r}")
    if config.vec_env not in ("dummy", "native"):
        raise ValueError(f"vec_env must be 'dummy' or 'native', got {config.vec_env!r}")
    if config.device not in ("cpu", "cuda"):
        raise ValueError(f"device must be 'cpu' or 'cuda', got {config.device!r}")
    if config.device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' was asked for but CUDA is not available; use device='cpu'")
    if config.threads is not None and (isinstance(config.threads, bool) or config.threads < 1):
        raise ValueError(f"threads must be a positive int or None, got {config.threads!r}")
    if isinstance(config, PPOConfig) and config.batch_size > config.n_envs * config.n_steps:
        raise ValueError(
            f"batch_size ({config.batch_size}) must not exceed n_envs * n_steps ({config.n_envs * config.n_steps})"
        )


def train_env_seed(seed: int) -> int:
    """The seed of sub-env 0 (sub-env ``i`` gets this plus ``i``); never the Table 1 stream's seed 0."""
    return 10_000 * (int(seed) + 1)


# -- acting ------------------------------------------------------------------
def evaluate_baseline(model: BaseAlgorithm, maps: MapDataset, deterministic: bool = True) -> dict[str, float]:
    """Success on ``maps`` with the environment's budgets (greedy, or sampled actions).

    The model plays every map at once through :class:`gridnav_env.planners.PredictPlanner`.

    Returns:
        ``success`` (fraction of maps whose goal is reached), ``extra_steps``
        (mean moves beyond the optimal path, over the solved maps; NaN if none)
        and ``maps``.
    """
    opt = optimal_steps(maps.obstacles, maps.starts, maps.goals)
    _, steps, reached = PredictPlanner(model, deterministic=deterministic).plan_arrays(maps)
    extra = float((steps - opt)[reached].mean()) if reached.any() else float("nan")
    return {"success": float(reached.mean()), "extra_steps": extra, "maps": int(len(maps))}


# -- training ------------------------------------------------------------------
CURVE_FIELDS = ("timesteps", "seconds", "success", "extra_steps")


class HeldOutEvalCallback(BaseCallback):
    """Evaluate deterministic success on fixed held-out maps every ``eval_freq`` env steps.

    Each evaluation is logged (``eval/held_out_success``,
    ``eval/extra_steps``), appended to ``curve`` and written to ``curve_path``
    (CSV, atomically); when ``best_path`` is given the model is saved there
    whenever the success improves. Evaluations also run at the start and the
    end of training.
    """

    def __init__(
        self,
        maps: MapDataset,
        eval_freq: int,
        curve_path: str | Path | None = None,
        best_path: str | Path | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        super().__init__()
        self.maps = maps
        self.eval_freq = int(eval_freq)
        self.curve_path = None if curve_path is None else Path(curve_path)
        self.best_path = None if best_path is None else Path(best_path)
        self.log = log
        self.curve: list[dict[str, float]] = []
        self.best: dict[str, float] | None = None
        self._last = -1
        self._started = 0.0

    def _on_training_start(self) -> None:
        self._started = time.perf_counter()
        self._evaluate()

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last >= self.eval_freq:
            self._evaluate()
        return True

    def _on_training_end(self) -> None:
        if self._last != self.num_timesteps:
            self._evaluate()

    def _evaluate(self) -> None:
        result = evaluate_baseline(self.model, self.maps)
        self._last = self.num_timesteps
        row = {"timesteps": int(self.num_timesteps), "seconds": time.perf_counter() - self._started,
               "success": result["success"], "extra_steps": result["extra_steps"]}
        self.curve.append(row)
        self.logger.record("eval/held_out_success", result["success"])
        self.logger.record("eval/extra_steps", result["extra_steps"])
        if self.curve_path is not None:
            write_text_atomic(self.curve_path, curve_csv(self.curve))
        if self.best is None or row["success"] > self.best["success"]:
            self.best = row
            if self.best_path is not None:
                save_model(self.model, self.best_path)
        if self.log is not None:
            self.log(f"{self.num_timesteps:>9} steps  {row['seconds']:7.0f} s  held-out success "
                     f"{100 * row['success']:.1f}%  extra steps {row['extra_steps']:.2f}")


def curve_csv(curve: list[dict[str, float]], fields: tuple[str, ...] = CURVE_FIELDS, fmt: str = ".4f") -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for row in curve:
        writer.writerow({k: (format(row[k], fmt) if isinstance(row[k], float) else row[k]) for k in fields})
    return buf.getvalue()


def start_observations(maps: MapDataset) -> np.ndarray:
    """uint8 ``(B, 3, H, W)`` observations of every map at its start (obstacles, goal, agent), as the env gives."""
    return observations_at(maps.obstacles, maps.goals, maps.starts)


def optimal_start_values(maps: MapDataset, gamma: float, shaping_scale: float, goal_reward: float = 1.0,
                         step_penalty: float = 0.01) -> np.ndarray:
    """The discounted return of the Dijkstra-optimal path (the expert's) from each map's start.

    The return is taken under the training reward.

    That is the optimal value wherever the cheapest path is also one with the fewest moves (nearly
    everywhere: a diagonal costs sqrt(2) but earns the same step penalty as a straight move).

    Along a shortest path of ``k`` moves the shaping telescopes to ``shaping_scale * d(start)``
    (``d(goal) = 0``), the first ``k - 1`` moves cost ``step_penalty`` each and the last earns
    ``goal_reward``: ``V* = shaping_scale * d0 - step_penalty * (1 - gamma^(k-1)) / (1 - gamma)
    + gamma^(k-1) * goal_reward`` (the true value a greedy Q at the start should approach).
    """
    dist = distances_to_goal_batch(np.asarray(maps.obstacles, dtype=bool), np.asarray(maps.goals))
    starts = np.asarray(maps.starts, dtype=np.int64)
    d0 = dist[np.arange(len(maps)), starts[:, 0], starts[:, 1]]
    k = optimal_steps(maps.obstacles, maps.starts, maps.goals).astype(float)
    g = gamma ** (k - 1)
    penalties = step_penalty * ((k - 1) if gamma == 1.0 else (1 - g) / (1 - gamma))
    return shaping_scale * d0 - penalties + g * goal_reward


DIAGNOSTIC_FIELDS = ("timesteps", "exploration_rate", "learning_rate", "q_start", "v_star_start", "q_overestimate",
                     "q_max_replay", "td_error", "td_error_max")


class DQNDiagnosticsCallback(BaseCallback):
    """Measure a DQN's Q-values every ``freq`` env steps: do they grow past the true values, does the TD error?

    Each row: ``q_start`` (mean greedy ``max_a Q(s0, a)`` at the start of the held-out ``maps``),
    ``v_star_start`` (their true optimal discounted return, :func:`optimal_start_values`),
    ``q_overestimate`` (the difference), ``q_max_replay`` (mean ``max_a Q`` on ``sample`` replayed
    states), ``td_error`` and ``td_error_max`` (mean and largest ``|target - Q(s, a)|`` on that sample,
    with the algorithm's own target: target network, n-step discount, terminal masks). Rows are kept in
    ``rows`` and written (CSV) to ``path``.
    """

    def __init__(self, maps: MapDataset, freq: int, gamma: float, shaping_scale: float,
                 path: str | Path | None = None, sample: int = 1024, step_penalty: float = 0.01) -> None:
        super().__init__()
        self.freq = int(freq)
        self.path = None if path is None else Path(path)
        self.sample = int(sample)
        self.obs = start_observations(maps)
        self.v_star = float(np.mean(optimal_start_values(maps, gamma, shaping_scale, step_penalty=step_penalty)))
        self.rows: list[dict[str, float]] = []
        self._last = 0

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last >= self.freq:
            self._last = self.num_timesteps
            self.measure()
        return True

    def measure(self) -> dict[str, float]:
        model = self.model
        with torch.no_grad():
            q_start = model.q_net(torch.as_tensor(self.obs, device=model.device)).max(dim=1).values.mean().item()
            row = {"timesteps": int(self.num_timesteps), "exploration_rate": float(model.exploration_rate),
                   "learning_rate": float(model.lr_schedule(model._current_progress_remaining)),
                   "q_start": q_start, "v_star_start": self.v_star, "q_overestimate": q_start - self.v_star,
                   "q_max_replay": float("nan"), "td_error": float("nan"), "td_error_max": float("nan")}
            buffer = model.replay_buffer
            if buffer is not None and buffer.size() > 0:
                data = buffer.sample(self.sample)
                discounts = data.discounts if data.discounts is not None else model.gamma
                next_q = model.q_net_target(data.next_observations).max(dim=1).values.reshape(-1, 1)
                target = data.rewards + (1 - data.dones) * discounts * next_q
                q_all = model.q_net(data.observations)
                td = (torch.gather(q_all, 1, data.actions.long()) - target).abs()
                row.update(q_max_replay=q_all.max(dim=1).values.mean().item(), td_error=td.mean().item(),
                           td_error_max=td.max().item())
        self.rows.append(row)
        for key in ("q_start", "q_overestimate", "td_error"):
            self.logger.record(f"diag/{key}", row[key])
        if self.path is not None:
            write_text_atomic(self.path, curve_csv(self.rows, DIAGNOSTIC_FIELDS, ".5g"))
        return row


class CheckpointEveryCallback(BaseCallback):
    """Keep the model every ``save_freq`` env steps as ``<stem>_<steps>_steps.zip``, atomically.

    The names are those of SB3's ``CheckpointCallback``; unlike it, the
    interval counts environment steps (all sub-envs together, as ``eval_freq``
    does) and every file appears complete or not at all. The files load with
    :func:`load_baseline_file` like the final model.
    """

    def __init__(self, save_freq: int, stem: str | Path) -> None:
        super().__init__()
        check_int("save_freq", save_freq, minimum=1)
        self.save_freq = int(save_freq)
        self.stem = Path(stem)
        self.saved: list[Path] = []
        self._last = 0

    def checkpoint_path(self, timesteps: int) -> Path:
        """The file of the checkpoint taken after ``timesteps`` env steps."""
        return self.stem.with_name(f"{self.stem.name}_{int(timesteps)}_steps.zip")

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last >= self.save_freq:
            self._last = self.num_timesteps
            path = self.checkpoint_path(self.num_timesteps)
            save_model(self.model, path)
            self.saved.append(path)
        return True


def make_training_env(config: PPOConfig | DQNConfig) -> VecEnv:
    """The SB3 vector env of a config (see the module docstring for the maps), wrapped in a monitor."""
    env_id = f"GridNav-{config.size}x{config.size}-v0"
    env_kwargs = {"shaping_scale": float(config.shaping_scale), "shaping_gamma": float(config.gamma),
                  "step_penalty": float(config.step_penalty)}
    seed = train_env_seed(config.seed)
    if config.vec_env == "native":
        venv = GridNavSB3VecEnv.make(
            env_id, num_envs=config.n_envs, pool_size=config.pool_size, pool_seed=config.pool_seed, **env_kwargs
        )
        venv.seed(seed)
        return VecMonitor(venv, info_keywords=("is_success",))
    return make_vec_env(env_id, n_envs=config.n_envs, seed=seed, env_kwargs=env_kwargs)


def _algorithm_kwargs(config: PPOConfig | DQNConfig) -> dict[str, Any]:
    own = {k: v for k, v in asdict(config).items() if k not in _RUN_FIELDS}
    return own


def build_model(config: PPOConfig | DQNConfig, env, tensorboard_log: str | None = None) -> BaseAlgorithm:
    """An untrained SB3 model of ``config`` on ``env``, with :class:`GridNavCNN` features."""
    kind = _kind_of(config)
    policy_kwargs = {
        "features_extractor_class": GridNavCNN,
        "features_extractor_kwargs": {"features_dim": config.features_dim},
        "net_arch": list(config.net_arch),
    }
    model = ALGORITHMS[kind](
        "MlpPolicy", env, policy_kwargs=policy_kwargs, seed=config.seed, device=config.device,
        tensorboard_log=tensorboard_log, verbose=config.verbose, **_algorithm_kwargs(config),
    )
    if kind == "dqn" and config.learning_rate_final is not None:
        # Set on the model, not passed as learning_rate: the zip keeps a plain learning_rate (see DQNConfig).
        model.lr_schedule = LinearSchedule(float(config.learning_rate), float(config.learning_rate_final), 1.0)
    return model


def _versions() -> dict[str, str]:
    try:
        gridnav = version("gridnav")
    except PackageNotFoundError:
        gridnav = "unknown"
    return {"gridnav": gridnav, "stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__}


def _train(config: PPOConfig | DQNConfig, eval_maps: MapDataset, log: Callable[[str], None] | None) -> BaseAlgorithm:
    validate_config(config)
    if not isinstance(eval_maps, MapDataset) or len(eval_maps) == 0:
        raise TypeError(f"eval_maps must be a non-empty MapDataset, got {type(eval_maps).__name__}")
    if eval_maps.size != config.size:
        raise ValueError(f"eval_maps are {eval_maps.size}x{eval_maps.size} but config.size is {config.size}")
    kind = _kind_of(config)
    out = Path(config.out or checkpoint_name(kind, config.size))
    if out.suffix != ".zip":
        raise ValueError(f"out must end in .zip, got {str(out)!r}")
    paths = sidecar_paths(out)
    with torch_threads(config.threads):
        return _train_model(config, kind, out, paths, eval_maps, log)


def _train_model(config, kind: str, out: Path, paths: dict[str, Path], eval_maps: MapDataset, log) -> BaseAlgorithm:
    tensorboard_log = str(paths["tensorboard"]) if importlib.util.find_spec("tensorboard") else None
    env = make_training_env(config)
    model = build_model(config, env, tensorboard_log=tensorboard_log)
    if tensorboard_log is None:
        # SB3's default logger makes an empty /tmp/SB3-<date> directory for every run: this one writes nowhere
        # but the console (with verbose).
        model.set_logger(Logger(None, [HumanOutputFormat(sys.stdout)] if config.verbose else []))
    callback = HeldOutEvalCallback(eval_maps, config.eval_freq, paths["curve"], paths["best"], log=log)
    diagnostics = None
    if kind == "dqn" and config.diagnostics_freq > 0:
        diagnostics = DQNDiagnosticsCallback(eval_maps, config.diagnostics_freq, config.gamma, config.shaping_scale,
                                             paths["diagnostics"], step_penalty=config.step_penalty)
    if log is not None:
        log(f"training {kind.upper()} on GridNav-{config.size}x{config.size} for {config.total_timesteps} steps "
            f"({config.n_envs} envs, {sum(p.numel() for p in model.policy.parameters())} parameters); "
            f"evaluating on {len(eval_maps)} held-out maps every {config.eval_freq} steps"
            + ("" if tensorboard_log else " (tensorboard not installed: no TensorBoard logs)"))
    started = time.perf_counter()
    checkpoints = CheckpointEveryCallback(config.save_freq, out.with_suffix("")) if config.save_freq else None
    callbacks = CallbackList([c for c in (callback, diagnostics, checkpoints) if c is not None])
    model.learn(total_timesteps=config.total_timesteps, callback=callbacks, tb_log_name=kind,
                progress_bar=config.progress_bar)
    seconds = time.perf_counter() - started
    env.close()
    metadata = {
        "kind": kind,
        "size": config.size,
        "config": {**asdict(config), "out": str(out), "net_arch": list(config.net_arch)},
        "timesteps": int(model.num_timesteps),
        "train_seconds": seconds,
        "steps_per_second": model.num_timesteps / seconds if seconds > 0 else None,
        "final_eval": callback.curve[-1] if callback.curve else None,
        "curve": callback.curve,
        "best_eval": callback.best,
        "diagnostics": None if diagnostics is None else diagnostics.rows,
        "checkpoints": [] if checkpoints is None else [p.name for p in checkpoints.saved],
        "eval_maps": {"count": len(eval_maps), **eval_maps.metadata},
        "training_maps": (
            f"fresh generator maps, sub-env i seeded {train_env_seed(config.seed)} + i"
            if config.vec_env == "dummy" else
            f"pool generate_maps({config.pool_size}, {config.size}, {config.pool_seed})"
        ),
        "versions": _versions(),
    }
    # Kept in the zip too (SB3 saves the model's attributes), so a copied model carries its own record.
    model.gridnav_metadata = metadata
    save_model(model, out)
    write_json_atomic(paths["metadata"], metadata)
    if log is not None:
        log(f"wrote {out} ({seconds:.0f} s, {metadata['steps_per_second']:.0f} env steps/s), "
            f"{paths['metadata'].name}, {paths['curve'].name}, {paths['best'].name}")
    return model


def train_ppo(config: PPOConfig, eval_maps: MapDataset, log: Callable[[str], None] | None = print) -> PPO:
    """Train PPO with ``config``, evaluated on ``eval_maps``; returns the model, also saved to ``config.out``."""
    if not isinstance(config, PPOConfig):
        raise TypeError(f"config must be a PPOConfig, got {type(config).__name__}")
    return _train(config, eval_maps, log)


def train_dqn(config: DQNConfig, eval_maps: MapDataset, log: Callable[[str], None] | None = print) -> DQN:
    """Train DQN with ``config``, evaluated on ``eval_maps``; returns the model, also saved to ``config.out``."""
    if not isinstance(config, DQNConfig):
        raise TypeError(f"config must be a DQNConfig, got {type(config).__name__}")
    return _train(config, eval_maps, log)


# -- files ---------------------------------------------------------------------
# The SB3 zip format (load without unpickling, save atomically) is agents.sb3_files; its names are importable
# from here too. What follows is about the models the package ships.
def _check_kind(kind: str, kinds: Iterable[str] = ALGORITHMS) -> None:
    if kind not in kinds:
        raise ValueError(f"kind must be one of {sorted(kinds)}, got {kind!r}")


def shipped_path(kind: str, size: int = 28) -> Path:
    """Where the package ships its ``kind`` model for ``size`` (which may be missing: none is shipped for A2C)."""
    _check_kind(kind, LOADABLE_ALGORITHMS)
    return model_path(kind, size)


def load_baseline(kind: str, size: int = 28, device: str = "cpu") -> BaseAlgorithm:
    """The ``kind`` (``"ppo"`` or ``"dqn"``) model shipped for ``size`` (:func:`shipped_path`, the registry's file).

    Raises:
        FileNotFoundError: no such model is shipped; the message says how to make one.
    """
    _check_kind(kind)
    size = check_size(size)
    path = shipped_path(kind, size)
    if not path.is_file():
        raise FileNotFoundError(
            f"no shipped {kind.upper()} model for {size}x{size}: {path} is missing; train one with "
            f"`gridnav train {kind} --size {size} --out {path}` or pass a model file explicitly"
        )
    return load_baseline_file(kind, path, size=size, device=device)


__all__ = [
    "ALGORITHMS", "CheckpointEveryCallback", "DQNConfig", "DQNDiagnosticsCallback", "HeldOutEvalCallback", "PPOConfig",
    "build_model", "evaluate_baseline", "optimal_start_values", "start_observations",
    "LOADABLE_ALGORITHMS", "SERIALIZED_FIELDS", "UnsafeModelError", "load_baseline", "load_baseline_file",
    "make_training_env", "save_model", "shipped_path", "sidecar_paths", "torch_threads", "train_dqn", "train_env_seed",
    "train_ppo", "validate_config",
]
