"""Stable-Baselines3 model files: PPO, A2C and DQN zips loaded without unpickling anything from them.

An SB3 zip holds the weights (``policy.pth``, ``policy.optimizer.pth``, ``pytorch_variables.pth``, which SB3
reads with ``torch.load(weights_only=True)``) and ``data``, a JSON record of the model's attributes. An
attribute JSON cannot hold (a class, a space, a schedule, an array) is stored as a cloudpickle blob,
``{":type:": "<class ...>", ":serialized:": BASE64, ...}``, with the attribute's own plain fields beside it
(the ``__module__`` and methods of a class, the numbers of a schedule, the shape and dtype of a space).
SB3's own ``load`` unpickles the blobs, which runs whatever code a file carries. :func:`load_baseline_file`
hands SB3 an object for every blob instead (its ``custom_objects``), each rebuilt from an explicit allowlist:

* from the plain fields beside the blob: the policy class (the algorithm's ``MlpPolicy``, ``CnnPolicy`` or
  ``MultiInputPolicy``, :data:`POLICY_CLASSES`), the rollout or replay buffer class (:data:`BUFFER_CLASSES`),
  the observation and action spaces, and the schedules (SB3's ``ConstantSchedule``, ``LinearSchedule`` and
  ``FloatSchedule``, rl-zoo3's ``SimpleLinearSchedule``);
* by reading the blob with :func:`restricted_loads`, which resolves only allowlisted names and refuses every
  pickle instruction that would call one: ``policy_kwargs`` (plain values and the classes of
  :data:`POLICY_KWARGS_CLASSES`: torch activations, SB3's features extractors and gridnav's ``GridNavCNN``,
  torch optimizers), and DQN's ``train_freq`` (SB3's ``TrainFreq``, whose named tuple and enum are the only
  things it may call).

What acting does not need is replaced, never read: the state of an interrupted rollout, the episode
statistics, and a schedule given as something else (a function, such as the closures of SB3's docs): the
learning rate becomes the constant the model's optimizer last used, PPO's clip range SB3's default (0.2) and
its value-function clip range None.
Anything else is refused with :class:`UnsafeModelError`: a pickled field these algorithms do not save, a
class outside the allowlist, a zip member SB3 does not write.

>>> from stable_baselines3 import PPO
>>> from stable_baselines3.common.env_util import make_vec_env
>>> import gridnav_env, tempfile, os
>>> model = PPO("MlpPolicy", make_vec_env("GridNav-8x8-v1", n_envs=1), n_steps=32, batch_size=32)
>>> path = os.path.join(tempfile.mkdtemp(), "m.zip")
>>> model.save(path)
>>> type(load_baseline_file("ppo", path, size=8).policy).__name__
'ActorCriticPolicy'
"""

from __future__ import annotations

import base64
import binascii
import inspect
import io
import json
import pickle
import pickletools
import re
import warnings
import zipfile
from collections import deque
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import A2C, DQN, PPO
from stable_baselines3.common import buffers, policies, torch_layers
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.sb2_compat.rmsprop_tf_like import RMSpropTFLike
from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit
from stable_baselines3.common.utils import ConstantSchedule, LinearSchedule
from stable_baselines3.dqn import policies as dqn_policies
from torch import nn

from gridnav_env.checks import is_int, is_number
from gridnav_env.generation import check_size
from gridnav_env.storage import atomic_path

from .features import GridNavCNN
from .learned import check_weights
from .policy import torch_error_line
from .registry import check_model_file

#: The algorithms whose zips load, by the names files and victims use (``"ppo:PATH"``...).
LOADABLE_ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "a2c": A2C, "dqn": DQN}

_ACTOR_CRITIC = (policies.ActorCriticPolicy, policies.ActorCriticCnnPolicy, policies.MultiInputActorCriticPolicy)

