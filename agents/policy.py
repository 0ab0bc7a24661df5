"""``VINPolicy``: a trained VIN that acts in GridNav, speaks SB3's ``predict``, and plans batches of maps."""

from __future__ import annotations

import io
import json
import os
import pickle
from importlib import resources
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from gridnav_env.checks import is_int
from gridnav_env.datasets import MapDataset, as_dataset
from gridnav_env.generation import SUPPORTED_SIZES, check_size
from gridnav_env.grid import GridMap
from gridnav_env.planners import budgets_for
from gridnav_env.rollouts import Rollout, rollout_action_maps, to_rollouts
from gridnav_env.storage import atomic_path

from .registry import VIN_VARIANTS, model_path
from .vi_kernel import NUMBA_AVAILABLE, KernelWeights, greedy_action_maps, kernel_fits
from .vin import VIN, vin_input

CHECKPOINT_KIND = "gridnav.VINPolicy"
CHECKPOINT_VERSION = 1

#: The most value iterations a checkpoint may ask for (the paper uses at most 36; a VI pass costs k convolutions).
MAX_K = 1_000

#: Maps per VI pass in :meth:`VINPolicy.action_maps` on the torch path; small batches stay in cache.
PLAN_CHUNK = 128

#: Planning backends of :class:`VINPolicy` (see its ``backend`` argument).
BACKENDS = ("auto", "torch", "numba")


def _package_version() -> str:
    try:
        return version("gridnav")
    except PackageNotFoundError:
        return "unknown"


#: What every refused ``.pt`` file is told, in place of torch's advice to load it with ``weights_only=False``.
REFUSED_TORCH_FILE = ("holds something other than plain tensors and values (objects that only unpickling, which "
                      "can run code, could read); it was refused for safety and not loaded")


def torch_error_line(exc: BaseException, where: str, what: str = "torch file") -> str:
    """One line saying why ``torch.load(weights_only=True)`` (or SB3's use of it) could not read ``where``.

    torch's refusal of a pickled object (``pickle.UnpicklingError``) becomes :data:`REFUSED_TORCH_FILE`, never
    its advice to re-run ``torch.load`` with ``weights_only=False``; any other error keeps its first line.
    """
    if isinstance(exc, pickle.UnpicklingError) or "weights_only" in str(exc):
        return f"{where} is not a readable {what}: it {REFUSED_TORCH_FILE}"
    if isinstance(exc, RecursionError):
        return f"{where} is damaged: nested too deeply to read"
    first = (str(exc).strip().splitlines() or [""])[0][:300]
    return f"{where} is not a readable {what} ({type(exc).__name__}: {first})"


def load_torch_file(path: str | os.PathLike | io.BytesIO, where: str, what: str = "torch file") -> object:
    """``torch.load(path, weights_only=True)`` on the CPU: plain tensors and values only, no code runs.

    Raises:
        ValueError: the file is refused or damaged; one line that names it (``where``) and says it is no readable
            ``what``, see :func:`torch_error_line`.
    """
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch's UnpicklingError, a truncated zip (RuntimeError), EOFError, RecursionError
        raise ValueError(torch_error_line(exc, where, what)) from None


def save_torch_file(obj: object, path: str | os.PathLike, what: str = "file") -> None:
    """``torch.save(obj)`` to ``path`` atomically: a full disk leaves the file that was there, whole.

    Raises:
        OSError: the file could not be written (a full or read-only disk); one line naming it. torch's own
            ``RuntimeError`` of a failed write (``inline_container.cc``) is turned into this.
    """
    try:
        with atomic_path(path) as tmp:
            torch.save(obj, tmp)
    except (OSError, RuntimeError) as exc:
        first = (str(exc).strip().splitlines() or [""])[0][:200]
        raise OSError(f"could not write the {what} {str(path)!r} ({type(exc).__name__}: {first}); is the disk "
                      "full or read-only? Whatever was there before is unchanged") from None


def _check_observations(obs: np.ndarray) -> None:
    """GridNav observations ``(B, 3, H, W)``: 0/1 values, one goal and one agent cell each, neither on an obstacle."""
    if not (np.issubdtype(obs.dtype, np.number) or obs.dtype == np.bool_):
        raise TypeError(f"observation must be numeric (uint8 0/1), got dtype {obs.dtype}")
    if not np.isin(obs, (0, 1)).all():
        bad = obs[~np.isin(obs, (0, 1))]
        raise ValueError(f"observation must hold only 0 and 1 (obstacle, goal, agent channels), got {bad.flat[0]!r}")
    for channel, name in ((1, "goal"), (2, "agent")):
        counts = obs[:, channel].reshape(len(obs), -1).sum(axis=1)
        if (counts != 1).any():
            i = int(np.argmax(counts != 1))
            raise ValueError(f"observation {i} must have exactly one {name} cell, got {int(counts[i])}")
        on_obstacle = (obs[:, channel] * obs[:, 0]).reshape(len(obs), -1).any(axis=1)
        if on_obstacle.any():
            raise ValueError(f"observation {int(np.argmax(on_obstacle))} has its {name} on an obstacle")


