"""Issue #43: every size-like training option has an upper bound, named in its refusal; learning rates are bounded."""

from __future__ import annotations

import pytest

from agents.baselines import validate_config
from agents.settings import DQNConfig, PPOConfig
from agents.training import VINTrainConfig
from attacks.settings import DetectorTrainConfig, PairDetectorTrainConfig


@pytest.mark.parametrize("cls, field, value", [
    (PPOConfig, "features_dim", 100_000_000), (PPOConfig, "batch_size", 10**7), (PPOConfig, "n_steps", 10**6),
    (PPOConfig, "n_epochs", 10**6), (PPOConfig, "net_arch", (10**6,)), (PPOConfig, "net_arch", (8,) * 100),
    (PPOConfig, "total_timesteps", 10**12), (PPOConfig, "eval_freq", 10**12), (PPOConfig, "pool_size", 10**8),
    (PPOConfig, "threads", 10**5), (PPOConfig, "learning_rate", 1e308), (PPOConfig, "max_grad_norm", 1e300),
    (DQNConfig, "buffer_size", 10**10), (DQNConfig, "learning_rate_final", 1e308), (DQNConfig, "n_steps", 10**4),
    (DQNConfig, "gradient_steps", 10**8), (DQNConfig, "train_freq", 10**9), (DQNConfig, "batch_size", 10**7),
    (DQNConfig, "target_update_interval", 10**12), (DQNConfig, "learning_starts", 10**12),
    (DQNConfig, "diagnostics_freq", 10**12), (DQNConfig, "learning_rate", 2.0),
])
def test_baseline_options_have_upper_bounds(cls, field, value):
    with pytest.raises(ValueError, match=f"{field}.* must|must .*{field}|{field} layers"):
        validate_config(cls(size=8, **{field: value}))


def test_ppo_rollout_is_bounded():
    with pytest.raises(ValueError, match="n_steps \\* n_envs must be at most"):
        validate_config(PPOConfig(size=8, n_envs=1024, n_steps=16_384))


@pytest.mark.parametrize("field, value", [
    ("maps_per_batch", 10**6), ("epochs", 10**6), ("starts_per_map", 10**6), ("k", 10**6), ("threads", 10**6),
    ("adversarial_maps", 10**9), ("adversarial_cells", 10**6), ("adversarial_every", 10**6),
    ("adversarial_obstacles", 10**6), ("lr_stages", (1e308,)), ("lr_stages", (0.01,) * 2000),
    ("max_grad_norm", 1e300),
])
def test_vin_options_have_upper_bounds(field, value):
    with pytest.raises(ValueError, match=field):
        VINTrainConfig(size=8, **{field: value}).validate()


@pytest.mark.parametrize("cls, field, value", [
    (DetectorTrainConfig, "maps", 10**9), (DetectorTrainConfig, "epochs", 10**8),
    (DetectorTrainConfig, "maps_per_batch", 10**8), (DetectorTrainConfig, "threads", 10**6),
    (DetectorTrainConfig, "lr", 1e308), (DetectorTrainConfig, "weight_decay", 1e308),
    (PairDetectorTrainConfig, "threads", 10**6), (PairDetectorTrainConfig, "lr", 5.0),
])
def test_detector_options_have_upper_bounds(cls, field, value):
    with pytest.raises(ValueError, match=field):
        cls(**{field: value}).validate()


def test_the_defaults_are_inside_the_bounds():
    validate_config(PPOConfig(size=8))
    validate_config(DQNConfig(size=8))
    VINTrainConfig(size=8).validate()
    DetectorTrainConfig().validate()
    PairDetectorTrainConfig().validate()