#: The policy classes a zip may hold, by algorithm: SB3's ``MlpPolicy``, ``CnnPolicy`` and ``MultiInputPolicy``.
POLICY_CLASSES: dict[str, tuple[type, ...]] = {
    "ppo": _ACTOR_CRITIC,
    "a2c": _ACTOR_CRITIC,
    "dqn": (dqn_policies.DQNPolicy, dqn_policies.CnnPolicy, dqn_policies.MultiInputPolicy),
}

#: The rollout (PPO, A2C) or replay (DQN) buffer classes a zip may name.
BUFFER_CLASSES: dict[str, tuple[type, ...]] = {
    "ppo": (buffers.RolloutBuffer, buffers.DictRolloutBuffer),
    "a2c": (buffers.RolloutBuffer, buffers.DictRolloutBuffer),
    "dqn": (buffers.ReplayBuffer, buffers.NStepReplayBuffer, buffers.DictReplayBuffer),
}

#: ``policy_kwargs["activation_fn"]``: torch's element-wise activations (built without arguments, as SB3 does).
ACTIVATIONS: tuple[type[nn.Module], ...] = (
    nn.Tanh, nn.ReLU, nn.ReLU6, nn.LeakyReLU, nn.PReLU, nn.RReLU, nn.ELU, nn.SELU, nn.CELU, nn.GELU, nn.SiLU,
    nn.Mish, nn.Sigmoid, nn.Hardtanh, nn.Hardswish, nn.Hardsigmoid, nn.Hardshrink, nn.LogSigmoid, nn.Softplus,
    nn.Softshrink, nn.Softsign, nn.Tanhshrink, nn.Identity,
)

#: ``policy_kwargs["features_extractor_class"]``: SB3's extractors and the package's own.
FEATURES_EXTRACTORS: tuple[type[nn.Module], ...] = (
    torch_layers.FlattenExtractor, torch_layers.NatureCNN, torch_layers.CombinedExtractor, GridNavCNN,
)

#: ``policy_kwargs["optimizer_class"]``: torch's first-order optimizers and SB3's ``RMSpropTFLike``.
OPTIMIZERS: tuple[type[torch.optim.Optimizer], ...] = (
    torch.optim.Adam, torch.optim.AdamW, torch.optim.Adamax, torch.optim.NAdam, torch.optim.RAdam,
    torch.optim.RMSprop, torch.optim.SGD, torch.optim.Adagrad, torch.optim.Adadelta, RMSpropTFLike,
)

#: Every class a zip's ``policy_kwargs`` may refer to.
POLICY_KWARGS_CLASSES: tuple[type, ...] = ACTIVATIONS + FEATURES_EXTRACTORS + OPTIMIZERS

_ROLES = {"activation_fn": ACTIVATIONS, "features_extractor_class": FEATURES_EXTRACTORS, "optimizer_class": OPTIMIZERS}

_COMMON_FIELDS = frozenset({
    "policy_class", "policy_kwargs", "observation_space", "action_space", "learning_rate", "lr_schedule",
    "_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer", "ep_success_buffer",
})

#: Fields of an SB3 zip that SB3 stores as cloudpickle blobs (``":serialized:"``) and that
#: :func:`load_baseline_file` rebuilds itself, by algorithm. A zip with any other pickled field is refused.
SERIALIZED_FIELDS: dict[str, frozenset[str]] = {
    "ppo": _COMMON_FIELDS | {"rollout_buffer_class", "clip_range", "clip_range_vf"},
    "a2c": _COMMON_FIELDS | {"rollout_buffer_class"},
    "dqn": _COMMON_FIELDS | {"replay_buffer_class", "train_freq", "exploration_schedule"},
}

_BUFFER_FIELD = {"ppo": "rollout_buffer_class", "a2c": "rollout_buffer_class", "dqn": "replay_buffer_class"}

#: Plain settings that only one algorithm's zips hold together (A2C's are PPO's too: PPO is tested first).
_SIGNATURE_FIELDS = {
    "dqn": ("target_update_interval", "exploration_fraction"),
    "ppo": ("n_epochs", "clip_range"),
    "a2c": ("n_steps", "gae_lambda"),
}