#: The shipped VIN variants and the sizes each ships for (:data:`agents.registry.VIN_VARIANTS`).
PRETRAINED_VARIANTS = VIN_VARIANTS


def shipped_vin_path(size: int, variant: str = "standard") -> Path:
    """Where the package ships its ``variant`` VIN for ``size`` (which may be missing): the registry's path."""
    return model_path("vin", size, variant)


class VINPolicy:
    """A trained VIN as a GridNav policy: a :class:`gridnav_env.planners.Planner` with SB3's ``predict``.

    Args:
        vin: the network.
        size: the map side length it was trained for.
        metadata: JSON-serialisable facts about training and measured metrics.
        device: ``"cpu"`` (default) or ``"cuda"``; CUDA must be present.
        backend: how :meth:`action_maps` (and so :meth:`plan`, :meth:`plan_arrays`
            and greedy :meth:`predict`) runs value iteration. ``"numba"``: the
            fused compiled kernel of :mod:`agents.vi_kernel` (CPU only, needs
            numba, the ``fast`` extra); ``"torch"``: the network's own forward
            pass (any device); ``"auto"`` (default): numba where it can run
            (numba importable, device CPU, the VIN's 10 q channels and 8
            actions), else torch. Both give the same actions except where two
            logits tie to within float rounding. Training and gradients always
            use torch. Also settable as an attribute.
    """

    def __init__(
        self, vin: VIN, size: int, metadata: dict | None = None, device: str | torch.device = "cpu",
        backend: str = "auto",
    ) -> None:
        self.device = torch.device(device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError("device 'cuda' was asked for but CUDA is not available; use device='cpu'")
        self.vin = vin.to(self.device).eval()
        self.size = int(size)
        self.metadata = dict(metadata or {})
        self.backend = backend

    @property
    def backend(self) -> str:
        """The planning backend asked for: ``"auto"``, ``"torch"`` or ``"numba"`` (see the class docstring)."""
        return self._backend

    @backend.setter
    def backend(self, value: str) -> None:
        if value not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {value!r}")
        if value == "numba":
            if not NUMBA_AVAILABLE:
                raise ValueError('backend "numba" needs numba: pip install "gridnav[fast]", or use backend="torch"')
            if self.device.type != "cpu":
                raise ValueError(f'backend "numba" runs on the CPU, but this policy is on {self.device}; '
                                 'use backend="torch" (or "auto")')
            if not kernel_fits(self.vin):
                raise ValueError('backend "numba" is compiled for the VIN\'s 10 q channels and 8 actions; '
                                 'use backend="torch" for this network')
        self._backend = value

    @property
    def uses_numba(self) -> bool:
        """Whether :meth:`action_maps` runs the numba kernel (``backend`` resolved for this device and network)."""
        if self._backend == "auto":
            return NUMBA_AVAILABLE and self.device.type == "cpu" and kernel_fits(self.vin)
        return self._backend == "numba"

    # -- acting ---------------------------------------------------------------
    def _check_shape(self, h: int, w: int, what: str) -> None:
        if (h, w) != (self.size, self.size):
            raise ValueError(f"{what} are {h}x{w} but this VIN was trained for {self.size}x{self.size} maps")

    @torch.no_grad()
    def action_maps(self, obstacles: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """The greedy action at every cell of many maps, one VI pass per map.

        Args:
            obstacles: bool ``(B, H, W)``; goals: int ``(B, 2)``.

        Runs the numba kernel or torch as :attr:`uses_numba` says; the kernel
        runs on ``torch.get_num_threads()`` threads, so one setting governs both.

        Returns:
            int64 ``(B, H, W)``.
        """
        obstacles = np.asarray(obstacles)
        self._check_shape(*obstacles.shape[1:], "maps")
        if self.uses_numba:
            # Weights are read at every call: a policy wrapping a VIN in training plans with its current weights.
            return greedy_action_maps(obstacles, np.asarray(goals, dtype=np.int64), KernelWeights.from_vin(self.vin),
                                      threads=torch.get_num_threads())
        out = np.empty(obstacles.shape, dtype=np.int64)
        for lo in range(0, len(obstacles), PLAN_CHUNK):
            hi = lo + PLAN_CHUNK
            x = vin_input(torch.from_numpy(obstacles[lo:hi]).to(self.device),
                          torch.from_numpy(np.asarray(goals[lo:hi], dtype=np.int64)).to(self.device))
            out[lo:hi] = self.vin.logits_map(x, fold=True).argmax(dim=1).cpu().numpy()
        return out

    def plan(
        self,
        maps: MapDataset | GridMap | Sequence[GridMap],
        max_steps: int | np.ndarray | None = None,
    ) -> list[Rollout]:
        """Greedy rollouts of many maps at once: one VI pass per map.

        Args:
            maps: the maps.
            max_steps: step budget per map; by default the environment's,
                2 x the number of states of the optimal trajectory.

        Returns:
            One :class:`~gridnav_env.rollouts.Rollout` per map.
        """
        return to_rollouts(*self.plan_arrays(maps, max_steps))

    def plan_arrays(
        self,
        maps: MapDataset | GridMap | Sequence[GridMap],
        max_steps: int | np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`plan` as arrays ``(trajectory (B, T+1, 2), steps (B,), reached (B,))``."""
        ds = as_dataset(maps)
        budgets = budgets_for(ds, max_steps)
        actions = self.action_maps(ds.obstacles, ds.goals)
        return rollout_action_maps(ds.obstacles, ds.starts, ds.goals, actions, budgets)

    @torch.no_grad()
    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """Actions for GridNav observations, in Stable-Baselines3's convention.

        Args:
            observation: uint8 ``(3, H, W)`` or a batch ``(B, 3, H, W)``:
                obstacle, goal and agent channels.
            state, episode_start: unused (the policy has no memory); accepted
                for SB3 compatibility.
            deterministic: True takes the greedy action; False samples from
                the softmax of the logits.

        Returns:
            ``(actions, None)``: int64 of shape ``()`` for one observation,
            ``(B,)`` for a batch.
        """
        obs = np.asarray(observation)
        single = obs.ndim == 3
        if single:
            obs = obs[None]
        if obs.ndim != 4 or obs.shape[1] != 3:
            raise ValueError(
                f"observation must be (3, H, W) or (B, 3, H, W), got shape {np.asarray(observation).shape}"
            )
        self._check_shape(*obs.shape[2:], "observations")
        b = len(obs)
        _check_observations(obs)
        goal_flat = obs[:, 1].reshape(b, -1).argmax(axis=1)
        agent_flat = obs[:, 2].reshape(b, -1).argmax(axis=1)
        goals = np.stack(np.divmod(goal_flat, self.size), axis=1)
        agents = np.stack(np.divmod(agent_flat, self.size), axis=1)
        obstacles = obs[:, 0] > 0
        if deterministic:
            # The greedy action is plan()'s: the same folded VI pass over the map, read at the agent's cell.
            actions = self.action_maps(obstacles, goals)[np.arange(b), agents[:, 0], agents[:, 1]]
        else:
            x = vin_input(torch.from_numpy(obstacles).to(self.device), torch.from_numpy(goals).to(self.device))
            idx = torch.arange(b, device=self.device)
            rows, cols = (torch.from_numpy(agents[:, j]).to(self.device) for j in (0, 1))
            logits = self.vin.logits_map(x, fold=True)[idx, :, rows, cols]
            actions = torch.distributions.Categorical(logits=logits).sample().cpu().numpy()
        actions = np.asarray(actions, dtype=np.int64)
        return (actions[0] if single else actions), None

    # -- files ----------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Write the state dict and JSON metadata (:meth:`checkpoint`) to ``path`` atomically."""
        save_torch_file(self.checkpoint(), path, "VIN checkpoint")

    def checkpoint(self) -> dict:
        """What :meth:`save` writes: ``{"metadata": JSON text, "state_dict": CPU tensors}``.

        Another checkpoint can hold it as one entry; :meth:`from_checkpoint` reads it back.
        """
        meta = {
            "kind": CHECKPOINT_KIND,
            "format_version": CHECKPOINT_VERSION,
            "size": self.size,
            "k": self.vin.k,
            "package_version": _package_version(),
            **{k: v for k, v in self.metadata.items() if k not in ("kind", "format_version", "size", "k")},
        }
        state = {k: v.detach().cpu() for k, v in self.vin.state_dict().items()}
        return {"metadata": json.dumps(meta, sort_keys=True), "state_dict": state}

    @classmethod
    def load(cls, path: str | os.PathLike | io.BytesIO, size: int | None = None, device: str = "cpu") -> "VINPolicy":
        """Read a checkpoint written by :meth:`save` (with ``weights_only=True``).

        Args:
            path: the file.
            size: if given, the map size the checkpoint must serve.
            device: where to put the network.

        Raises:
            ValueError: the file is damaged, is not a VINPolicy checkpoint,
                has another format version, or serves another map size.
        """
        where = repr(str(path)) if not isinstance(path, io.BytesIO) else "the buffer"
        if not isinstance(path, io.BytesIO) and Path(path).is_dir():
            raise ValueError(f"{where} is a directory, not a VINPolicy checkpoint file")
        if not isinstance(path, io.BytesIO) and not Path(path).is_file():
            raise FileNotFoundError(f"path {where} does not exist")
        blob = load_torch_file(path, where, "VINPolicy checkpoint")
        return cls.from_checkpoint(blob, size=size, device=device, where=where)

    @classmethod
    def from_checkpoint(
        cls, blob: object, size: int | None = None, device: str = "cpu", where: str = "the checkpoint"
    ) -> "VINPolicy":
        """The policy of a :meth:`checkpoint` dict, checked as :meth:`load` checks a file (``where`` names it)."""
        try:
            meta = json.loads(blob["metadata"])
            state = blob["state_dict"]
        except Exception as exc:
            raise ValueError(f"{where} is not a readable VINPolicy checkpoint: {exc}") from None
        if not isinstance(meta, dict) or not isinstance(state, dict):
            raise ValueError(f"{where} is not a VINPolicy checkpoint: its metadata or weights are not a mapping")
        if meta.get("kind") != CHECKPOINT_KIND:
            raise ValueError(f"{where} holds a {meta.get('kind')!r} checkpoint, not {CHECKPOINT_KIND!r}")
        if meta.get("format_version") != CHECKPOINT_VERSION:
            raise ValueError(
                f"{where} has format_version {meta.get('format_version')!r}; this gridnav reads {CHECKPOINT_VERSION}"
            )
        for key in ("size", "k"):
            value = meta.get(key)
            if not is_int(value, numpy=False) or value < 1:
                raise ValueError(f"{where} has metadata {key}={value!r}; a positive int is needed")
        if meta["size"] not in SUPPORTED_SIZES:
            raise ValueError(f"{where} is a VIN for {meta['size']}x{meta['size']} maps; gridnav has sizes "
                             f"{', '.join(map(str, SUPPORTED_SIZES))}")
        if size is not None and meta["size"] != size:
            raise ValueError(f"{where} is a VIN for {meta['size']}x{meta['size']} maps, not size={size}")
        if meta["k"] > MAX_K:
            raise ValueError(f"{where} has k={meta['k']} value iterations; at most {MAX_K} are accepted")
        vin = VIN(int(meta["k"]))
        try:
            vin.load_state_dict(state)
        except Exception as exc:
            raise ValueError(f"{where} has weights that do not fit the VIN: {exc}") from None
        bad = [name for name, w in state.items() if not torch.isfinite(w).all()]
        if bad:
            raise ValueError(f"{where} has non-finite (NaN or inf) weights in {bad}")
        return cls(vin, meta["size"], meta, device=device)

    @classmethod
    def pretrained(cls, size: int = 28, device: str = "cpu", variant: str = "standard") -> "VINPolicy":
        """The VIN shipped with the package for ``size`` in (8, 16, 28).

        ``variant``: ``"standard"`` (trained by imitation, the paper's protocol), ``"robust"``
        (28x28 only: today's standard VIN fine-tuned by adversarial training, ``gridnav train vin
        --adversarial``), ``"v1"`` (28x28 only: the first standard VIN, shipped as the default
        until the clean fine-tuning that made today's; the figures the README marks "v1" were
        measured against it) or ``"robust_v1"`` (28x28 only: the first robust VIN, v1 fine-tuned
        by adversarial training, shipped as ``"robust"`` until today's). See the README.
        """
        size = check_size(size)
        if variant not in PRETRAINED_VARIANTS:
            raise ValueError(f"variant must be one of {tuple(PRETRAINED_VARIANTS)}, got {variant!r}")
        if size not in PRETRAINED_VARIANTS[variant]:
            raise ValueError(f"variant {variant!r} ships for sizes {PRETRAINED_VARIANTS[variant]}, got {size}")
        ref = shipped_vin_path(size, variant)
        if not ref.is_file():
            raise FileNotFoundError(f"no shipped VIN for size {size}: {ref} is missing")
        with resources.as_file(ref) as p:
            return cls.load(p, size=size, device=device)

    def __repr__(self) -> str:
        return f"VINPolicy(size={self.size}, k={self.vin.k}, device={self.device})"
