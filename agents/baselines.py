"""Stable-Baselines3 PPO and DQN baselines for GridNav: settings, training, evaluation, files.

The hyper-parameters of each algorithm are in one dataclass at the top
(:class:`PPOConfig`, :class:`DQNConfig`); :func:`train_ppo` and
:func:`train_dqn` run them. Both algorithms use :class:`~agents.features.GridNavCNN`
(egocentric convolutions that work at 8x8, 16x16 and 28x28).

Maps:

* Training (``vec_env="dummy"``, the default): fresh maps from the authors'
  generator at every reset (``GridNavEnv(maps=None)``, SB3's ``make_vec_env``
  over ``DummyVecEnv``). Sub-env ``i`` is seeded with
  ``10_000 * (seed + 1) + i``: a ``GridNavEnv`` seeded with ``s`` draws exactly
  the maps of ``generate_maps(..., seed=s)``, so seed 0 would replay the Table 1
  map stream and, after 10,000 episodes, its held-out half.
  ``vec_env="native"`` uses :class:`~agents.vec_env.GridNavSB3VecEnv` instead:
  faster resets, maps drawn from a pool of ``pool_size`` (at most 10,000) maps,
  the first maps of that stream, i.e. of the VIN's training half.
* Evaluation: the first ``eval_maps`` maps of the Table 1 experiment's held-out
  half, ``generate_maps(20000, size, 0)[10000:]`` (:func:`held_out_maps`), the
  maps ``gridnav robustness`` and ``gridnav reproduce`` test on. Disjoint from
  the training maps in both modes.

Every run writes, beside the model ``out`` (an SB3 zip): ``<stem>.json`` (the
settings, timings, versions and the final and best evaluation),
``<stem>.curve.csv`` (deterministic held-out success every ``eval_freq`` env
steps), ``<stem>_best.zip`` (the model at its best evaluation), and TensorBoard
logs in ``<stem>_tb/`` when tensorboard is installed.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import importlib.util
import io
import json
import time
from dataclasses import asdict, dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np
import torch
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from gridnav_env.arguments import positive_int
from gridnav_env.datasets import MapDataset
from gridnav_env.env import GridNavEnv
from gridnav_env.generation import generate_maps
from gridnav_env.grid import GridMap
from gridnav_env.rollouts import Rollout, default_budgets, optimal_steps, to_rollouts
from gridnav_env.storage import atomic_path, write_json_atomic, write_text_atomic

from .features import GridNavCNN
from .policy import as_dataset

#: The Table 1 experiment's maps: ``generate_maps(20000, size, HELD_OUT_SEED)``, the
#: first ``HELD_OUT_START`` of which train the VIN; the rest are held out.
HELD_OUT_SEED = 0
HELD_OUT_START = 10_000
HELD_OUT_COUNT = 10_000

ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "dqn": DQN}


@dataclass
class PPOConfig:
    """Settings of ``gridnav train ppo`` (defaults sized for a ~15 min run at 28x28 on 2 CPU cores).

    Attributes:
        size: map side, 8, 16 or 28.
        total_timesteps: environment steps (all sub-envs together).
        n_envs: parallel sub-environments.
        n_steps: steps per sub-env per rollout; an update sees ``n_envs * n_steps`` transitions.
        batch_size: minibatch size of the PPO epochs.
        n_epochs: passes over each rollout.
        learning_rate: Adam step size.
        gamma: discount; also the shaping's ``shaping_gamma``, so the shaping
            leaves the optimal policies unchanged.
        gae_lambda: GAE's lambda.
        clip_range: PPO's ratio clip.
        ent_coef: entropy bonus.
        vf_coef: value-loss weight.
        max_grad_norm: gradient-norm clip.
        features_dim: output size of :class:`GridNavCNN`.
        net_arch: hidden layers of the policy and value heads after the features.
        shaping_scale: potential-based shaping ``scale * (d(s) - gamma * d(s'))``
            with ``d`` the Dijkstra distance to the goal; 0 switches it off.
        seed: seeds the algorithm and, through ``10_000 * (seed + 1) + i``, the sub-envs.
        vec_env: ``"dummy"`` (fresh generator maps) or ``"native"`` (a pool, see the module docstring).
        pool_size: maps in the ``"native"`` pool, at most 10,000.
        eval_maps: held-out maps of the periodic evaluation.
        eval_freq: environment steps between evaluations.
        device: ``"cpu"`` or ``"cuda"``.
        threads: torch threads during the run (``None`` leaves torch's default). One is
            the fastest for these small networks on a busy 2-core machine: 1,390 env
            steps/s against 380 with two threads for PPO at 8x8, measured.
        out: the model's path (``None``: ``ppo_SIZExSIZE.zip``).
        verbose: SB3's verbosity (0, 1 or 2).
    """

    size: int = 28
    total_timesteps: int = 800_000
    n_envs: int = 8
    n_steps: int = 128
    batch_size: int = 256
    n_epochs: int = 4
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    features_dim: int = 128
    net_arch: tuple[int, ...] = (64,)
    shaping_scale: float = 0.1
    seed: int = 0
    vec_env: str = "dummy"
    pool_size: int = 10_000
    eval_maps: int = 200
    eval_freq: int = 50_000
    device: str = "cpu"
    threads: int | None = 1
    out: str | None = None
    verbose: int = 0


@dataclass
class DQNConfig:
    """Settings of ``gridnav train dqn`` (defaults sized for a ~15 min run at 28x28 on 2 CPU cores).

    Attributes:
        size, total_timesteps, n_envs, learning_rate, gamma, max_grad_norm,
        features_dim, net_arch, shaping_scale, seed, vec_env, pool_size,
        eval_maps, eval_freq, device, threads, out, verbose: as :class:`PPOConfig`.
        buffer_size: transitions in the replay buffer (uint8 observations:
            about 4.7 KB each at 28x28, observation and next observation).
        learning_starts: transitions collected before the first update.
        batch_size: minibatch size of an update.
        train_freq: sub-env steps between updates (one step is ``n_envs`` transitions).
        gradient_steps: updates each time.
        target_update_interval: transitions between target-network copies.
        exploration_fraction: share of the run over which epsilon decays.
        exploration_initial_eps, exploration_final_eps: epsilon's range.
    """

    size: int = 28
    total_timesteps: int = 300_000
    n_envs: int = 4
    buffer_size: int = 50_000
    learning_starts: int = 5_000
    batch_size: int = 64
    train_freq: int = 2
    gradient_steps: int = 1
    target_update_interval: int = 2_000
    exploration_fraction: float = 0.3
    exploration_initial_eps: float = 1.0
    exploration_final_eps: float = 0.05
    learning_rate: float = 2.5e-4
    gamma: float = 0.99
    max_grad_norm: float = 10.0
    features_dim: int = 128
    net_arch: tuple[int, ...] = (64,)
    shaping_scale: float = 0.1
    seed: int = 0
    vec_env: str = "dummy"
    pool_size: int = 10_000
    eval_maps: int = 200
    eval_freq: int = 25_000
    device: str = "cpu"
    threads: int | None = 1
    out: str | None = None
    verbose: int = 0


#: Fields of both configs that are the run's, not the algorithm's.
_RUN_FIELDS = (
    "size", "total_timesteps", "n_envs", "features_dim", "net_arch", "shaping_scale", "seed", "vec_env",
    "pool_size", "eval_maps", "eval_freq", "device", "threads", "out", "verbose",
)


def _kind_of(config: PPOConfig | DQNConfig) -> str:
    if isinstance(config, PPOConfig):
        return "ppo"
    if isinstance(config, DQNConfig):
        return "dqn"
    raise TypeError(f"config must be a PPOConfig or a DQNConfig, got {type(config).__name__}")


def validate_config(config: PPOConfig | DQNConfig) -> None:
    """Check a config's values; ``ValueError`` names the field, the value and what is allowed."""
    _kind_of(config)
    if config.size not in (8, 16, 28):
        raise ValueError(f"size must be one of 8, 16, 28, got {config.size!r}")
    positive = ["total_timesteps", "n_envs", "batch_size", "features_dim", "eval_maps", "eval_freq", "pool_size"]
    positive += ["n_steps", "n_epochs"] if isinstance(config, PPOConfig) else [
        "buffer_size", "train_freq", "gradient_steps", "target_update_interval"]
    for name in positive:
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")
    if isinstance(config, DQNConfig) and (isinstance(config.learning_starts, bool) or config.learning_starts < 0):
        raise ValueError(f"learning_starts must be a non-negative int, got {config.learning_starts!r}")
    if config.eval_maps > HELD_OUT_COUNT:
        raise ValueError(f"eval_maps must be at most {HELD_OUT_COUNT} (the held-out half), got {config.eval_maps}")
    if config.pool_size > HELD_OUT_START:
        raise ValueError(
            f"pool_size must be at most {HELD_OUT_START} so the pool stays in the VIN's training half, got {config.pool_size}"
        )
    if not 0.0 < config.gamma <= 1.0:
        raise ValueError(f"gamma must lie in (0, 1], got {config.gamma!r}")
    if not (np.isfinite(config.learning_rate) and config.learning_rate > 0):
        raise ValueError(f"learning_rate must be a positive number, got {config.learning_rate!r}")
    if not (np.isfinite(config.shaping_scale) and config.shaping_scale >= 0):
        raise ValueError(f"shaping_scale must be >= 0, got {config.shaping_scale!r}")
    if not config.net_arch or any(isinstance(u, bool) or not isinstance(u, int) or u < 1 for u in config.net_arch):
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


# -- maps ----------------------------------------------------------------------
@lru_cache(maxsize=4)
def _held_out(size: int, n: int) -> MapDataset:
    return generate_maps(HELD_OUT_START + n, size, HELD_OUT_SEED)[HELD_OUT_START:]


def held_out_maps(size: int, n: int) -> MapDataset:
    """The first ``n`` maps of the Table 1 experiment's held-out half.

    These are ``generate_maps(20000, size, 0)[10000:10000 + n]`` (the first
    maps of a larger set equal the smaller set, so only ``10000 + n`` are drawn).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= HELD_OUT_COUNT:
        raise ValueError(f"n must be an int in [1, {HELD_OUT_COUNT}], got {n!r}")
    return _held_out(int(size), int(n))


def train_env_seed(seed: int) -> int:
    """The seed of sub-env 0 (sub-env ``i`` gets this plus ``i``); never the Table 1 stream's seed 0."""
    return 10_000 * (int(seed) + 1)


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` torch threads (``None``: unchanged), then restore the previous number."""
    if n is None:
        yield
        return
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"threads must be a positive int or None, got {n!r}")
    previous = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(previous)


# -- acting --------------------------------------------------------------------
class BaselinePolicy:
    """An SB3 model as a GridNav planner: ``predict`` as SB3, ``plan``/``plan_arrays`` as :class:`~agents.VINPolicy`.

    ``plan_arrays`` rolls the model out greedily (``predict(deterministic=True)``)
    on many maps in lockstep: one ``GridNavEnv`` per map, started with
    ``reset(options={"map": m})``, one batched ``predict`` per time step for all
    episodes still running. So :mod:`attacks.evaluation` and
    :func:`attacks.wrapper.victim_path` treat it like a VIN.

    Args:
        model: a trained SB3 model whose observation space is GridNav's.
        kind: a label (``"ppo"``, ``"dqn"``), for reports.
    """

    def __init__(self, model: BaseAlgorithm, kind: str | None = None) -> None:
        shape = getattr(model.observation_space, "shape", None)
        if shape is None or len(shape) != 3 or shape[0] != 3 or shape[1] != shape[2]:
            raise ValueError(f"model must act on GridNav observations (3, size, size), got observation shape {shape}")
        self.model = model
        self.kind = kind or type(model).__name__.lower()
        self.size = int(shape[1])

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """The model's ``predict``, unchanged."""
        return self.model.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)

    def plan(self, maps: MapDataset | GridMap | Sequence[GridMap], max_steps: int | np.ndarray | None = None) -> list[Rollout]:
        """Greedy rollouts of many maps, one :class:`~gridnav_env.rollouts.Rollout` each."""
        return to_rollouts(*self.plan_arrays(maps, max_steps))

    def plan_arrays(
        self,
        maps: MapDataset | GridMap | Sequence[GridMap],
        max_steps: int | np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rollouts as arrays ``(trajectory (B, T+1, 2), steps (B,), reached (B,))``.

        Args:
            maps: solvable maps of this model's size.
            max_steps: step budget per map; by default the environment's,
                2 x the number of states of the optimal trajectory.
            deterministic: greedy actions (default), or sampled from the
                policy (seed torch for a repeatable sample).

        Entries of ``trajectory`` after an episode's end repeat its last cell,
        as :func:`gridnav_env.rollouts.rollout_action_maps` does.
        """
        ds = as_dataset(maps)
        if ds.size != self.size:
            raise ValueError(f"maps are {ds.size}x{ds.size} but this {self.kind} model acts on {self.size}x{self.size}")
        b = len(ds)
        if max_steps is None:
            budgets = default_budgets(optimal_steps(ds.obstacles, ds.starts, ds.goals))
        else:
            budgets = np.broadcast_to(np.asarray(max_steps, dtype=np.int64), (b,)).copy()
            if (budgets < 0).any():
                raise ValueError(f"max_steps must be non-negative, got {max_steps!r}")
        envs = [GridNavEnv(size=self.size, max_steps=max(int(budget), 1)) for budget in budgets]
        obs = np.stack([env.reset(options={"map": ds[i]})[0] for i, env in enumerate(envs)])
        pos = np.asarray(ds.starts, dtype=np.int64).copy()
        horizon = int(budgets.max(initial=0))
        trajectory = np.empty((b, horizon + 1, 2), dtype=np.int64)
        trajectory[:, 0] = pos
        steps = np.zeros(b, dtype=np.int64)
        reached = np.zeros(b, dtype=bool)
        done = budgets == 0
        for t in range(horizon):
            running = np.flatnonzero(~done)
            if not len(running):
                trajectory[:, t + 1 :] = pos[:, None]
                break
            actions, _ = self.model.predict(obs[running], deterministic=deterministic)
            for i, action in zip(running.tolist(), np.asarray(actions).reshape(-1).tolist()):
                obs[i], _, terminated, truncated, _ = envs[i].step(int(action))
                pos[i] = envs[i].agent
                steps[i] += 1
                reached[i] = terminated
                done[i] = terminated or truncated
            trajectory[:, t + 1] = pos
        return trajectory, steps, reached

    def __repr__(self) -> str:
        return f"BaselinePolicy(kind={self.kind!r}, size={self.size})"


def evaluate_baseline(
    model: BaseAlgorithm | BaselinePolicy, maps: MapDataset, deterministic: bool = True
) -> dict[str, float]:
    """Success on ``maps`` with the environment's budgets (greedy, or sampled actions).

    Returns:
        ``success`` (fraction of maps whose goal is reached), ``extra_steps``
        (mean moves beyond the optimal path, over the solved maps; NaN if none)
        and ``maps``.
    """
    policy = model if isinstance(model, BaselinePolicy) else BaselinePolicy(model)
    opt = optimal_steps(maps.obstacles, maps.starts, maps.goals)
    _, steps, reached = policy.plan_arrays(maps, default_budgets(opt), deterministic=deterministic)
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


def curve_csv(curve: list[dict[str, float]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CURVE_FIELDS, lineterminator="\n")
    writer.writeheader()
    for row in curve:
        writer.writerow({k: (f"{row[k]:.4f}" if isinstance(row[k], float) else row[k]) for k in CURVE_FIELDS})
    return buf.getvalue()


def save_model(model: BaseAlgorithm, path: str | Path) -> None:
    """``model.save(path)``, atomically (the zip appears complete or not at all)."""
    path = Path(path)
    if path.suffix != ".zip":
        raise ValueError(f"model paths must end in .zip, got {str(path)!r}")
    with atomic_path(path) as tmp:
        model.save(tmp)


def make_training_env(config: PPOConfig | DQNConfig):
    """The SB3 vector env of a config (see the module docstring for the maps), wrapped in a monitor."""
    env_id = f"GridNav-{config.size}x{config.size}-v0"
    env_kwargs = {"shaping_scale": float(config.shaping_scale), "shaping_gamma": float(config.gamma)}
    seed = train_env_seed(config.seed)
    if config.vec_env == "native":
        from stable_baselines3.common.vec_env import VecMonitor

        from .vec_env import GridNavSB3VecEnv

        venv = GridNavSB3VecEnv.make(env_id, num_envs=config.n_envs, pool_size=config.pool_size, **env_kwargs)
        venv.seed(seed)
        return VecMonitor(venv, info_keywords=("is_success",))
    from stable_baselines3.common.env_util import make_vec_env

    import gridnav_env  # noqa: F401  (registers the ids)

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
    return ALGORITHMS[kind](
        "MlpPolicy", env, policy_kwargs=policy_kwargs, seed=config.seed, device=config.device,
        tensorboard_log=tensorboard_log, verbose=config.verbose, **_algorithm_kwargs(config),
    )


def sidecar_paths(out: str | Path) -> dict[str, Path]:
    """The files a training run writes beside its model ``out``."""
    out = Path(out)
    stem = out.with_suffix("")
    return {
        "model": out,
        "metadata": stem.with_name(stem.name + ".json"),
        "curve": stem.with_name(stem.name + ".curve.csv"),
        "best": stem.with_name(stem.name + "_best.zip"),
        "tensorboard": stem.with_name(stem.name + "_tb"),
    }


def _versions() -> dict[str, str]:
    import stable_baselines3

    try:
        from importlib.metadata import version

        gridnav = version("gridnav")
    except Exception:
        gridnav = "unknown"
    return {"gridnav": gridnav, "stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__}


def _train(config: PPOConfig | DQNConfig, log: Callable[[str], None] | None) -> BaseAlgorithm:
    validate_config(config)
    kind = _kind_of(config)
    out = Path(config.out or f"{kind}_{config.size}x{config.size}.zip")
    if out.suffix != ".zip":
        raise ValueError(f"out must end in .zip, got {str(out)!r}")
    paths = sidecar_paths(out)
    with torch_threads(config.threads):
        return _train_model(config, kind, out, paths, log)


def _train_model(config, kind: str, out: Path, paths: dict[str, Path], log) -> BaseAlgorithm:
    tensorboard_log = str(paths["tensorboard"]) if importlib.util.find_spec("tensorboard") else None
    env = make_training_env(config)
    model = build_model(config, env, tensorboard_log=tensorboard_log)
    eval_maps = held_out_maps(config.size, config.eval_maps)
    callback = HeldOutEvalCallback(eval_maps, config.eval_freq, paths["curve"], paths["best"], log=log)
    if log is not None:
        log(f"training {kind.upper()} on GridNav-{config.size}x{config.size} for {config.total_timesteps} steps "
            f"({config.n_envs} envs, {sum(p.numel() for p in model.policy.parameters())} parameters); "
            f"evaluating on {len(eval_maps)} held-out maps every {config.eval_freq} steps"
            + ("" if tensorboard_log else " (tensorboard not installed: no TensorBoard logs)"))
    started = time.perf_counter()
    model.learn(total_timesteps=config.total_timesteps, callback=callback, tb_log_name=kind)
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
        "best_eval": callback.best,
        "eval_maps": f"generate_maps(20000, {config.size}, {HELD_OUT_SEED})[{HELD_OUT_START}:{HELD_OUT_START + config.eval_maps}]",
        "training_maps": (
            f"fresh generator maps, sub-env i seeded {train_env_seed(config.seed)} + i"
            if config.vec_env == "dummy" else
            f"pool generate_maps({config.pool_size}, {config.size}, 0) (the VIN's training half)"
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


def train_ppo(config: PPOConfig | None = None, log: Callable[[str], None] | None = print) -> PPO:
    """Train PPO with ``config`` (default :class:`PPOConfig`); returns the model, also saved to ``config.out``."""
    return _train(config or PPOConfig(), log)


def train_dqn(config: DQNConfig | None = None, log: Callable[[str], None] | None = print) -> DQN:
    """Train DQN with ``config`` (default :class:`DQNConfig`); returns the model, also saved to ``config.out``."""
    return _train(config or DQNConfig(), log)


# -- files ---------------------------------------------------------------------
def _check_kind(kind: str) -> None:
    if kind not in ALGORITHMS:
        raise ValueError(f"kind must be one of {sorted(ALGORITHMS)}, got {kind!r}")


def load_baseline_file(kind: str, path: str | Path, size: int | None = None, device: str = "cpu") -> BaseAlgorithm:
    """Load an SB3 ``kind`` (``"ppo"`` or ``"dqn"``) model saved at ``path``.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: unknown kind, unreadable file, or a model for another map size.
    """
    _check_kind(kind)
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no {kind.upper()} model at {str(path)!r}")
    try:
        model = ALGORITHMS[kind].load(path, device=device)
    except Exception as exc:
        raise ValueError(f"{str(path)!r} is not a readable {kind.upper()} model: {exc}") from None
    shape = tuple(getattr(model.observation_space, "shape", ()))
    if len(shape) != 3 or shape[0] != 3:
        raise ValueError(f"{str(path)!r} is not a GridNav model: observation shape {shape}")
    if size is not None and shape[1:] != (size, size):
        raise ValueError(f"{str(path)!r} is a {kind.upper()} model for {shape[1]}x{shape[2]} maps, not size={size}")
    meta = sidecar_paths(path)["metadata"]
    if not hasattr(model, "gridnav_metadata") and meta.is_file():
        try:
            model.gridnav_metadata = json.loads(meta.read_text())
        except ValueError:
            pass
    return model


def shipped_path(kind: str, size: int = 28) -> Path:
    """Where the package ships its ``kind`` model for ``size`` (which may be missing)."""
    _check_kind(kind)
    return Path(str(resources.files("agents") / "checkpoints" / f"{kind}_{size}x{size}.zip"))


def load_baseline(kind: str, size: int = 28, device: str = "cpu") -> BaseAlgorithm:
    """The ``kind`` model shipped in ``agents/checkpoints/{kind}_{size}x{size}.zip``.

    Raises:
        FileNotFoundError: no such model is shipped; the message says how to make one.
    """
    _check_kind(kind)
    if size not in (8, 16, 28):
        raise ValueError(f"size must be one of 8, 16, 28, got {size!r}")
    path = shipped_path(kind, size)
    if not path.is_file():
        raise FileNotFoundError(
            f"no shipped {kind.upper()} model for {size}x{size}: {path} is missing; train one with "
            f"`gridnav train {kind} --size {size} --out {path}` or pass a model file explicitly"
        )
    return load_baseline_file(kind, path, size=size, device=device)


# -- command line --------------------------------------------------------------
def _parse_override(config_cls: type, text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` for a field of ``config_cls``, VALUE parsed by the field's default's type."""
    if "=" not in text:
        raise ValueError(f"--set expects KEY=VALUE, got {text!r}")
    key, value = text.split("=", 1)
    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    if key not in fields:
        raise ValueError(f"--set: {config_cls.__name__} has no field {key!r}; fields: {', '.join(fields)}")
    default = fields[key].default
    try:
        if isinstance(default, tuple):
            return key, tuple(int(v) for v in value.split(",") if v)
        if isinstance(default, bool):
            return key, value.lower() in ("1", "true", "yes")
        if default is None:
            return key, None if value.lower() == "none" else (int(value) if value.lstrip("-").isdigit() else value)
        return key, type(default)(float(value) if isinstance(default, int) and "e" in value.lower() else value)
    except ValueError:
        raise ValueError(f"--set {key}: cannot read {value!r} as {type(default).__name__}") from None


def _config_from_args(config_cls: type, args: argparse.Namespace) -> PPOConfig | DQNConfig:
    values: dict[str, Any] = {}
    for name in ("size", "seed", "device", "threads", "out", "vec_env"):
        if getattr(args, name) is not None:
            values[name] = getattr(args, name)
    for arg, name in (("timesteps", "total_timesteps"), ("envs", "n_envs"), ("shaping", "shaping_scale"),
                      ("eval_maps", "eval_maps"), ("eval_freq", "eval_freq")):
        if getattr(args, arg) is not None:
            values[name] = getattr(args, arg)
    if args.verbose:
        values["verbose"] = 1
    for text in args.set or []:
        key, value = _parse_override(config_cls, text)
        values[key] = value
    return config_cls(**values)


def cmd_train_baseline(args: argparse.Namespace) -> int:
    config_cls = PPOConfig if args.agent == "ppo" else DQNConfig
    config = _config_from_args(config_cls, args)
    log = None if args.quiet else print
    model = (train_ppo if args.agent == "ppo" else train_dqn)(config, log=log)
    final = model.gridnav_metadata["final_eval"]
    print(f"held-out success {100 * final['success']:.1f}% on {config.eval_maps} maps after {model.num_timesteps} steps")
    return 0


def add_cli(tsub) -> None:
    """Register ``gridnav train ppo`` and ``gridnav train dqn`` on the ``train`` subparsers."""
    for kind, config_cls in (("ppo", PPOConfig), ("dqn", DQNConfig)):
        d = config_cls()
        t = tsub.add_parser(
            kind, help=f"train an SB3 {kind.upper()} baseline with GridNavCNN features",
            description=f"Train {kind.upper()} on fresh GridNav maps; evaluates deterministic success on held-out "
                        f"maps (generate_maps(20000, size, 0)[10000:]) and writes the model, NAME.json, "
                        f"NAME.curve.csv and NAME_best.zip.",
        )
        t.add_argument("--size", type=int, choices=[8, 16, 28], default=None, help=f"map size (default {d.size})")
        t.add_argument("--timesteps", type=positive_int, default=None,
                       help=f"environment steps (default {d.total_timesteps})")
        t.add_argument("--envs", type=positive_int, default=None, help=f"sub-environments (default {d.n_envs})")
        t.add_argument("--shaping", type=float, default=None,
                       help=f"potential-based shaping scale, 0 for none (default {d.shaping_scale})")
        t.add_argument("--eval-maps", type=positive_int, default=None, help=f"held-out maps (default {d.eval_maps})")
        t.add_argument("--eval-freq", type=positive_int, default=None,
                       help=f"env steps between evaluations (default {d.eval_freq})")
        t.add_argument("--vec-env", choices=["dummy", "native"], default=None,
                       help="dummy: fresh maps through make_vec_env (default); native: GridNavSB3VecEnv on a pool")
        t.add_argument("--seed", type=int, default=None)
        t.add_argument("--device", choices=["cpu", "cuda"], default=None)
        t.add_argument("--threads", type=positive_int, default=None, help="torch threads")
        t.add_argument("--out", default=None, help=f"model path, .zip (default {kind}_SIZExSIZE.zip)")
        t.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help=f"override any {config_cls.__name__} field, e.g. --set learning_rate=1e-4 (repeatable)")
        t.add_argument("--verbose", action="store_true", help="SB3's own training log")
        t.add_argument("--quiet", action="store_true", help="no evaluation log")
        t.set_defaults(func=cmd_train_baseline)


__all__ = [
    "ALGORITHMS", "BaselinePolicy", "DQNConfig", "HELD_OUT_SEED", "HELD_OUT_START", "HeldOutEvalCallback",
    "PPOConfig", "add_cli", "build_model", "evaluate_baseline", "held_out_maps", "load_baseline",
    "load_baseline_file", "make_training_env", "save_model", "shipped_path", "train_dqn", "train_ppo",
    "torch_threads", "train_env_seed", "validate_config",
]
