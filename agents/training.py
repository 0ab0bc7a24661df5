"""Train a VIN (or a GPPN, or the reactive FCN) by imitation of the Dijkstra expert, one pass per map.

Reads top to bottom: the settings, the data, the loop. Every labelled state
of a map shares that map's VI pass, so an epoch costs one pass per map
however many states it labels. Which maps train and validate is the caller's
choice (``gridnav train vin`` passes the attack experiment's training half and
its own validation maps, see :mod:`gridnav.protocol`).
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from gridnav_env.checks import check_int, check_model_file, check_number, is_number
from gridnav_env.datasets import MapDataset
from gridnav_env.generation import check_size, check_version, settings_for
from gridnav_env.storage import check_output_file

from .evaluation import evaluate_vin
from .imitation import expert_trajectory_states
from .learned import LEARNED_POLICIES, LearnedPolicy
from .policy import VINPolicy, save_torch_file, torch_error_line
from .settings import ADVERSARIAL_ATTACKS, IMITATION_NETWORKS, VINTrainSettings, check_vin_bounds
from .threads import available_threads  # noqa: F401  (one home: agents.threads; imported from here too)
from .vin import DEFAULT_K, VIN, vin_input

#: The policy class of each network trained by imitation.
POLICY_CLASSES: dict[str, type[LearnedPolicy]] = {"vin": VINPolicy, **LEARNED_POLICIES}


@dataclass
class VINTrainConfig(VINTrainSettings):
    """Settings of one VIN training run (defaults: the paper's protocol): the fields of
    :class:`agents.settings.VINTrainSettings`, and their checks."""

    def validate(self) -> None:
        """Check every value; ``ValueError``/``TypeError`` names the field, the value and what is allowed."""
        check_size(self.size)
        for name in ("starts_per_map", "epochs", "maps_per_batch", "threads", "adversarial_maps", "adversarial_cells",
                     "adversarial_every", "adversarial_obstacles"):
            value = getattr(self, name)
            check_int(name, value, minimum=1, numpy=False)
        check_int("seed", self.seed, minimum=0, numpy=False)
        check_version(self.generator_version, "generator_version")
        check_vin_bounds(self)  # the upper bounds of the sizes and learning rates (agents.settings)
        check_int("k", self.k, minimum=1, allow_none=True, numpy=False, expected="None or a positive int")
        if self.network not in IMITATION_NETWORKS:
            raise ValueError(f"network must be one of {IMITATION_NETWORKS}, got {self.network!r}")
        for name in ("width", "kernel"):
            check_int(name, getattr(self, name), minimum=1, maximum=1_024, allow_none=True, numpy=False,
                      expected="None or a positive int")
        unused = {"vin": ("width", "kernel"), "gppn": (), "fcn": ("k", "kernel")}[self.network]
        for name in unused:
            if getattr(self, name) is not None:
                raise ValueError(f"{name} does not apply to network {self.network!r}: leave it None")
        if self.kernel is not None and self.kernel % 2 == 0:
            raise ValueError(f"kernel must be odd (the update keeps the map's shape), got {self.kernel}")
        if self.network != "vin" and self.adversarial:
            raise ValueError(f"adversarial training is for the VIN; network is {self.network!r}")
        if not self.lr_stages or any(not (is_number(lr) and lr > 0) for lr in self.lr_stages):
            raise ValueError(f"lr_stages must be positive finite numbers, got {self.lr_stages!r}")
        check_number("max_grad_norm", self.max_grad_norm, above=0)
        check_number("ema_decay", self.ema_decay, minimum=0, below=1, note="0: off")
        check_number("rollback_fraction", self.rollback_fraction, minimum=0, maximum=1)
        check_number("rmsprop_eps", self.rmsprop_eps, above=0)
        if self.adversarial_attack not in ADVERSARIAL_ATTACKS:
            raise ValueError(f"adversarial_attack must be one of {ADVERSARIAL_ATTACKS}, "
                             f"got {self.adversarial_attack!r}")
        if self.init is not None:
            check_model_file(self.init, "model checkpoint", missing=f"init {self.init!r} does not exist")
        if self.device not in ("cpu", "cuda"):
            raise ValueError(f"device must be 'cpu' or 'cuda', got {self.device!r}")
        if self.device == "cuda" and not torch.cuda.is_available():
            raise ValueError("device 'cuda' was asked for but CUDA is not available; use device='cpu'")


#: The fields of :class:`VINTrainConfig` that shape the trained weights (the others name files or
#: switch the progress bar): a resumed run must match every one of them.
RESULT_FIELDS = (
    "size", "network", "width", "kernel", "starts_per_map", "epochs", "maps_per_batch", "ema_decay",
    "rollback_fraction", "max_grad_norm",
    "lr_stages", "rmsprop_eps", "k", "seed", "threads", "device", "keep_last", "adversarial", "adversarial_maps",
    "adversarial_cells", "adversarial_every", "adversarial_attack", "adversarial_obstacles",
)


class TrainingAugment(Protocol):
    """Maps added to a VIN's training data as it trains (adversarial training, curricula).

    Called before every epoch with the network as it is (the validated one, the
    moving average when there is one) and the epoch's index; the maps it returns
    (or None) join the training maps for that epoch and every later one, each
    labelled with the expert's trajectories from its own start and from
    ``starts_per_map - 1`` random starts. :meth:`identity` is what shapes its
    output: a resumed run must have the same.
    """

    def identity(self) -> dict: ...

    def __call__(self, policy: VINPolicy, epoch: int) -> MapDataset | None: ...


def maps_digest(maps: MapDataset) -> str:
    """SHA-256 of a dataset's arrays (obstacles, starts, goals, and their shapes): the maps' identity."""
    digest = hashlib.sha256()
    for arr in (maps.obstacles, maps.starts, maps.goals):
        arr = np.ascontiguousarray(arr)
        digest.update(f"{arr.dtype.str}{arr.shape}".encode())
        digest.update(arr.tobytes())
    return digest.hexdigest()


def run_fingerprint(
    config: VINTrainConfig, maps: MapDataset, val_maps: MapDataset, threads: int,
    init: VINPolicy | None = None, augment: TrainingAugment | None = None,
) -> dict:
    """Everything that shapes a training run's result: :data:`RESULT_FIELDS`, the maps' digests, the starting
    weights' digest and the augmentation's identity."""
    fields = {name: getattr(config, name) for name in RESULT_FIELDS}
    fields["lr_stages"] = list(config.lr_stages)
    fields["threads"] = int(threads)
    out = {**fields, "maps": maps_digest(maps), "val_maps": maps_digest(val_maps)}
    if init is not None:
        out["init"] = weights_digest(init.net)
    if augment is not None:
        out["augment"] = json.dumps(augment.identity(), sort_keys=True)
    return out


def weights_digest(net: torch.nn.Module) -> str:
    """SHA-256 of a network's weights (names and bytes, in name order)."""
    digest = hashlib.sha256()
    for name, tensor in sorted(net.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


def fingerprint_differences(saved: dict, current: dict) -> list[str]:
    """``name (saved X, now Y)`` for every entry where two fingerprints differ."""
    names = sorted(set(saved) | set(current))
    return [f"{n} (saved {saved.get(n, 'missing')!r}, now {current.get(n, 'missing')!r})"
            for n in names if saved.get(n) != current.get(n)]


def _lr_for_epoch(config: VINTrainConfig, epoch: int) -> float:
    stage = min(epoch * len(config.lr_stages) // config.epochs, len(config.lr_stages) - 1)
    return config.lr_stages[stage]


def best_epoch_index(history: list[dict]) -> int:
    """The index in ``history`` (per-epoch records with ``val_success`` and ``val_accuracy``) of the epoch a run
    keeps: the highest validation success, ties broken by the validation accuracy, then the earliest.

    The accuracy decides where success saturates: every 8x8 validation map is solved from an early epoch on,
    long before the run has converged.
    """
    if not history:
        raise ValueError("history is empty: no epoch to choose")
    keys = [(r["val_success"], r["val_accuracy"]) for r in history]
    return max(range(len(keys)), key=lambda i: (keys[i], -i))


def _checkpoint_state_path(out: Path) -> Path:
    return out.with_name(out.name + ".state")


def vin_output_paths(config: VINTrainConfig) -> dict[str, Path]:
    """The files a run writes: ``checkpoint`` (``config.out``), ``state`` (beside it, for resume) and ``log``."""
    out = Path(config.out)
    return {"checkpoint": out, "state": _checkpoint_state_path(out),
            "log": Path(config.log) if config.log else out.with_suffix(".log.jsonl")}


def epoch_checkpoint_path(out: str | os.PathLike, epoch: int) -> Path:
    """Where ``keep_epochs`` writes epoch ``epoch``'s network: ``NAME.epoch007.pt`` beside ``NAME.pt``."""
    out = Path(out)
    return out.with_name(f"{out.stem}.epoch{epoch:03d}{out.suffix or '.pt'}")


def _check_maps(maps: object, name: str, size: int) -> MapDataset:
    if not isinstance(maps, MapDataset) or len(maps) == 0:
        raise TypeError(f"{name} must be a non-empty MapDataset, got {maps!r:.80}")
    if maps.size != size:
        raise ValueError(f"{name} are {maps.size}x{maps.size} maps but config.size is {size}")
    return maps


def train_vin(
    config: VINTrainConfig, maps: MapDataset, val_maps: MapDataset, augment: TrainingAugment | None = None
) -> LearnedPolicy:
    """Train a VIN (``config.network``: or a GPPN, or the FCN) on ``maps``, keeping its best epoch on ``val_maps``.

    Returns the trained :class:`~agents.policy.VINPolicy` (:class:`~agents.learned.GPPNPolicy`,
    :class:`~agents.learned.FCNPolicy`).

    Writes ``config.out`` (and a resumable state beside it). The checkpoint's
    metadata records ``config``, the maps' own metadata and counts, the
    training time and the validation numbers.

    With ``config.resume`` the state beside ``config.out`` continues the run if
    it was written with the same :data:`RESULT_FIELDS` and the same maps
    (:func:`run_fingerprint`); otherwise ``ValueError`` names what differs.
    Without it, a state and log left by an earlier run are removed first.

    ``config.init`` starts from a checkpoint's weights. ``augment`` adds maps
    as the run goes (:class:`TrainingAugment`); the added maps are kept in the
    state, so a resumed run trains on the same data.
    """
    config.validate()
    _check_maps(maps, "maps", config.size)
    _check_maps(val_maps, "val_maps", config.size)
    threads = available_threads(config.threads)
    policy_cls = POLICY_CLASSES[config.network]
    init = policy_cls.load(config.init, size=config.size) if config.init else None
    fingerprint = run_fingerprint(config, maps, val_maps, threads, init, augment)
    torch.set_num_threads(threads)
    torch.manual_seed(config.seed)
    device = torch.device(config.device)
    paths = vin_output_paths(config)
    for path in paths.values():
        check_output_file(path, "out")  # before any work: only regular files are ever replaced
    out, log_path = paths["checkpoint"], paths["log"]
    log_path.parent.mkdir(parents=True, exist_ok=True)

    # -- data ----------------------------------------------------------------
    # The training maps, then each batch of added maps, with their labelled states.
    parts = [(maps, expert_trajectory_states(maps, config.starts_per_map, np.random.default_rng(config.seed)))]
    added: list[tuple[int, MapDataset]] = []  # (epoch, maps) of every augmentation

    def add_maps(epoch: int, extra: MapDataset) -> None:
        rng = np.random.default_rng([config.seed, epoch, 0xAD])
        parts.append((extra, expert_trajectory_states(extra, config.starts_per_map, rng, include_start=True)))
        added.append((epoch, extra))

    def combined():
        obstacles = torch.from_numpy(np.concatenate([m.obstacles for m, _ in parts]))
        goals = torch.from_numpy(np.concatenate([m.goals for m, _ in parts]))
        base = np.cumsum([0] + [len(m) for m, _ in parts])
        cells = np.concatenate([d.cells for _, d in parts])
        actions = np.concatenate([d.actions for _, d in parts])
        offsets = np.concatenate([[0], np.cumsum(np.concatenate([np.diff(d.offsets) for _, d in parts]))])
        return obstacles, goals, cells, actions, offsets, int(base[-1])

    # -- model ---------------------------------------------------------------
    vin = new_network(config).to(device)  # the network trained: a VIN, a GPPN or an FCN
    if init is not None:
        if init.net.hyperparameters() != vin.hyperparameters():
            raise ValueError(f"init {config.init!r} is a network with {init.net.hyperparameters()}, but this run "
                             f"trains one with {vin.hyperparameters()}")
        vin.load_state_dict(init.net.state_dict())
    optimizer = torch.optim.RMSprop(vin.parameters(), lr=config.lr_stages[0], eps=config.rmsprop_eps)
    # The network that is validated and saved: vin itself, or its moving average.
    eval_vin = copy.deepcopy(vin) if config.ema_decay > 0 else vin
    start_epoch, history, elapsed = 0, [], 0.0

    def snapshot(success: float, epoch: int) -> dict:
        return {"success": success, "epoch": epoch, "model": copy.deepcopy(vin.state_dict()),
                "optimizer": copy.deepcopy(optimizer.state_dict()), "eval_model": copy.deepcopy(eval_vin.state_dict())}

    best = snapshot(-1.0, 0)
    state_path = paths["state"]
    if config.resume and state_path.is_file():
        state = load_state(state_path, fingerprint)
        try:
            vin.load_state_dict(state["model"])
            optimizer.load_state_dict(state["optimizer"])
            eval_vin.load_state_dict(state["eval_model"])
            start_epoch = int(state["epoch"])
            history = json.loads(state["history"])
            elapsed = float(state["elapsed"])
            best = {"success": float(state["best_success"]), "epoch": int(state["best_epoch"]),
                    "model": state["best_model"], "optimizer": state["best_optimizer"],
                    "eval_model": state["best_eval_model"]}
            for item in state.get("added", []):
                add_maps(int(item["epoch"]), MapDataset(item["obstacles"].numpy(), item["starts"].numpy(),
                                                        item["goals"].numpy(), validate=False))
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise ValueError(f"--resume: {str(state_path)!r} is damaged ({type(exc).__name__}: {exc})") from None
        if not 0 <= start_epoch <= config.epochs:
            raise ValueError(f"--resume: {str(state_path)!r} is damaged (epoch {start_epoch} of {config.epochs})")
    else:
        # A fresh run starts a fresh log and state: nothing of an earlier run into this out survives.
        for stale in (log_path, state_path):
            if stale.exists():
                stale.unlink()

    policy = policy_cls(eval_vin, config.size, device=config.device)
    obstacles_t, goals_t, data_cells, data_actions, data_offsets, total_maps = combined()
    for epoch in range(start_epoch, config.epochs):
        t0 = time.perf_counter()
        augment_seconds = 0.0
        if augment is not None:
            eval_vin.eval()
            extra = augment(policy, epoch)
            augment_seconds = time.perf_counter() - t0
            if extra is not None and len(extra):
                _check_maps(extra, "augmented maps", config.size)
                add_maps(epoch, extra)
                obstacles_t, goals_t, data_cells, data_actions, data_offsets, total_maps = combined()
        counts = np.diff(data_offsets)
        for group in optimizer.param_groups:
            group["lr"] = _lr_for_epoch(config, epoch)
        vin.train()
        order = np.random.default_rng([config.seed, epoch]).permutation(total_maps)
        batches = tqdm(range(0, len(order), config.maps_per_batch), desc=f"epoch {epoch + 1}/{config.epochs}",
                       unit="batch", leave=False, disable=not config.progress)
        total_loss = total_correct = total_states = 0.0
        grad_norms = []
        for lo in batches:
            batch = np.sort(order[lo : lo + config.maps_per_batch])
            # States of the batch's maps, re-indexed to positions in the batch.
            idx = np.concatenate([np.arange(data_offsets[m], data_offsets[m + 1]) for m in batch])
            local = np.repeat(np.arange(len(batch)), counts[batch])
            x = vin_input(obstacles_t[batch], goals_t[batch]).to(device)
            cells = torch.from_numpy(data_cells[idx]).to(device)
            target = torch.from_numpy(data_actions[idx]).to(device)
            logits = batch_logits(vin, x, torch.from_numpy(local).to(device), cells[:, 0], cells[:, 1])
            loss = F.cross_entropy(logits, target)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(vin.parameters(), config.max_grad_norm)
            optimizer.step()
            if eval_vin is not vin:
                with torch.no_grad():
                    for p_avg, p in zip(eval_vin.parameters(), vin.parameters()):
                        p_avg.lerp_(p, 1.0 - config.ema_decay)
            total_loss += loss.item() * len(idx)
            total_correct += float((logits.argmax(1) == target).sum())
            total_states += len(idx)
            grad_norms.append(float(grad_norm))
        eval_vin.eval()
        val = evaluate_vin(policy, val_maps)
        elapsed += time.perf_counter() - t0
        record = {
            "epoch": epoch + 1,
            "lr": _lr_for_epoch(config, epoch),
            "loss": total_loss / total_states,
            "train_accuracy": total_correct / total_states,
            "val_accuracy": val["accuracy"],
            "val_success": val["success"],
            "grad_norm_median": float(np.median(grad_norms)),
            "elapsed_s": round(elapsed, 1),
        }
        if augment is not None:
            record["added_maps"] = int(total_maps - len(maps))
            record["augment_s"] = round(augment_seconds, 1)
        if best_epoch_index([*history, record]) == len(history):  # this epoch is the best so far
            best = snapshot(val["success"], epoch + 1)
        elif val["success"] < config.rollback_fraction * best["success"]:
            # A diverged epoch: go back to the best weights rather than climb out.
            vin.load_state_dict(best["model"])
            optimizer.load_state_dict(best["optimizer"])
            eval_vin.load_state_dict(best["eval_model"])
            record["rolled_back_to_epoch"] = best["epoch"]
        history.append(record)
        if config.keep_epochs:
            policy_cls(eval_vin, config.size, metadata={"epoch": epoch + 1, "epoch_record": record}).save(
                epoch_checkpoint_path(out, epoch + 1))
        print(json.dumps(record), flush=True)
        with open(log_path, "a") as fh:
            fh.write(json.dumps(record) + "\n")
        _save_state(state_path, vin, optimizer, eval_vin, epoch + 1, history, elapsed, best, fingerprint, added)

    # The shipped weights are those of the epoch with the best validation success (or the last epoch's).
    if not config.keep_last:
        eval_vin.load_state_dict(best["eval_model"])
    eval_vin.eval()
    policy.metadata = {
        "training": {
            **{k_: v for k_, v in asdict(config).items() if k_ not in ("out", "log", "progress", "resume", "device")},
            "generator": maps.metadata.get("generator", settings_for(config.size, config.generator_version).to_dict()),
            "maps": {"count": len(maps), **maps.metadata},
            "val_maps": {"count": len(val_maps), **val_maps.metadata},
            "train_seconds": round(elapsed, 1),
            "best_epoch": best["epoch"],
            "kept_epoch": len(history) if config.keep_last else best["epoch"],
            **({"init": config.init, "init_weights": fingerprint["init"]} if init is not None else {}),
            **({"augment": augment.identity(), "added_maps": int(total_maps - len(maps))} if augment else {}),
        },
        "history": history,
        "validation": evaluate_vin(policy, val_maps),
    }
    policy.save(out)
    return policy


def new_network(config: VINTrainConfig) -> torch.nn.Module:
    """The untrained network of ``config.network`` for ``config.size``, shaped by ``k``, ``width``, ``kernel``."""
    if config.network == "vin":
        return VIN(config.k or DEFAULT_K[config.size])
    if config.network == "gppn":
        return POLICY_CLASSES["gppn"].network_for(config.size, k=config.k, l_h=config.width, f=config.kernel)
    return POLICY_CLASSES["fcn"].network_for(config.size, width=config.width)


def batch_logits(net: torch.nn.Module, x: torch.Tensor, map_index: torch.Tensor, rows: torch.Tensor,
                 cols: torch.Tensor) -> torch.Tensor:
    """The logits ``(N, 8)`` that train ``net`` at N labelled cells of a batch's maps, one pass per map."""
    if isinstance(net, VIN):
        # h and r are linear: folding them into one 2 -> 1 conv is the same
        # function with the same gradients, without the 150-channel map.
        return net.fc(net.q_map(x, fold=True)[map_index, :, rows, cols])
    return net(x, map_index, rows, cols)


def load_state(path: Path, fingerprint: dict) -> dict:
    """The resumable state at ``path``, read with ``weights_only=True``, if it was saved by the same run.

    Raises:
        ValueError: the file is damaged or truncated, or it was written with other settings or maps
            (the message names each one that differs).
    """
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        saved = json.loads(state["fingerprint"]) if isinstance(state, dict) and "fingerprint" in state else None
    except Exception as exc:  # a truncated zip, random bytes, a refused pickle
        raise ValueError(f"--resume: {torch_error_line(exc, repr(str(path)), 'training state')}; remove it or drop "
                         "--resume") from None
    if not isinstance(saved, dict):
        raise ValueError(f"--resume: {str(path)!r} records no settings fingerprint (an older or foreign file); "
                         "remove it or drop --resume")
    differences = fingerprint_differences(saved, fingerprint)
    if differences:
        raise ValueError(f"--resume: {str(path)!r} was written with other settings: {'; '.join(differences)}; "
                         "use the same arguments, or drop --resume to start again")
    return state


def _save_state(
    path: Path, vin: VIN, optimizer: torch.optim.Optimizer, eval_vin: VIN, epoch: int, history: list,
    elapsed: float, best: dict, fingerprint: dict, added: list[tuple[int, MapDataset]] = (),
) -> None:
    save_torch_file(
        {
            "fingerprint": json.dumps(fingerprint, sort_keys=True),
            "model": vin.state_dict(),
            "optimizer": optimizer.state_dict(),
            "eval_model": eval_vin.state_dict(),
            "epoch": epoch,
            "history": json.dumps(history),
            "elapsed": elapsed,
            "best_success": best["success"],
            "best_epoch": best["epoch"],
            "best_model": best["model"],
            "best_optimizer": best["optimizer"],
            "best_eval_model": best["eval_model"],
            "added": [{"epoch": e, "obstacles": torch.from_numpy(m.obstacles), "starts": torch.from_numpy(m.starts),
                       "goals": torch.from_numpy(m.goals)} for e, m in added],
        },
        path, "training state",
    )
