"""``VINPolicy``: a trained VIN that acts in GridNav, speaks SB3's ``predict``, and plans batches of maps."""

from __future__ import annotations

import io
import json
import os
from importlib import resources
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from gridnav_env.datasets import MapDataset, as_dataset
from gridnav_env.generation import check_size
from gridnav_env.grid import GridMap
from gridnav_env.planners import budgets_for
from gridnav_env.rollouts import Rollout, rollout_action_maps, to_rollouts
from gridnav_env.storage import atomic_path

from .vin import VIN, vin_input

CHECKPOINT_KIND = "gridnav.VINPolicy"
CHECKPOINT_VERSION = 1

#: Maps per VI pass in :meth:`VINPolicy.action_maps`; small batches stay in cache.
PLAN_CHUNK = 128


def _package_version() -> str:
    try:
        return version("gridnav")
    except PackageNotFoundError:
        return "unknown"


class VINPolicy:
    """A trained VIN as a GridNav policy: a :class:`gridnav_env.planners.Planner` with SB3's ``predict``.

    Args:
        vin: the network.
        size: the map side length it was trained for.
        metadata: JSON-serialisable facts about training and measured metrics.
        device: ``"cpu"`` (default) or ``"cuda"``; CUDA must be present.
    """

    def __init__(self, vin: VIN, size: int, metadata: dict | None = None, device: str | torch.device = "cpu") -> None:
        self.device = torch.device(device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError("device 'cuda' was asked for but CUDA is not available; use device='cpu'")
        self.vin = vin.to(self.device).eval()
        self.size = int(size)
        self.metadata = dict(metadata or {})

    # -- acting ---------------------------------------------------------------
    def _check_shape(self, h: int, w: int, what: str) -> None:
        if (h, w) != (self.size, self.size):
            raise ValueError(f"{what} are {h}x{w} but this VIN was trained for {self.size}x{self.size} maps")

    @torch.no_grad()
    def action_maps(self, obstacles: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """The greedy action at every cell of many maps, one VI pass per map.

        Args:
            obstacles: bool ``(B, H, W)``; goals: int ``(B, 2)``.

        Returns:
            int64 ``(B, H, W)``.
        """
        obstacles = np.asarray(obstacles)
        self._check_shape(*obstacles.shape[1:], "maps")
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
            raise ValueError(f"observation must be (3, H, W) or (B, 3, H, W), got shape {np.asarray(observation).shape}")
        self._check_shape(*obs.shape[2:], "observations")
        b = len(obs)
        goal_flat = obs[:, 1].reshape(b, -1).argmax(axis=1)
        agent_flat = obs[:, 2].reshape(b, -1).argmax(axis=1)
        goals = np.stack(np.divmod(goal_flat, self.size), axis=1)
        agents = np.stack(np.divmod(agent_flat, self.size), axis=1)
        x = vin_input(torch.from_numpy(obs[:, 0] > 0).to(self.device), torch.from_numpy(goals).to(self.device))
        idx = torch.arange(b, device=self.device)
        logits = self.vin(x, idx, torch.from_numpy(agents[:, 0]).to(self.device), torch.from_numpy(agents[:, 1]).to(self.device))
        if deterministic:
            actions = logits.argmax(dim=1)
        else:
            actions = torch.distributions.Categorical(logits=logits).sample()
        actions = actions.cpu().numpy().astype(np.int64)
        return (actions[0] if single else actions), None

    # -- files ----------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Write the state dict and JSON metadata to ``path`` atomically."""
        meta = {
            "kind": CHECKPOINT_KIND,
            "format_version": CHECKPOINT_VERSION,
            "size": self.size,
            "k": self.vin.k,
            "package_version": _package_version(),
            **{k: v for k, v in self.metadata.items() if k not in ("kind", "format_version", "size", "k")},
        }
        state = {k: v.detach().cpu() for k, v in self.vin.state_dict().items()}
        with atomic_path(path) as tmp:
            torch.save({"metadata": json.dumps(meta, sort_keys=True), "state_dict": state}, tmp)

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
        if not isinstance(path, io.BytesIO) and not Path(path).is_file():
            raise FileNotFoundError(f"path {where} does not exist")
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
            meta = json.loads(blob["metadata"])
            state = blob["state_dict"]
        except Exception as exc:
            raise ValueError(f"{where} is not a readable VINPolicy checkpoint: {exc}") from None
        if meta.get("kind") != CHECKPOINT_KIND:
            raise ValueError(f"{where} holds a {meta.get('kind')!r} checkpoint, not {CHECKPOINT_KIND!r}")
        if meta.get("format_version") != CHECKPOINT_VERSION:
            raise ValueError(
                f"{where} has format_version {meta.get('format_version')!r}; this gridnav reads {CHECKPOINT_VERSION}"
            )
        if size is not None and meta["size"] != size:
            raise ValueError(f"{where} is a VIN for {meta['size']}x{meta['size']} maps, not size={size}")
        vin = VIN(int(meta["k"]))
        try:
            vin.load_state_dict(state)
        except Exception as exc:
            raise ValueError(f"{where} has weights that do not fit the VIN: {exc}") from None
        return cls(vin, meta["size"], meta, device=device)

    @classmethod
    def pretrained(cls, size: int = 28, device: str = "cpu") -> "VINPolicy":
        """The VIN shipped with the package for ``size`` in (8, 16, 28)."""
        size = check_size(size)
        ref = resources.files("agents") / "checkpoints" / f"vin_{size}x{size}.pt"
        if not ref.is_file():
            raise FileNotFoundError(f"no shipped VIN for size {size}: {ref} is missing")
        with resources.as_file(ref) as p:
            return cls.load(p, size=size, device=device)

    def __repr__(self) -> str:
        return f"VINPolicy(size={self.size}, k={self.vin.k}, device={self.device})"
