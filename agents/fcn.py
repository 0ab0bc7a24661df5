"""A reactive fully-convolutional planner: the map and goal to an action at every cell, with no value iteration.

The VIN paper compares its network with reactive baselines that map the observation straight to an action
(a CNN, and a fully convolutional network whose first layer spans the whole map, so that the goal reaches every
cell). This is gridnav's version of that baseline: a stack of 3x3 convolutions whose dilations double
(1, 1, 2, 4, 8, 16, 1), so that each output cell sees 67 x 67 cells, more than a 28 x 28 map, then a 1x1
convolution to the eight action logits. Like a VIN its output depends on the map only, so one pass gives the
action at every cell (:meth:`FCN.logits_map`); unlike a VIN nothing in it is a planning recursion.
"""

from __future__ import annotations

import torch
from torch import nn

from gridnav_env.checks import check_int

from .vin import MapLogitsNet

#: Dilations of the 3x3 layers: a receptive field of ``1 + 2 * sum`` = 67 cells.
DILATIONS = (1, 1, 2, 4, 8, 16, 1)

#: The shipped reactive planner's channels at every size.
DEFAULT_FCN: dict[int, dict[str, int]] = {8: {"width": 32}, 16: {"width": 48}, 28: {"width": 64}}


class FCN(MapLogitsNet):
    """Reactive fully-convolutional planner over the VIN's two input channels (:func:`agents.vin.vin_input`).

    Args:
        width: channels of every hidden layer.
        num_actions: outputs (8).
    """

    def __init__(self, width: int = 32, num_actions: int = 8) -> None:
        super().__init__()
        check_int("width", width, minimum=1, numpy=False)
        self.width = width
        layers: list[nn.Module] = []
        channels = 2
        for dilation in DILATIONS:
            layers += [nn.Conv2d(channels, width, kernel_size=3, padding=dilation, dilation=dilation), nn.ReLU()]
            channels = width
        self.body = nn.Sequential(*layers)
        self.policy = nn.Conv2d(width, num_actions, kernel_size=1, bias=True)

    def hyperparameters(self) -> dict[str, int]:
        """What a checkpoint records to build the same network: ``width``."""
        return {"width": self.width}

    def logits_map(self, x: torch.Tensor) -> torch.Tensor:
        """Action logits at every cell, ``(B, 8, H, W)``, for input ``(B, 2, H, W)``."""
        return self.policy(self.body(x))


__all__ = ["DEFAULT_FCN", "DILATIONS", "FCN"]
