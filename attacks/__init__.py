"""attacks: the paper's vulnerability scorer, attack strategies, ``ObstacleAttackWrapper`` and its experiment."""

from .scoring import top_candidates, turning_points, vulnerability_scores
from .strategies import STRATEGIES, AttackParams, choose_cells
from .wrapper import ObstacleAttackWrapper, victim_path

__all__ = [
    "AttackParams", "ObstacleAttackWrapper", "STRATEGIES", "choose_cells", "top_candidates",
    "turning_points", "victim_path", "vulnerability_scores",
]
