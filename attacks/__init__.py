"""attacks: the paper's vulnerability scorer, attack strategies and searches, and ``ObstacleAttackWrapper``.

The library of the attack; the experiments built on it (the paper's Table 1,
the sweep, the robustness study, the beyond-the-paper rows) are the
application layer, :mod:`gridnav`.
"""

from .scoring import candidate_mask, candidate_masks, top_candidates, turning_points, vulnerability_scores
from .strategies import STRATEGIES, STRATEGY_LABELS, AttackParams, choose_cells
from .vector import VectorObstacleAttack
from .wrapper import ObstacleAttackWrapper, Victim, resolve_victim, victim_path

__all__ = [
    "AttackParams", "ObstacleAttackWrapper", "STRATEGIES", "STRATEGY_LABELS", "VectorObstacleAttack", "Victim",
    "candidate_mask", "candidate_masks", "choose_cells", "resolve_victim", "top_candidates", "turning_points",
    "victim_path", "vulnerability_scores",
]