#: The members of an SB3 zip; ``*.pth`` are read by ``torch.load(weights_only=True)``.
_ZIP_MEMBERS = frozenset({"data", "pytorch_variables.pth", "policy.pth", "policy.optimizer.pth",
                          "_stable_baselines3_version", "system_info.txt"})

#: The largest (uncompressed) size of each member of an SB3 zip, checked in the zip's directory before anything
#: is read or inflated. ``data`` is JSON text of settings, 30-60 KB for GridNav's models: 64 MiB is a thousand times
#: that, while a 3 MB zip can declare 1.2 GB of whitespace there (2.8 GB of memory to parse). The ``.pth`` weights
#: are 0.7-1.5 MB here; 512 MiB holds networks hundreds of times wider. The two text notes are a few bytes.
MAX_ZIP_MEMBER_BYTES = {
    "data": 64 * 2**20,
    "pytorch_variables.pth": 512 * 2**20,
    "policy.pth": 512 * 2**20,
    "policy.optimizer.pth": 512 * 2**20,
    "_stable_baselines3_version": 2**20,
    "system_info.txt": 2**20,
}

#: Pickle instructions that push plain data (None, booleans, numbers, strings, bytes, lists, tuples, dicts,
#: sets), use the memo or the stack, or look a name up: a pickle made of these alone calls nothing.
_DATA_OPCODES = frozenset({
    "PROTO", "FRAME", "STOP", "MARK", "POP", "POP_MARK", "DUP", "MEMOIZE", "PUT", "BINPUT", "LONG_BINPUT", "GET",
    "BINGET", "LONG_BINGET", "NONE", "NEWTRUE", "NEWFALSE", "INT", "BININT", "BININT1", "BININT2", "LONG", "LONG1",
    "LONG4", "FLOAT", "BINFLOAT", "STRING", "BINSTRING", "SHORT_BINSTRING", "UNICODE", "BINUNICODE",
    "SHORT_BINUNICODE", "BINUNICODE8", "BINBYTES", "SHORT_BINBYTES", "BINBYTES8", "BYTEARRAY8", "EMPTY_LIST",
    "APPEND", "APPENDS", "LIST", "EMPTY_TUPLE", "TUPLE", "TUPLE1", "TUPLE2", "TUPLE3", "EMPTY_DICT", "DICT",
    "SETITEM", "SETITEMS", "EMPTY_SET", "ADDITEMS", "FROZENSET", "GLOBAL", "STACK_GLOBAL",
})

_METHOD_REPR = re.compile(r"<function (\w+)\.\w+ at 0x[0-9a-fA-F]+>")
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
#: Schedules by their ``repr`` (how ``FloatSchedule`` shows the schedule it wraps) and by their type and fields.
_SCHEDULE_REPRS: tuple[tuple[re.Pattern, Callable[..., Any]], ...] = (
    (re.compile(rf"ConstantSchedule\(val=({_NUMBER})\)"), ConstantSchedule),
    (re.compile(rf"LinearSchedule\(start=({_NUMBER}), end=({_NUMBER}), end_fraction=({_NUMBER})\)"), LinearSchedule),
    # rl-zoo3's "lin_X": X * progress_remaining, which is LinearSchedule(X, 0, 1).
    (re.compile(rf"SimpleLinearSchedule\(initial_value=({_NUMBER})\)"), lambda x: LinearSchedule(x, 0.0, 1.0)),
)
_SCHEDULE_TYPES: dict[str, tuple[tuple[str, ...], Callable[..., Any]]] = {
    "<class 'stable_baselines3.common.utils.ConstantSchedule'>": (("val",), ConstantSchedule),
    "<class 'stable_baselines3.common.utils.LinearSchedule'>": (("start", "end", "end_fraction"), LinearSchedule),
    "<class 'rl_zoo3.utils.SimpleLinearSchedule'>": (("initial_value",), lambda x: LinearSchedule(x, 0.0, 1.0)),
}
_FLOAT_SCHEDULE = "<class 'stable_baselines3.common.utils.FloatSchedule'>"


