"""Victims by name, loaded once per process through the one door (:func:`agents.models.load_model`).

Names are parsed by :func:`agents.registry.parse_victim` into an :class:`agents.models.ModelRef`; this module
holds the victim kinds' loader (:func:`load_victim_ref`, named in :mod:`agents.registry`, which imports this
module when a victim is first loaded), which reads the file with torch or Stable-Baselines3.
"""

from __future__ import annotations

from pathlib import Path

from gridnav_env.planners import Planner, PredictPlanner

from .learned import LEARNED_POLICIES, LearnedPolicy
from .models import MODEL_CACHE_SIZE, ModelRef, clear_models, load_model
from .policy import VINPolicy
from .sb3_files import load_baseline_file

#: Named victims kept loaded per process: the door's cache (:data:`agents.models.MODEL_CACHE_SIZE`).
VICTIM_CACHE_SIZE = MODEL_CACHE_SIZE

#: The victim kinds that are learned planners of this package, and their policy classes.
LEARNED_PLANNERS: dict[str, type[LearnedPolicy]] = {"vin": VINPolicy, **LEARNED_POLICIES}

#: The victim kinds that are learned planners.
LEARNED_KINDS = tuple(LEARNED_PLANNERS)


def load_victim(name: str, size: int) -> Planner:
    """The planner of a victim name (:func:`agents.registry.parse_victim`), loaded once per process.

    ``"vin"``, ``"gppn"``, ``"fcn"``, ``"ppo"``, ``"dqn"``: the model shipped for ``size``; ``"KIND:PATH"``: the model
    in that file. A VIN is a :class:`~agents.policy.VINPolicy`, a GPPN a :class:`~agents.learned.GPPNPolicy`, the
    reactive planner a :class:`~agents.learned.FCNPolicy`; an SB3 zip, read without unpickling
    (:func:`agents.sb3_files.load_baseline_file`), a :class:`~gridnav_env.planners.PredictPlanner` over the model.
    ``load_model(ModelRef.victim(name, size))``: kept by file content, so that sub-environments share one.

    Raises:
        ValueError: a bad name, or a file that is not such a model for ``size``.
        FileNotFoundError: no such file, or nothing shipped.
    """
    return load_model(ModelRef.victim(name, int(size)))


def load_victim_ref(ref: ModelRef) -> Planner:
    """The victim kinds' loader (:attr:`agents.registry.ModelKind.loader`): the model of ``ref``, read anew."""
    if ref.kind in LEARNED_PLANNERS:
        return LEARNED_PLANNERS[ref.kind].load(ref.file, size=ref.size)
    return PredictPlanner(load_baseline_file(ref.kind, ref.file, size=ref.size))


def load_victim_file(kind: str, path: str | Path | None, size: int) -> Planner:
    """The ``kind`` model in ``path`` (the one shipped for ``size`` when None or empty), loaded anew, not kept."""
    return load_victim_ref(ModelRef(kind, int(size), path=path).check())


def clear_victims() -> None:
    """Forget every model the door has kept (:func:`agents.models.clear_models`)."""
    clear_models()


__all__ = ["LEARNED_KINDS", "LEARNED_PLANNERS", "VICTIM_CACHE_SIZE", "clear_victims", "load_victim",
           "load_victim_file", "load_victim_ref"]
