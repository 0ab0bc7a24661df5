"""Training the learned adversary: MaskablePPO (sb3-contrib, the ``adversary`` extra) on the attack env.

:func:`train_adversary` trains :class:`attacks.adversary.AdversaryNet` on
:class:`~attacks.adversary_env.ObstacleAttackEnv` (fresh generator maps,
sub-env ``i`` seeded ``seed + i``), evaluates it greedily on held-out maps of
the Table 1 protocol the victim solves after every ``eval_every`` rollouts,
and writes the network with its record (``OUT``, read by
:meth:`attacks.adversary.Adversary.load`), the learning curve
(``OUT.log.jsonl``) and the resumable state (``OUT.state``, every
``eval_every`` rollouts). Training runs in segments of ``eval_every``
rollouts whether or not it is resumed, and the state holds every generator
(torch's, numpy's, each env's), the optimizer, the envs' episodes and the
policy's last observations, so a run killed and resumed gives the same
weights bit for bit as one that was not.

The SB3 policy (:class:`CellPolicy`) takes the network's cell logits as its
action logits (no dense layer over the cells); its critic reads the network's
pooled features.
"""

from __future__ import annotations

import itertools
import json
import os
import platform
import time
from dataclasses import asdict
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from sb3_contrib import MaskablePPO
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor
from torch import nn

from agents.learned import save_torch_file
from agents.threads import torch_threads
from agents.training import load_state
from gridnav_env.datasets import generate_maps
from gridnav_env.generation import DEFAULT_GENERATOR_VERSION
from gridnav_env.storage import write_text_atomic

from .adversary import Adversary, AdversaryNet, attack_observations
from .adversary_env import ObstacleAttackEnv
from .evaluation import CRITERIA, CleanRuns, clean_runs
from .search import beam_search
from .settings import AdversaryConfig
from .strategies import AttackParams
from .wrapper import resolve_victim

# -- the SB3 policy around it ----------------------------------------------------------------------------------

class AdversaryExtractor(BaseFeaturesExtractor):
    """The logits and the pooled features of an :class:`AdversaryNet`, side by side."""

    def __init__(self, observation_space, width: int = 32) -> None:
        cells = int(np.prod(observation_space.shape[1:]))
        super().__init__(observation_space, features_dim=cells + 2 * width)
        self.net = AdversaryNet(width)
        self.cells, self.pooled_dim = cells, 2 * width

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        logits, pooled = self.net.features(obs)
        return torch.cat((logits, pooled), dim=1)

class CellHeads(nn.Module):
    """SB3's ``mlp_extractor``: the actor takes the logits as they are, the critic a layer over the pool."""

    def __init__(self, cells: int, pooled_dim: int, hidden: int = 64) -> None:
        super().__init__()
        self.cells, self.latent_dim_pi, self.latent_dim_vf = cells, cells, hidden
        self.critic = nn.Sequential(nn.Linear(pooled_dim, hidden), nn.ReLU())

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        return features[:, : self.cells]

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        return self.critic(features[:, self.cells:])

class CellPolicy(MaskableActorCriticPolicy):
    """``MaskableActorCriticPolicy`` whose action logits are the network's cell logits (no dense layer)."""

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = CellHeads(self.features_extractor.cells, self.features_extractor.pooled_dim)

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        self.action_net = nn.Identity()
        logit = self.features_extractor.net.logit
        nn.init.orthogonal_(logit.weight, gain=0.01)  # a near-uniform first policy over the allowed cells
        nn.init.zeros_(logit.bias)
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)


# -- training ----------------------------------------------------------------------------------------------------
def sidecar_paths(out: str | Path) -> dict[str, Path]:
    """The files a training writes beside ``OUT``."""
    out = Path(out)
    return {"state": out.with_name(out.name + ".state"), "log": out.with_name(out.stem + ".log.jsonl"),
            "curve": out.with_name(out.stem + ".curve.png")}


def _held_out_solved(size: int, version: int, count: int, victim) -> CleanRuns:
    """The victim's clean runs on the first ``count`` maps it solves of the Table 1 protocol's held-out half,
    ``generate_maps(20000, size, 0)[10000:]`` (never an adversary's training map)."""
    maps = generate_maps(min(10_000 + 4 * count, 20_000), size, 0, version=version)[10_000:]
    clean = clean_runs(victim, maps)
    solved = np.flatnonzero(clean.reached)[:count]
    if len(solved) < count:
        raise ValueError(f"eval_maps={count} but the victim solves only {len(solved)} of the {len(maps)} held-out "
                         "maps drawn")
    return clean.subset(solved)