class UnsafeModelError(ValueError):
    """An SB3 zip holds content that only unpickling could read (which can run code); it was not loaded."""


class _AllowlistUnpickler(pickle.Unpickler):
    """An unpickler whose names resolve only to the objects of an allowlist."""

    def __init__(self, blob: bytes, names: Mapping[tuple[str, str], object], what: str) -> None:
        super().__init__(io.BytesIO(blob))
        self._names = names
        self._what = what

    def find_class(self, module: str, name: str) -> object:
        try:
            return self._names[(module, name)]
        except KeyError:
            allowed = ", ".join(sorted({getattr(obj, "__name__", str(obj)) for obj in self._names.values()}))
            raise UnsafeModelError(f"{self._what} refers to {module}.{name}, which is not allowed here; "
                                   f"allowed: {allowed}") from None


def restricted_loads(blob: bytes, names: Mapping[tuple[str, str], object], what: str = "the pickle",
                     calls: frozenset[str] = frozenset()) -> Any:
    """Unpickle ``blob`` resolving only ``names`` (``(module, qualname) -> object``), running no other code.

    Every instruction is checked before anything is read: only those that push plain data, use the memo or
    look a name up pass, and those named in ``calls`` (``"REDUCE"``, ``"NEWOBJ"``: they call what they find,
    so give them only ``names`` that are safe to call). Names outside ``names`` are refused as they are met.

    Raises:
        UnsafeModelError: an instruction or a name outside these (nothing of the pickle has run).
        ValueError: ``blob`` is not a complete pickle.
    """
    try:
        opcodes = {opcode.name for opcode, _, _ in pickletools.genops(blob)}
    except Exception as exc:  # genops raises ValueError and others on damaged data
        raise ValueError(f"{what} is not a readable pickle: {exc}") from None
    refused = sorted(opcodes - _DATA_OPCODES - calls)
    if refused:
        raise UnsafeModelError(f"{what} holds pickle instructions {refused} that build or call objects; "
                               "it was not read")
    try:
        return _AllowlistUnpickler(blob, names, what).load()
    except UnsafeModelError:
        raise
    except Exception as exc:
        raise ValueError(f"{what} is not a readable pickle: {type(exc).__name__}: {exc}") from None


def _names_of(classes: tuple[type, ...]) -> dict[tuple[str, str], type]:
    return {(cls.__module__, cls.__qualname__): cls for cls in classes}


def _is_serialized(value: object) -> bool:
    return isinstance(value, dict) and ":serialized:" in value


def _blob(value: dict, what: str) -> bytes:
    try:
        return base64.b64decode(str(value[":serialized:"]).encode(), validate=True)
    except (binascii.Error, ValueError) as exc:
        raise ValueError(f"{what} is not valid base64: {exc}") from None


def _int_list(value: object) -> list[int] | None:
    if isinstance(value, list) and value and all(is_int(v, numpy=False) and v > 0 for v in value):
        return value
    return None


def _class_from_hints(hints: dict, allowed: tuple[type, ...]) -> type | None:
    """The class of ``allowed`` that a pickled class's plain fields describe: its ``__module__`` and the
    owner of its methods (their reprs, ``<function Owner.method at 0x...>``); None if not exactly one."""
    owners = {m.group(1) for v in hints.values() if isinstance(v, str) and (m := _METHOD_REPR.fullmatch(v))}
    found = [cls for cls in allowed if cls.__module__ == hints.get("__module__") and cls.__qualname__ in owners]
    return found[0] if len(found) == 1 and len(owners) == 1 else None


def _described_class(hints: dict) -> str:
    owners = sorted({m.group(1) for v in hints.values() if isinstance(v, str) and (m := _METHOD_REPR.fullmatch(v))})
    return f"{hints.get('__module__')}.{'/'.join(owners) or '?'}"


