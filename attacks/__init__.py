"""attacks: the paper's vulnerability scorer, attack strategies and searches, and ``ObstacleAttackWrapper``.

The library of the attack; the experiments built on it (the paper's Table 1,
the sweep, the robustness study, the beyond-the-paper rows) are the
application layer, :mod:`gridnav`. The names below are imported when first used (:mod:`gridnav_env.exports`),
so that ``import attacks.settings`` (the settings the ``gridnav`` parser reads) does not import torch.
"""

from gymnasium.envs.registration import register, registry

from gridnav_env.exports import lazy_exports
from gridnav_env.sizes import SUPPORTED_SIZES

from . import shipped as _shipped  # noqa: F401  (registers the shipped detectors in agents.registry)


def _register_attack_envs() -> None:
    """Register ``GridNavAttack-{8x8,16x16,28x28}-v0``: :class:`attacks.adversary_env.ObstacleAttackEnv`."""
    for size in SUPPORTED_SIZES:
        env_id = f"GridNavAttack-{size}x{size}-v0"
        if env_id not in registry:
            register(id=env_id, entry_point="attacks.adversary_env:ObstacleAttackEnv",
                     kwargs={"size": size, "registered_size": size})


_register_attack_envs()

__getattr__, __dir__ = lazy_exports(__name__, {
    **dict.fromkeys(["candidate_mask", "candidate_masks", "top_candidates", "turning_points", "vulnerability_scores"],
                    ".scoring"),
    **dict.fromkeys(["STRATEGIES", "STRATEGY_LABELS", "AttackParams", "choose_cells"], ".strategies"),
    "VectorObstacleAttack": ".vector",
    **dict.fromkeys(["ObstacleAttackEnv"], ".adversary_env"),
    **dict.fromkeys(["ObstacleAttackWrapper", "Victim", "resolve_victim", "victim_path"], ".wrapper"),
})

__all__ = [
    "AttackParams", "ObstacleAttackEnv", "ObstacleAttackWrapper", "STRATEGIES", "STRATEGY_LABELS",
    "VectorObstacleAttack", "Victim",
    "candidate_mask", "candidate_masks", "choose_cells", "resolve_victim", "top_candidates", "turning_points",
    "victim_path", "vulnerability_scores",
]
