"""What every learned planner of gridnav shares: a network that maps a map to action logits at every cell.

The VIN (:class:`agents.policy.VINPolicy`), the GPPN (:class:`GPPNPolicy`) and the reactive fully-convolutional
planner (:class:`FCNPolicy`) are each a :class:`LearnedPolicy` over their network: a
:class:`gridnav_env.planners.Planner` with Stable-Baselines3's ``predict``, which plans a batch of maps with one
network pass per map (the logits do not depend on the agent's cell), and reads and writes checkpoint files
through one door (:meth:`LearnedPolicy.load`: plain tensors only, the expected keys, shapes, finite and
plausible values, a ``ValueError`` naming the file otherwise).
"""

from __future__ import annotations

import io
import json
import os
import pickle
import warnings
from importlib.metadata import PackageNotFoundError, version
from typing import Any, ClassVar, Sequence

import numpy as np
import torch
from torch import nn

from gridnav_env.checks import is_int
from gridnav_env.datasets import MapDataset, as_dataset
from gridnav_env.generation import SUPPORTED_SIZES, check_size
from gridnav_env.grid import GridMap
from gridnav_env.planners import budgets_for
from gridnav_env.rollouts import Rollout, rollout_action_maps, to_rollouts
from gridnav_env.storage import atomic_path

from .fcn import DEFAULT_FCN, FCN
from .gppn import DEFAULT_GPPN, GPPN
from .models import ModelRef
from .registry import STANDARD, check_model_file
from .vin import vin_input

#: Version of the checkpoint layout every learned policy writes.
CHECKPOINT_VERSION = 1

#: Maps per network pass in :meth:`LearnedPolicy.action_maps`; small batches stay in cache.
PLAN_CHUNK = 128

#: The largest absolute weight a checkpoint may hold. Trained gridnav networks stay below 100; a file beyond
#: this bound is finite but would overflow float32 in a pass (weights x 1e36 pass a NaN check and then plan
#: nonsense).
MAX_ABS_WEIGHT = 1e4

#: Upper bounds of the architecture numbers a checkpoint may ask for (each costs memory and time per pass).
MAX_HYPERPARAMETER = {"k": 1_000, "l_h": 1_024, "f": 15, "width": 1_024}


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

    torch's warnings about the file (a raw pickle of an old protocol, a legacy format) are not shown: a file it
    refuses is told in one line, and one it reads needs no advice.

    Raises:
        ValueError: the file is refused or damaged; one line that names it (``where``) and says it is no readable
            ``what``, see :func:`torch_error_line`.
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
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




def check_weights(state: dict, where: str) -> None:
    """Every tensor of ``state`` finite and at most :data:`MAX_ABS_WEIGHT` in size, else a ``ValueError`` naming
    ``where``."""
    bad = [name for name, w in state.items() if not torch.isfinite(w).all()]
    if bad:
        raise ValueError(f"{where} has non-finite (NaN or inf) weights in {bad}")
    huge = [name for name, w in state.items() if w.numel() and float(w.abs().max()) > MAX_ABS_WEIGHT]
    if huge:
        raise ValueError(f"{where} has implausible weights in {huge}: larger than {MAX_ABS_WEIGHT:g} in absolute "
                         "value (trained networks stay below 100); the file is damaged or not a trained network")