def _schedule_from_repr(text: object) -> Any:
    if not isinstance(text, str):
        return None
    while text.startswith("FloatSchedule(") and text.endswith(")"):
        text = text[len("FloatSchedule("):-1]
    for pattern, make in _SCHEDULE_REPRS:
        match = pattern.fullmatch(text)
        if match:
            return make(*(float(g) for g in match.groups()))
    return None


def _schedule(value: object) -> Any:
    """The schedule a field holds, rebuilt from its plain fields (a constant: ``ConstantSchedule``);
    None where they do not say (a function, an unknown class)."""
    if is_number(value):
        return ConstantSchedule(float(value))
    if not _is_serialized(value):
        return None
    kind = value.get(":type:")
    if kind == _FLOAT_SCHEDULE:
        return _schedule_from_repr(value.get("value_schedule"))
    if kind in _SCHEDULE_TYPES:
        fields, make = _SCHEDULE_TYPES[kind]
        numbers = [value.get(name) for name in fields]
        return make(*(float(x) for x in numbers)) if all(is_number(x) for x in numbers) else None
    return None


def _default(kind: str, name: str) -> Any:
    """The default of ``name`` in the algorithm's constructor."""
    return inspect.signature(LOADABLE_ALGORITHMS[kind].__init__).parameters[name].default


def algorithm_of(data: Mapping[str, Any]) -> str | None:
    """The algorithm (``"ppo"``, ``"a2c"`` or ``"dqn"``) whose settings an SB3 zip's ``data`` holds, if one's."""
    for kind, fields in _SIGNATURE_FIELDS.items():
        if all(field in data for field in fields):
            return kind
    return None


def _spaces(data: dict, where: str) -> tuple[spaces.Box, spaces.Discrete]:
    """GridNav's observation and action spaces, from the zip's plain fields (refused unless they are GridNav's)."""
    obs = data.get("observation_space") if isinstance(data.get("observation_space"), dict) else {}
    shape = obs.get("_shape")
    if (obs.get(":type:") != "<class 'gymnasium.spaces.box.Box'>" or obs.get("dtype") != "uint8"
            or _int_list(shape) is None or len(shape) != 3 or shape[0] != 3 or shape[1] != shape[2]):
        raise ValueError(
            f"{where} is not a GridNav model: it acts on {obs.get(':type:', 'unknown')} observations of shape "
            f"{shape}; GridNav's are Box(0, 1, (3, size, size), uint8) with size 8, 16 or 28 (MlpPolicy and "
            "CnnPolicy models trained on them load; MultiInputPolicy needs Dict observations)"
        )
    size = check_size(shape[1])
    act = data.get("action_space") if isinstance(data.get("action_space"), dict) else {}
    if act.get(":type:") != "<class 'gymnasium.spaces.discrete.Discrete'>" or str(act.get("n")) != "8" \
            or str(act.get("start", "0")) != "0":
        raise ValueError(f"{where} is not a GridNav model: its action space is not Discrete(8)")
    return spaces.Box(0, 1, (3, size, size), np.uint8), spaces.Discrete(8)


_CLASS_REPR = re.compile(r"<class '([\w.]+)'>")


def _own_classes_fix(value: dict, kind: str) -> str:
    """What a refused ``policy_kwargs`` is told: the classes of its plain fields outside the allowlist (a user's own
    features extractor, say) and how to attack such a model all the same."""
    allowed = {f"{cls.__module__}.{cls.__qualname__}" for cls in POLICY_KWARGS_CLASSES}
    found = [f"{key}={m.group(1)}" for key, text in value.items()
             if isinstance(text, str) and (m := _CLASS_REPR.fullmatch(text)) and m.group(1) not in allowed]
    named = (f"; it needs the class {', '.join(found)}, which gridnav does not read from a file (only SB3's, "
             "torch's and gridnav's own classes: unpickling any other can run code)") if found else ""
    return (f"{named}. To attack this model, load it yourself with {kind.upper()}.load(path, custom_objects=...) "
            "(your class importable) and pass the model object as the victim")


