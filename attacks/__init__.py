"""attacks: the paper's vulnerability scorer, attack strategies and searches, and ``ObstacleAttackWrapper``.

The library of the attack; the experiments built on it (the paper's Table 1,
the sweep, the robustness study, the beyond-the-paper rows) are the
application layer, :mod:`gridnav`. The names below are imported when first used (:mod:`gridnav_env.exports`),
so that ``import attacks.settings`` (the settings the ``gridnav`` parser reads) does not import torch.
"""

from gridnav_env.exports import lazy_exports

from . import shipped as _shipped  # noqa: F401  (registers the shipped detectors in agents.registry)

__getattr__, __dir__ = lazy_exports(__name__, {
    **dict.fromkeys(["candidate_mask", "candidate_masks", "top_candidates", "turning_points", "vulnerability_scores"],
                    ".scoring"),
    **dict.fromkeys(["STRATEGIES", "STRATEGY_LABELS", "AttackParams", "choose_cells"], ".strategies"),
    "VectorObstacleAttack": ".vector",
    **dict.fromkeys(["ObstacleAttackWrapper", "Victim", "resolve_victim", "victim_path"], ".wrapper"),
})

__all__ = [
    "AttackParams", "ObstacleAttackWrapper", "STRATEGIES", "STRATEGY_LABELS", "VectorObstacleAttack", "Victim",
    "candidate_mask", "candidate_masks", "choose_cells", "resolve_victim", "top_candidates", "turning_points",
    "victim_path", "vulnerability_scores",
]
