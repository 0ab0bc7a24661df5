"""agents: things that act in GridNav: the VIN (trained by imitation, shipped pretrained) and SB3 baselines."""

from gridnav_env.rollouts import Rollout

from .inspection import VINMaps, vin_maps
from .policy import VINPolicy
from .vin import DEFAULT_K, VIN

__all__ = ["DEFAULT_K", "Rollout", "VIN", "VINMaps", "VINPolicy", "vin_maps"]