def _policy_kwargs(value: dict, where: str, kind: str = "ppo") -> dict[str, Any]:
    """A pickled ``policy_kwargs``, read by :func:`restricted_loads` with :data:`POLICY_KWARGS_CLASSES`.

    Raises:
        UnsafeModelError: it needs a class outside them; the message names it (from the plain fields beside the
            blob) and says how to load the model yourself.
    """
    what = f"{where}: policy_kwargs"
    try:
        kwargs = restricted_loads(_blob(value, what), _names_of(POLICY_KWARGS_CLASSES), what)
    except UnsafeModelError as exc:
        raise UnsafeModelError(f"{exc}{_own_classes_fix(value, kind)}") from None
    if not isinstance(kwargs, dict) or not all(isinstance(k, str) for k in kwargs):
        raise ValueError(f"{what} is not a dict of keyword arguments: {type(kwargs).__name__}")
    for key, allowed in _ROLES.items():
        if key in kwargs and kwargs[key] not in allowed:
            names = ", ".join(cls.__name__ for cls in allowed)
            raise UnsafeModelError(f"{what}[{key!r}] is {kwargs[key]!r}; allowed: {names}")
    return kwargs


def _train_freq(value: dict, where: str) -> TrainFreq:
    """A DQN's pickled ``train_freq``: SB3's ``TrainFreq(frequency, TrainFrequencyUnit)`` and nothing else."""
    what = f"{where}: train_freq"
    freq = restricted_loads(_blob(value, what), _names_of((TrainFreq, TrainFrequencyUnit)), what,
                            calls=frozenset({"REDUCE", "NEWOBJ"}))
    if not (isinstance(freq, TrainFreq) and is_int(freq.frequency, numpy=False)
            and freq.frequency > 0 and isinstance(freq.unit, TrainFrequencyUnit)):
        raise ValueError(f"{what} is not a TrainFreq(positive int, TrainFrequencyUnit): {freq!r}")
    return freq


def _rebuilt_objects(kind: str, data: dict, where: str) -> tuple[dict[str, Any], bool]:
    """SB3 ``custom_objects`` for every pickled field of ``data``, and whether the learning rate is to be
    taken from the optimizer (its schedule could not be read).

    Raises:
        UnsafeModelError: a pickled field or a class this loader does not rebuild.
        ValueError: the plain values do not describe a GridNav model of ``kind``.
    """
    pickled = sorted(k for k, v in data.items() if _is_serialized(v))
    unknown = [k for k in pickled if k not in SERIALIZED_FIELDS[kind]]
    if unknown:
        raise UnsafeModelError(
            f"{where} holds pickled fields {unknown} that an SB3 {kind.upper()} model does not have; "
            "it was not loaded (unpickling a stranger's data can run code)"
        )
    observation_space, action_space = _spaces(data, where)
    hints = data.get("policy_class")
    policy = _class_from_hints(hints, POLICY_CLASSES[kind]) if _is_serialized(hints) else None
    if policy is None:
        allowed = ", ".join(f"{cls.__module__}.{cls.__qualname__}" for cls in POLICY_CLASSES[kind])
        found = _described_class(hints) if isinstance(hints, dict) else repr(hints)
        raise UnsafeModelError(f"{where} has the policy class {found}; an SB3 {kind.upper()} model's is one of "
                               f"{allowed} (MlpPolicy, CnnPolicy, MultiInputPolicy)")
    window = data.get("_stats_window_size", 100)
    window = window if is_int(window, numpy=False) and window > 0 else 100
    objects: dict[str, Any] = {
        "policy_class": policy,
        "observation_space": observation_space,
        "action_space": action_space,
        # Rebuilt by _setup_model from learning_rate (and, for DQN, the plain exploration_* values).
        "lr_schedule": None,
        "exploration_schedule": None,
        # The state of an interrupted rollout: not needed to act, rebuilt by the next learn().
        "_last_obs": None, "_last_episode_starts": None, "_last_original_obs": None,
        "ep_info_buffer": deque(maxlen=window), "ep_success_buffer": deque(maxlen=window),
    }
    if _is_serialized(data.get("policy_kwargs")):
        objects["policy_kwargs"] = _policy_kwargs(data["policy_kwargs"], where, kind)
    buffer_field = _BUFFER_FIELD[kind]
    if _is_serialized(data.get(buffer_field)):
        buffer = _class_from_hints(data[buffer_field], BUFFER_CLASSES[kind])
        if buffer is None:
            allowed = ", ".join(cls.__name__ for cls in BUFFER_CLASSES[kind])
            raise UnsafeModelError(f"{where} has the {buffer_field} {_described_class(data[buffer_field])}; "
                                   f"allowed: {allowed} (stable_baselines3.common.buffers)")
        objects[buffer_field] = buffer
    rate_from_optimizer = False
    if _is_serialized(data.get("learning_rate")):  # rl-zoo3 saves a schedule even for a constant rate
        schedule = _schedule(data["learning_rate"])
        rate_from_optimizer = schedule is None
        objects["learning_rate"] = _default(kind, "learning_rate") if schedule is None else schedule
    if kind == "ppo":
        if _is_serialized(data.get("clip_range")):
            schedule = _schedule(data["clip_range"])
            objects["clip_range"] = _default(kind, "clip_range") if schedule is None else schedule
        if _is_serialized(data.get("clip_range_vf")):
            objects["clip_range_vf"] = _schedule(data["clip_range_vf"])
    if kind == "dqn" and _is_serialized(data.get("train_freq")):
        objects["train_freq"] = _train_freq(data["train_freq"], where)
    missing = [k for k in pickled if k not in objects]
    if missing:  # every pickled field must be replaced, or SB3 would unpickle it
        raise UnsafeModelError(f"{where} has pickled fields {missing} that this loader cannot rebuild; not loaded")
    return objects, rate_from_optimizer