def observation_cells(obs: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(obstacles bool (B, H, W), goals (B, 2), agents (B, 2))`` of checked GridNav observations ``(B, 3, H, W)``."""
    _check_observations(obs)
    b = len(obs)
    goal_flat = obs[:, 1].reshape(b, -1).argmax(axis=1)
    agent_flat = obs[:, 2].reshape(b, -1).argmax(axis=1)
    return obs[:, 0] > 0, np.stack(np.divmod(goal_flat, size), axis=1), np.stack(np.divmod(agent_flat, size), axis=1)


class LearnedPolicy:
    """A trained network as a GridNav policy: a :class:`gridnav_env.planners.Planner` with SB3's ``predict``.

    A subclass names its network (:attr:`NETWORK`, a module with ``logits_map(x)`` over
    :func:`agents.vin.vin_input`'s two channels and ``hyperparameters()``), its registry kind (:attr:`KIND`,
    the shipped files' names) and its checkpoint kind.

    Args:
        net: the network.
        size: the map side length it was trained for.
        metadata: JSON-serialisable facts about training and measured metrics.
        device: ``"cpu"`` (default) or ``"cuda"``; CUDA must be present.
    """

    #: The registry kind (``"vin"``, ``"gppn"``, ``"fcn"``): the shipped files' names and the victim name.
    KIND: ClassVar[str]
    #: The name of the network in messages and figures.
    LABEL: ClassVar[str]
    #: The network class; ``NETWORK(**hyperparameters)`` builds it.
    NETWORK: ClassVar[type[nn.Module]]
    #: The network's hyperparameters at each map size when nothing else is asked for.
    DEFAULTS: ClassVar[dict[int, dict[str, int]]]

    @classmethod
    def checkpoint_kind(cls) -> str:
        """What a checkpoint of this class records as its ``kind``: ``gridnav.VINPolicy``, ``gridnav.GPPNPolicy``."""
        return f"gridnav.{cls.__name__}"

    def __init__(self, net: nn.Module, size: int, metadata: dict | None = None,
                 device: str | torch.device = "cpu") -> None:
        self.device = torch.device(device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError("device 'cuda' was asked for but CUDA is not available; use device='cpu'")
        self.net = net.to(self.device).eval()
        self.size = int(size)
        self.metadata = dict(metadata or {})

    @classmethod
    def network_for(cls, size: int, **hyperparameters: int | None) -> nn.Module:
        """A fresh network for ``size`` maps: :attr:`DEFAULTS`, with any ``hyperparameters`` that are not None."""
        settings = dict(cls.DEFAULTS[check_size(size)])
        settings.update({k: v for k, v in hyperparameters.items() if v is not None})
        return cls.NETWORK(**settings)

    # -- acting ---------------------------------------------------------------
    def _check_shape(self, h: int, w: int, what: str) -> None:
        if (h, w) != (self.size, self.size):
            raise ValueError(f"{what} are {h}x{w} but this {self.LABEL} was trained for {self.size}x{self.size} maps")

    def logits_map(self, x: torch.Tensor) -> torch.Tensor:
        """The network's action logits at every cell, ``(B, 8, H, W)``, for :func:`agents.vin.vin_input`'s ``x``."""
        return self.net.logits_map(x)

    def _torch_action_maps(self, obstacles: np.ndarray, goals: np.ndarray) -> np.ndarray:
        out = np.empty(obstacles.shape, dtype=np.int64)
        for lo in range(0, len(obstacles), PLAN_CHUNK):
            hi = lo + PLAN_CHUNK
            x = vin_input(torch.from_numpy(obstacles[lo:hi]).to(self.device),
                          torch.from_numpy(np.asarray(goals[lo:hi], dtype=np.int64)).to(self.device))
            out[lo:hi] = self.logits_map(x).argmax(dim=1).cpu().numpy()
        return out

    @torch.no_grad()
    def action_maps(self, obstacles: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """The greedy action at every cell of many maps, one network pass per map.

        Args:
            obstacles: bool ``(B, H, W)``; goals: int ``(B, 2)``.

        Returns:
            int64 ``(B, H, W)``.
        """
        obstacles = np.asarray(obstacles)
        self._check_shape(*obstacles.shape[1:], "maps")
        return self._torch_action_maps(obstacles, goals)

    def plan(
        self,
        maps: MapDataset | GridMap | Sequence[GridMap],
        max_steps: int | np.ndarray | None = None,
    ) -> list[Rollout]:
        """Greedy rollouts of many maps at once: one network pass per map.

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
        obstacles, goals, agents = observation_cells(obs, self.size)
        if deterministic:
            # The greedy action is plan()'s: the same pass over the map, read at the agent's cell.
            actions = self.action_maps(obstacles, goals)[np.arange(b), agents[:, 0], agents[:, 1]]
        else:
            x = vin_input(torch.from_numpy(obstacles).to(self.device), torch.from_numpy(goals).to(self.device))
            idx = torch.arange(b, device=self.device)
            rows, cols = (torch.from_numpy(agents[:, j]).to(self.device) for j in (0, 1))
            logits = self.logits_map(x)[idx, :, rows, cols]
            actions = torch.distributions.Categorical(logits=logits).sample().cpu().numpy()
        actions = np.asarray(actions, dtype=np.int64)
        return (actions[0] if single else actions), None

    # -- files ----------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Write the state dict and JSON metadata (:meth:`checkpoint`) to ``path`` atomically."""
        save_torch_file(self.checkpoint(), path, f"{self.LABEL} checkpoint")

    def checkpoint(self) -> dict:
        """What :meth:`save` writes: ``{"metadata": JSON text, "state_dict": CPU tensors}``.

        The metadata holds the network's hyperparameters at its top level (a VIN's ``k``; a GPPN's ``k``,
        ``l_h``, ``f``). Another checkpoint can hold it as one entry; :meth:`from_checkpoint` reads it back.
        """
        fixed = {"kind": self.checkpoint_kind(), "format_version": CHECKPOINT_VERSION, "size": self.size,
                 **self.net.hyperparameters()}
        meta = {**fixed, "package_version": _package_version(),
                **{k: v for k, v in self.metadata.items() if k not in fixed}}
        state = {k: v.detach().cpu() for k, v in self.net.state_dict().items()}
        return {"metadata": json.dumps(meta, sort_keys=True), "state_dict": state}

    @classmethod
    def load(cls, path: str | os.PathLike | io.BytesIO, size: int | None = None, device: str = "cpu"):
        """Read a checkpoint written by :meth:`save` (with ``weights_only=True``).

        Args:
            path: the file.
            size: if given, the map size the checkpoint must serve.
            device: where to put the network.

        Raises:
            ValueError: the file is damaged, is not a checkpoint of this class, has another format version,
                serves another map size, or holds weights that do not fit, are not finite or are implausible.
        """
        what = f"{cls.__name__} checkpoint"
        where = repr(str(path)) if not isinstance(path, io.BytesIO) else "the buffer"
        if not isinstance(path, io.BytesIO):
            check_model_file(path, what, missing=f"path {where} does not exist")
        blob = load_torch_file(path, where, what)
        return cls.from_checkpoint(blob, size=size, device=device, where=where)

    @classmethod
    def from_checkpoint(cls, blob: object, size: int | None = None, device: str = "cpu",
                        where: str = "the checkpoint"):
        """The policy of a :meth:`checkpoint` dict, checked as :meth:`load` checks a file (``where`` names it)."""
        what = f"{cls.__name__} checkpoint"
        try:
            meta = json.loads(blob["metadata"])
            state = blob["state_dict"]
        except Exception as exc:
            raise ValueError(f"{where} is not a readable {what}: {type(exc).__name__}: {str(exc)[:200]}") from None
        if not isinstance(meta, dict) or not isinstance(state, dict):
            raise ValueError(f"{where} is not a {what}: its metadata or weights are not a mapping")
        if meta.get("kind") != cls.checkpoint_kind():
            raise ValueError(f"{where} holds a {meta.get('kind')!r} checkpoint, not {cls.checkpoint_kind()!r}")
        if meta.get("format_version") != CHECKPOINT_VERSION:
            raise ValueError(
                f"{where} has format_version {meta.get('format_version')!r}; this gridnav reads {CHECKPOINT_VERSION}"
            )
        names = ("size", *cls.DEFAULTS[SUPPORTED_SIZES[0]])
        for key in names:
            value = meta.get(key)
            if not is_int(value, numpy=False) or value < 1:
                raise ValueError(f"{where} has metadata {key}={value!r}; a positive int is needed")
            if key in MAX_HYPERPARAMETER and value > MAX_HYPERPARAMETER[key]:
                raise ValueError(f"{where} has {key}={value}; at most {MAX_HYPERPARAMETER[key]} is accepted")
        if meta["size"] not in SUPPORTED_SIZES:
            raise ValueError(f"{where} is a {cls.LABEL} for {meta['size']}x{meta['size']} maps; gridnav has sizes "
                             f"{', '.join(map(str, SUPPORTED_SIZES))}")
        if size is not None and meta["size"] != size:
            raise ValueError(f"{where} is a {cls.LABEL} for {meta['size']}x{meta['size']} maps, not size={size}")
        try:
            net = cls.NETWORK(**{key: int(meta[key]) for key in names[1:]})
        except ValueError as exc:
            raise ValueError(f"{where} has metadata the {cls.LABEL} cannot be built from: {exc}") from None
        expected = {k: tuple(v.shape) for k, v in net.state_dict().items()}
        found = {k: tuple(v.shape) if isinstance(v, torch.Tensor) else type(v).__name__ for k, v in state.items()}
        if found != expected:
            wrong = sorted(k for k in expected.keys() | found.keys() if expected.get(k) != found.get(k))[:4]
            detail = "; ".join(f"{k}: {found.get(k, 'missing')} where {expected.get(k, 'nothing')} is expected"
                               for k in wrong)
            raise ValueError(f"{where} has weights that do not fit the {cls.LABEL} its metadata describes ({detail})")
        net.load_state_dict(state)
        check_weights(state, where)
        return cls(net, meta["size"], meta, device=device)

    @classmethod
    def pretrained(cls, size: int = 28, device: str = "cpu", variant: str = STANDARD):
        """The network shipped with the package for ``size`` (the registry says which sizes and variants), read anew
        (a copy of its own, to fine-tune; :func:`agents.models.load_model` keeps the one victims share)."""
        ref = ModelRef(cls.KIND, check_size(size), variant).check()
        return cls.load(ref.file, size=size, device=device)

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v}" for k, v in self.net.hyperparameters().items())
        return f"{type(self).__name__}(size={self.size}, {params}, device={self.device})"


class GPPNPolicy(LearnedPolicy):
    """A trained Gated Path Planning Network (:class:`agents.gppn.GPPN`) as a GridNav planner.

    >>> policy = GPPNPolicy(GPPNPolicy.network_for(8), size=8)
    >>> policy.net.hyperparameters()
    {'k': 8, 'l_h': 16, 'f': 3}
    """

    KIND = "gppn"
    LABEL = "GPPN"
    NETWORK = GPPN
    DEFAULTS = DEFAULT_GPPN


class FCNPolicy(LearnedPolicy):
    """A trained reactive fully-convolutional planner (:class:`agents.fcn.FCN`) as a GridNav planner."""

    KIND = "fcn"
    LABEL = "FCN"
    NETWORK = FCN
    DEFAULTS = DEFAULT_FCN


#: The learned planners by registry kind.
LEARNED_POLICIES: dict[str, type[LearnedPolicy]] = {"gppn": GPPNPolicy, "fcn": FCNPolicy}
