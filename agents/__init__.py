"""agents: things that act in GridNav: the VIN (trained by imitation, shipped pretrained) and SB3 baselines.

The names below are imported when first used (:mod:`gridnav_env.exports`), so that ``import agents.settings``
(the trainers' settings, which the ``gridnav`` parser reads) does not import torch.
"""

from gridnav_env.exports import lazy_exports

from . import threads as _threads  # noqa: F401  (registers the fork handler)

__getattr__, __dir__ = lazy_exports(__name__, {
    "DEFAULT_K": ".vin", "FCNPolicy": ".learned", "GPPNPolicy": ".learned", "ModelRef": ".models",
    "Rollout": "gridnav_env.rollouts", "VIN": ".vin", "VINMaps": ".inspection", "VINPolicy": ".policy",
    "load_model": ".models", "vin_maps": ".inspection",
})

__all__ = ["DEFAULT_K", "FCNPolicy", "GPPNPolicy", "ModelRef", "Rollout", "VIN", "VINMaps", "VINPolicy", "load_model",
           "vin_maps"]

from .threads import set_threads  # noqa: E402  (one call for every thread pool: agents.threads.set_threads)

__all__ += ["set_threads"]