def _check_kind(kind: str) -> None:
    if kind not in LOADABLE_ALGORITHMS:
        raise ValueError(f"kind must be one of {sorted(LOADABLE_ALGORITHMS)}, got {kind!r}")


def load_baseline_file(kind: str, path: str | Path, size: int | None = None, device: str = "cpu") -> BaseAlgorithm:
    """Load an SB3 ``kind`` (``"ppo"``, ``"a2c"`` or ``"dqn"``) model saved at ``path``, unpickling nothing from it.

    Any zip SB3's ``model.save`` or rl-zoo3 writes for GridNav loads: MlpPolicy or CnnPolicy, any
    ``net_arch``, torch activations, SB3's features extractors or ``GridNavCNN``, torch optimizers, constant or
    linear schedules (see the module docstring for how each pickled field is rebuilt and what is refused). The
    weights are read by SB3 with ``torch.load(weights_only=True)``, which refuses pickled code. The file is
    therefore data: safe to load from a stranger.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        UnsafeModelError: the zip holds content that only unpickling could read (a ``ValueError``).
        ValueError: unknown kind, unreadable file, a model of another algorithm, not a GridNav model
            (or one for another map size than ``size``), or policy weights that are not finite or larger than
            :data:`agents.learned.MAX_ABS_WEIGHT` in absolute value.
    """
    _check_kind(kind)
    path = check_model_file(path, f"{kind.upper()} model", missing=f"no {kind.upper()} model at {str(path)!r}")
    where = repr(str(path))
    try:
        with zipfile.ZipFile(path) as archive:
            members = set(archive.namelist())
            for info in archive.infolist():  # sizes as the zip's directory declares them, before any inflating
                limit = MAX_ZIP_MEMBER_BYTES.get(info.filename)
                if limit is not None and info.file_size > limit:
                    raise UnsafeModelError(
                        f"{where}: member {info.filename!r} declares {info.file_size:,} bytes, more than the "
                        f"{limit:,} an SB3 {kind.upper()} zip's {info.filename!r} may have "
                        "(agents.sb3_files.MAX_ZIP_MEMBER_BYTES); it was not loaded")
            data = json.loads(archive.read("data").decode()) if "data" in members else None
    except UnsafeModelError:
        raise
    except RecursionError:
        raise ValueError(f"{where} is not a readable {kind.upper()} model: its JSON 'data' record is nested too "
                         "deeply to read") from None
    except (zipfile.BadZipFile, OSError, UnicodeDecodeError, ValueError, EOFError, NotImplementedError,
            RuntimeError) as exc:  # NotImplementedError, RuntimeError: an unknown compression, an encrypted member
        raise ValueError(f"{where} is not a readable {kind.upper()} model (an SB3 zip): {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{where} is not a readable {kind.upper()} model: no JSON 'data' record")
    unknown_members = sorted(members - _ZIP_MEMBERS)
    if unknown_members:
        raise UnsafeModelError(f"{where} holds members {unknown_members} that an SB3 {kind.upper()} zip does not have; "
                               "it was not loaded")
    found = algorithm_of(data)
    if found is None:
        raise ValueError(f"{where} is not an SB3 PPO, A2C or DQN model: its data has none of their settings")
    if found != kind:
        raise ValueError(f"{where} is an SB3 {found.upper()} model, not {kind.upper()}: load it with kind={found!r}")
    objects, rate_from_optimizer = _rebuilt_objects(kind, data, where)
    shape = objects["observation_space"].shape
    if size is not None and shape[1:] != (size, size):
        raise ValueError(f"{where} is a {kind.upper()} model for {shape[1]}x{shape[2]} maps, not size={size}")
    try:
        with warnings.catch_warnings():
            # The rebuilt NStepReplayBuffer makes SB3 note that n_steps is "ignored": it is in replay_buffer_kwargs.
            warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored", category=UserWarning)
            model = LOADABLE_ALGORITHMS[kind].load(path, device=device, custom_objects=objects)
        if rate_from_optimizer:  # the rate the optimizer last used, restored from policy.optimizer.pth
            model.learning_rate = float(model.policy.optimizer.param_groups[0]["lr"])
            model._setup_lr_schedule()
    except Exception as exc:  # torch's weights_only refusal, shapes that do not fit, settings SB3 refuses
        raise ValueError(torch_error_line(exc, where, f"{kind.upper()} model")) from None
    check_weights(model.policy.state_dict(), where)  # NaN, inf or |w| > MAX_ABS_WEIGHT: a damaged file
    meta = sidecar_paths(path)["metadata"]
    if not isinstance(getattr(model, "gridnav_metadata", None), dict) and meta.is_file():
        try:
            model.gridnav_metadata = json.loads(meta.read_text())
        except (ValueError, OSError, RecursionError):
            pass
    return model