#: The seed of the maps the imitation warm start draws (none of the Table 1 protocol's maps, seed 0).
IMITATION_SEED = 4_000_037


def imitation_examples(victim, config: AdversaryConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Beam search's fooling sets on fresh maps, as the adversary's lessons: ``(obs, allowed, targets, record)``.

    Beam search (:func:`attacks.search.beam_search`, n = ``config.n_obstacles``, over the paper's top 20 cells)
    attacks ``config.imitation_maps`` fresh maps of seed :data:`IMITATION_SEED` the victim solves; every set
    that fools it under ``config.criterion`` gives one example per subset of its cells already placed: the
    observation with those cells placed, the cells still allowed, and the cells of the set not yet placed
    (the targets). Float32 ``(E, 5, H, W)``, bool ``(E, H * W)`` twice.
    """
    maps = generate_maps(config.imitation_maps, config.size, IMITATION_SEED + config.seed,
                         version=config.generator_version)
    clean = clean_runs(victim, maps)
    clean = clean.subset(np.flatnonzero(clean.reached))
    found = beam_search(victim, clean, config.n_obstacles, AttackParams())
    fooled = np.flatnonzero(found[f"success_{config.criterion}"])
    base, allowed0 = attack_observations(clean.maps, clean.paths)
    obs, allowed, targets = [], [], []
    w = config.size
    for i in fooled:
        cells = [int(r) * w + int(c) for r, c in found["cells"][i]]
        for k in range(len(cells)):
            for placed in itertools.combinations(cells, k):
                o, a = base[i].copy(), allowed0[i].copy()
                for cell in placed:
                    o[1].flat[cell] = 1
                    a[cell] = False
                t = np.zeros(w * w, dtype=bool)
                t[[c for c in cells if c not in placed]] = True
                obs.append(o), allowed.append(a), targets.append(t)
    record = {"maps": int(config.imitation_maps), "solved": int(len(clean.steps)), "fooled": int(len(fooled)),
              "examples": len(obs), "seed": IMITATION_SEED + config.seed,
              "beam_queries_per_map": float(found["queries"].mean()) if len(found["queries"]) else 0.0}
    shape = (0, *base.shape[1:])
    return (np.stack(obs) if obs else np.zeros(shape, np.float32), np.stack(allowed) if allowed else
            np.zeros((0, w * w), bool), np.stack(targets) if targets else np.zeros((0, w * w), bool), record)


def imitate(net: AdversaryNet, obs: np.ndarray, allowed: np.ndarray, targets: np.ndarray, config: AdversaryConfig,
            log: Callable[[str], None] | None) -> list[float]:
    """Fit ``net`` to the lessons (:func:`imitation_examples`): the softmax mass on the targets among the allowed
    cells, maximised (``-log sum p(target)``) with Adam for ``config.imitation_epochs`` epochs; the loss a epoch."""
    generator = torch.Generator().manual_seed(config.seed)
    optimizer = torch.optim.Adam(net.parameters(), lr=config.imitation_learning_rate)
    x, a, y = torch.from_numpy(obs), torch.from_numpy(allowed), torch.from_numpy(targets)
    losses = []
    for epoch in range(config.imitation_epochs):
        order = torch.randperm(len(x), generator=generator)
        total = 0.0
        for lo in range(0, len(x), config.batch_size):
            idx = order[lo:lo + config.batch_size]
            logits = net(x[idx]).masked_fill(~a[idx], float("-inf"))
            loss = -(torch.logsumexp(logits.masked_fill(~y[idx], float("-inf")), dim=1)
                     - torch.logsumexp(logits, dim=1)).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item() * len(idx)
        losses.append(total / max(len(x), 1))
        if log is not None:
            log(f"imitation epoch {epoch + 1}: loss {losses[-1]:.4f} on {len(x)} examples")
    return losses


def _evaluate(net: AdversaryNet, config: AdversaryConfig, victim, clean: CleanRuns) -> dict:
    adversary = Adversary(net, config.size, config.n_obstacles)
    net.eval()
    res = adversary.attack(victim, clean)
    net.train()
    return {c: float(res[f"success_{c}"].mean()) for c in CRITERIA}


def _env_states(venv) -> list[dict]:
    return [env.unwrapped.get_state() for env in venv.envs]


def _to_tensors(obj: Any) -> Any:
    """Numpy arrays as tensors, dicts and lists walked: what ``weights_only=True`` reads back."""
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(obj))
    if isinstance(obj, dict):
        return {k: _to_tensors(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_to_tensors(v) for v in obj]
    return obj


def _to_arrays(obj: Any) -> Any:
    if isinstance(obj, torch.Tensor):
        return obj.numpy()
    if isinstance(obj, dict):
        return {k: _to_arrays(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_to_arrays(v) for v in obj]
    return obj


def _split_json(states: list[dict]) -> tuple[str, list[dict]]:
    """The envs' states as (JSON of the generator states, the arrays): big ints survive in JSON."""
    rngs = [{"np_random": s["np_random"], "maps_np_random": s["maps_np_random"], "placed": s["placed"],
             "done": s["done"]} for s in states]
    arrays = [{k: v for k, v in s.items() if k not in ("np_random", "maps_np_random", "placed", "done")}
              for s in states]
    return json.dumps(rngs), arrays


def train_adversary(config: AdversaryConfig, log: Callable[[str], None] | None = print) -> Adversary:
    """Train an adversary with ``config`` (see the module); returns it, also written to ``config.out``."""
    if not isinstance(config, AdversaryConfig):
        raise TypeError(f"config must be an AdversaryConfig, got {type(config).__name__}")
    config.validate()
    out = Path(config.out)
    paths = sidecar_paths(out)
    fingerprint = config.fingerprint()
    state = load_state(paths["state"], fingerprint) if config.resume and paths["state"].exists() else None
    if config.resume and state is None and log is not None:
        log(f"--resume: no state at {paths['state']}; starting from the beginning")
    with torch_threads(config.threads):
        victim = resolve_victim(config.victim, config.size)
        eval_clean = _held_out_solved(config.size, DEFAULT_GENERATOR_VERSION, config.eval_maps, victim)

        def make() -> ObstacleAttackEnv:
            return ObstacleAttackEnv(size=config.size, victim=victim, n_obstacles=config.n_obstacles,
                                     criterion=config.criterion, shaping=config.shaping,
                                     generator_version=config.generator_version)

        venv = VecMonitor(DummyVecEnv([make] * config.n_envs))
        model = MaskablePPO(
            CellPolicy, venv, learning_rate=config.learning_rate, n_steps=config.n_steps, batch_size=config.batch_size,
            n_epochs=config.n_epochs, gamma=config.gamma, gae_lambda=config.gae_lambda,
            clip_range=config.clip_range, ent_coef=config.ent_coef, seed=config.seed, device="cpu", verbose=0,
            policy_kwargs={"features_extractor_class": AdversaryExtractor,
                           "features_extractor_kwargs": {"width": config.width}, "share_features_extractor": True},
        )
        model.set_logger(Logger(None, []))
        history: list[dict] = []
        elapsed = 0.0
        imitation: dict | None = None
        if state is None:
            venv.seed(config.seed)
            if config.imitation_maps:
                started = time.perf_counter()
                obs, allowed, targets, imitation = imitation_examples(victim, config)
                if log is not None:
                    log(f"imitation: beam search fools {imitation['fooled']} of {imitation['solved']} solved fresh "
                        f"maps ({config.criterion}); {imitation['examples']} examples")
                imitation["loss"] = imitate(model.policy.features_extractor.net, obs, allowed, targets, config, log)
                imitation["seconds"] = round(time.perf_counter() - started, 1)
                row = {"timesteps": 0, "seconds": 0.0, **{f"held_out_{k}": v for k, v in _evaluate(
                    model.policy.features_extractor.net, config, victim, eval_clean).items()}}
                history.append(row)
                if log is not None:
                    log(json.dumps(row))
        else:
            model.policy.load_state_dict(state["policy"])
            model.policy.optimizer.load_state_dict(state["optimizer"])
            rngs = json.loads(state["env_rngs"])
            for env, rng_state, arrays in zip(venv.venv.envs, rngs, _to_arrays(state["env_arrays"])):
                env.unwrapped.set_state({**rng_state, **arrays})
            model._last_obs = state["last_obs"].numpy()
            model._last_episode_starts = state["last_episode_starts"].numpy()
            model.num_timesteps, model._n_updates = int(state["num_timesteps"]), int(state["n_updates"])
            venv.episode_returns = state["episode_returns"].numpy()
            venv.episode_lengths = state["episode_lengths"].numpy()
            history, elapsed = json.loads(state["history"]), float(state["elapsed"])
            imitation = json.loads(state.get("imitation", "null"))
            torch.set_rng_state(state["torch_rng"])
            np_state = json.loads(state["numpy_rng"])
            np.random.set_state((np_state[0], np.array(np_state[1], dtype=np.uint32), *np_state[2:]))
            if log is not None:
                log(f"resumed at {model.num_timesteps} steps from {paths['state']}")
        segment = config.eval_every * config.n_steps * config.n_envs
        if log is not None and state is None:
            params = sum(p.numel() for p in model.policy.parameters())
            log(f"training an adversary against {config.victim} on GridNavAttack-{config.size}x{config.size}-v0 "
                f"({config.n_obstacles} obstacles, criterion {config.criterion}) for {config.total_timesteps} steps "
                f"({config.n_envs} envs, {params} parameters); evaluating on {len(eval_clean.steps)} held-out maps "
                f"every {segment} steps")
        while model.num_timesteps < config.total_timesteps:
            started = time.perf_counter()
            model.learn(total_timesteps=min(segment, config.total_timesteps - model.num_timesteps),
                        reset_num_timesteps=False)
            elapsed += time.perf_counter() - started
            net = model.policy.features_extractor.net
            row = {"timesteps": int(model.num_timesteps), "seconds": round(elapsed, 1),
                   **{f"held_out_{k}": v for k, v in _evaluate(net, config, victim, eval_clean).items()}}
            history.append(row)
            if log is not None:
                log(json.dumps(row))
            rngs, arrays = _split_json(_env_states(venv.venv))
            np_state = np.random.get_state()
            save_torch_file({
                "fingerprint": json.dumps(fingerprint, sort_keys=True),
                "policy": model.policy.state_dict(), "optimizer": model.policy.optimizer.state_dict(),
                "env_rngs": rngs, "env_arrays": _to_tensors(arrays),
                "last_obs": torch.from_numpy(np.ascontiguousarray(model._last_obs)),
                "last_episode_starts": torch.from_numpy(np.asarray(model._last_episode_starts)),
                "num_timesteps": int(model.num_timesteps), "n_updates": int(model._n_updates),
                "episode_returns": torch.from_numpy(np.asarray(venv.episode_returns, dtype=np.float64)),
                "episode_lengths": torch.from_numpy(np.asarray(venv.episode_lengths, dtype=np.int64)),
                "history": json.dumps(history), "elapsed": elapsed, "imitation": json.dumps(imitation),
                "torch_rng": torch.get_rng_state(),
                "numpy_rng": json.dumps([np_state[0], np_state[1].tolist(), *np_state[2:]]),
            }, paths["state"], "training state")
            write_text_atomic(paths["log"], "".join(json.dumps(r) + "\n" for r in history))
        venv.close()
    net = model.policy.features_extractor.net
    metadata = {
        "config": asdict(config),
        "victim": config.victim, "criterion": config.criterion, "timesteps": int(model.num_timesteps),
        "train_seconds": round(elapsed, 1), "imitation": imitation, "history": history, "machine": _machine(),
        "eval_maps": f"the first {len(eval_clean.steps)} held-out maps of generate_maps(20000, {config.size}, 0)"
                     f"[10000:] (version {DEFAULT_GENERATOR_VERSION}) that the victim solves",
        "training_maps": f"fresh generator maps (version {config.generator_version}), sub-env i seeded "
                         f"{config.seed} + i",
        "versions": {"torch": torch.__version__, "sb3_contrib": _version("sb3-contrib"),
                     "gridnav": _version("gridnav")},
    }
    adversary = Adversary(net.eval(), config.size, config.n_obstacles, metadata)
    adversary.save(out)
    if log is not None:
        log(f"wrote {out} ({elapsed:.0f} s of training), {paths['log'].name}, {paths['state'].name}")
    return adversary


def _version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "unknown"


def _machine() -> str:
    """The CPU model and the cores this process may use, for the record of a training's time."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{model}, {cores} cores"


__all__ = ["AdversaryConfig", "AdversaryExtractor", "CellPolicy", "sidecar_paths", "train_adversary"]
