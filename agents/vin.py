"""The Value Iteration Network of Tamar et al. (2016), exactly as the authors built it.

The value map depends only on the map (obstacles and goal), never on the
agent's cell, so one VI pass serves every state on that map: :meth:`VIN.q_map`
runs it once and :meth:`VIN.forward` gathers at any number of agent cells.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from gridnav_env.checks import check_int

#: Number of VI iterations per map size, as in the paper.
DEFAULT_K: dict[int, int] = {8: 10, 16: 20, 28: 36}

#: Value of the goal channel at the goal cell.
GOAL_VALUE = 10.0


def vin_input(obstacles: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """The VIN's two input channels for a batch of maps.

    Args:
        obstacles: bool or float ``(B, H, W)``, 1 for an obstacle.
        goals: int ``(B, 2)`` goal cells.

    Returns:
        float32 ``(B, 2, H, W)``: obstacle channel, and goal channel holding
        :data:`GOAL_VALUE` at the goal and 0 elsewhere.
    """
    b, h, w = obstacles.shape
    x = torch.zeros((b, 2, h, w), dtype=torch.float32, device=obstacles.device)
    x[:, 0] = obstacles.to(torch.float32)
    x[torch.arange(b, device=obstacles.device), 1, goals[:, 0], goals[:, 1]] = GOAL_VALUE
    return x


class MapLogitsNet(nn.Module):
    """A planner network whose logits depend on the map only (the GPPN, the FCN): :meth:`logits_map` gives them at
    every cell in one pass, and :meth:`forward` reads them at the agents' cells, as :meth:`VIN.forward` does."""

    def logits_map(self, x: torch.Tensor) -> torch.Tensor:
        """Action logits at every cell, ``(B, 8, H, W)``, for input ``(B, 2, H, W)``."""
        raise NotImplementedError

    def forward(
        self, x: torch.Tensor, map_index: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor
    ) -> torch.Tensor:
        """Action logits ``(N, 8)`` at N agent cells, one pass per map (as :meth:`agents.vin.VIN.forward`)."""
        return self.logits_map(x)[map_index, :, rows, cols]


class VIN(nn.Module):
    """Value Iteration Network.

    ``h``: 3x3 conv, 2 -> ``l_h`` channels with bias; ``r``: 1x1 conv,
    ``l_h`` -> 1, no bias; ``q``: 3x3 conv, 1 -> ``l_q``, no bias; ``w``:
    feedback weights ``(l_q, 1, 3, 3)``. ``v = max_c q``; K - 1 times
    ``q = conv(r, q.weight) + conv(v, w)``, ``v = max_c q``; one final ``q``.
    Attention takes the ``l_q`` values at the agent's cell; ``fc`` maps them
    to 8 action logits, no bias. Weights are tied across iterations.

    Args:
        k: number of VI iterations (10 / 20 / 36 for 8 / 16 / 28).
        l_h: channels of ``h`` (150).
        l_q: channels of ``q`` (10).
        num_actions: outputs (8).
    """

    def __init__(self, k: int, l_h: int = 150, l_q: int = 10, num_actions: int = 8) -> None:
        super().__init__()
        check_int("k", k, minimum=1, numpy=False)
        self.k = k
        self.h = nn.Conv2d(2, l_h, kernel_size=3, padding=1, bias=True)
        self.r = nn.Conv2d(l_h, 1, kernel_size=1, bias=False)
        self.q = nn.Conv2d(1, l_q, kernel_size=3, padding=1, bias=False)
        self.w = nn.Parameter(torch.zeros(l_q, 1, 3, 3))
        self.fc = nn.Linear(l_q, num_actions, bias=False)
        nn.init.normal_(self.w, std=0.01)

    def hyperparameters(self) -> dict[str, int]:
        """What a checkpoint records to build the same network: ``k`` (the 150 / 10 channels are the paper's)."""
        return {"k": self.k}

    def reward(self, x: torch.Tensor, fold: bool = False) -> torch.Tensor:
        """The reward map ``r(h(x))``, ``(B, 1, H, W)``.

        With ``fold=True`` h and r, both linear, are applied as one 2 -> 1
        3x3 conv; the result is the same up to float rounding.
        """
        if not fold:
            return self.r(self.h(x))
        weight, bias = self.folded_reward()
        return F.conv2d(x, weight, bias, padding=1)

    def folded_reward(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``h`` and ``r`` folded into one 2 -> 1 3x3 conv: its weight ``(1, 2, 3, 3)`` and bias ``(1,)``."""
        r_w = self.r.weight[:, :, 0, 0]  # (1, l_h)
        return torch.einsum("oc,cikl->oikl", r_w, self.h.weight), r_w @ self.h.bias

    def q_map(self, x: torch.Tensor, fold: bool = False) -> torch.Tensor:
        """The final Q map of one VI pass, ``(B, l_q, H, W)``, for input ``(B, 2, H, W)``."""
        r = self.reward(x, fold=fold)
        # conv(r, q.weight) is the same in every iteration: compute it once.
        q_r = F.conv2d(r, self.q.weight, padding=1)
        q = q_r
        for _ in range(self.k - 1):
            v = q.amax(dim=1, keepdim=True)
            q = q_r + F.conv2d(v, self.w, padding=1)
        v = q.amax(dim=1, keepdim=True)
        return q_r + F.conv2d(v, self.w, padding=1)

    def logits_map(self, x: torch.Tensor, fold: bool = False) -> torch.Tensor:
        """Action logits at every cell, ``(B, 8, H, W)``."""
        q = self.q_map(x, fold=fold)
        return torch.einsum("ac,bchw->bahw", self.fc.weight, q)

    def forward(
        self, x: torch.Tensor, map_index: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor
    ) -> torch.Tensor:
        """Action logits ``(N, 8)`` at N agent cells, one VI pass per map.

        Args:
            x: ``(B, 2, H, W)`` inputs of B maps.
            map_index: int ``(N,)``, the map of each agent cell.
            rows, cols: int ``(N,)`` agent cells.
        """
        q = self.q_map(x)
        q_at = q[map_index, :, rows, cols]  # (N, l_q)
        return self.fc(q_at)