def save_model(model: BaseAlgorithm, path: str | Path) -> None:
    """``model.save(path)``, atomically (the zip appears complete or not at all)."""
    path = Path(path)
    if path.suffix != ".zip":
        raise ValueError(f"model paths must end in .zip, got {str(path)!r}")
    with atomic_path(path) as tmp:
        model.save(tmp)


def sidecar_paths(out: str | Path) -> dict[str, Path]:
    """The files a training run writes beside its model ``out``."""
    out = Path(out)
    stem = out.with_suffix("")
    return {
        "model": out,
        "metadata": stem.with_name(stem.name + ".json"),
        "curve": stem.with_name(stem.name + ".curve.csv"),
        "best": stem.with_name(stem.name + "_best.zip"),
        "diagnostics": stem.with_name(stem.name + ".diag.csv"),
        "tensorboard": stem.with_name(stem.name + "_tb"),
    }


__all__ = [
    "ACTIVATIONS", "BUFFER_CLASSES", "FEATURES_EXTRACTORS", "LOADABLE_ALGORITHMS", "MAX_ZIP_MEMBER_BYTES", "OPTIMIZERS",
    "POLICY_CLASSES",
    "POLICY_KWARGS_CLASSES", "SERIALIZED_FIELDS", "UnsafeModelError", "algorithm_of", "load_baseline_file",
    "restricted_loads", "save_model", "sidecar_paths",
]
