"""``GridNavCNN``: an egocentric features extractor for SB3 policies on GridNav maps of any size.

SB3's ``NatureCNN`` needs images of at least 36x36 and learns absolute
positions, which do not transfer from one map to the next. This extractor
re-centres the map on the agent first, so that "an obstacle to the north-east"
or "the goal is far to the south" look the same wherever the agent stands:

1. The obstacle and goal channels are padded by ``H - 1`` rows and ``W - 1``
   columns (obstacles outside the map, no goal) and a ``(2H - 1) x (2W - 1)``
   window centred on the agent's cell is cut out by tensor indexing; the
   agent channel is then constant and dropped.
2. A local branch: two 3x3 convolutions over the ``(2r + 1) x (2r + 1)``
   centre of the window (``r = local_radius``): the obstacles the next moves
   run into.
3. A coarse branch: the whole window pooled to ``coarse x coarse`` cells
   (obstacle density by average pooling, the goal by max pooling, so it never
   vanishes), then two 3x3 convolutions: where the goal is and what lies
   between.
4. The goal's offset from the agent, ``(d_row, d_col) / (size - 1)``.

Both branches see a fixed number of cells whatever the map size, so the cost
and the parameter count (about 160 thousand with the defaults) are the same
at 8x8, 16x16 and 28x28. Observations are uint8 in {0, 1}; SB3 leaves them
unscaled (the Box bounds are [0, 1], so it is not an image space) and this
module does not divide by 255.

>>> import torch
>>> from gymnasium import spaces
>>> import numpy as np
>>> extractor = GridNavCNN(spaces.Box(0, 1, (3, 8, 8), np.uint8))
>>> obs = torch.zeros(2, 3, 8, 8); obs[:, 2, 3, 4] = 1; obs[:, 1, 1, 1] = 1
>>> extractor(obs).shape
torch.Size([2, 128])
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from gridnav_env.checks import check_int


def egocentric_window(obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Re-centre GridNav observations on the agent.

    Args:
        obs: float ``(B, 3, H, W)``: obstacle, goal and agent channels.

    Returns:
        ``(window, agent)``: float ``(B, 2, 2H - 1, 2W - 1)`` obstacle and goal
        channels with the agent's cell at the centre ``(H - 1, W - 1)``
        (cells beyond the map are obstacles), and int64 ``(B, 2)`` agent cells.
    """
    b, _, h, w = obs.shape
    flat = obs[:, 2].reshape(b, -1).argmax(dim=1)
    agent = torch.stack((flat // w, flat % w), dim=1)
    obstacles = F.pad(obs[:, 0], (w - 1, w - 1, h - 1, h - 1), value=1.0)
    goal = F.pad(obs[:, 1], (w - 1, w - 1, h - 1, h - 1), value=0.0)
    planes = torch.stack((obstacles, goal), dim=1)  # (B, 2, 3H - 2, 3W - 2)
    # The window of agent (r, c) starts at padded row r, column c.
    rows = agent[:, 0, None] + torch.arange(2 * h - 1, device=obs.device)[None]
    cols = agent[:, 1, None] + torch.arange(2 * w - 1, device=obs.device)[None]
    batch = torch.arange(b, device=obs.device)[:, None, None]
    window = planes.permute(0, 2, 3, 1)[batch, rows[:, :, None], cols[:, None, :]]  # (B, 2H-1, 2W-1, 2)
    return window.permute(0, 3, 1, 2), agent


class GridNavCNN(BaseFeaturesExtractor):
    """Egocentric local + coarse convolutions for GridNav observations (see the module docstring).

    Args:
        observation_space: ``Box(0, 1, (3, H, W), uint8)`` with ``H, W >= 2``.
        features_dim: size of the output features.
        local_radius: the local branch sees ``(2r + 1)^2`` cells around the agent.
        coarse: the coarse branch sees the window pooled to ``coarse x coarse``.
        channels: channels of the convolutions.
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        features_dim: int = 128,
        local_radius: int = 4,
        coarse: int = 9,
        channels: int = 32,
    ) -> None:
        if (
            not isinstance(observation_space, spaces.Box)
            or len(observation_space.shape) != 3
            or observation_space.shape[0] != 3
        ):
            raise ValueError(f"observation_space must be a Box of shape (3, H, W), got {observation_space!r}")
        for name, value, low in (("features_dim", features_dim, 1), ("local_radius", local_radius, 1),
                                 ("coarse", coarse, 3), ("channels", channels, 1)):
            check_int(name, value, minimum=low, numpy=False, expected=f"an int >= {low}")
        super().__init__(observation_space, features_dim)
        _, h, w = observation_space.shape
        if h < 2 or w < 2:
            raise ValueError(f"maps must be at least 2x2, got {h}x{w}")
        self.height, self.width = int(h), int(w)
        self.local_radius = local_radius
        self.coarse = coarse
        half = channels // 2
        side = 2 * local_radius + 1
        self.local = nn.Sequential(
            nn.Conv2d(2, half, 3), nn.ReLU(),
            nn.Conv2d(half, channels, 3), nn.ReLU(),
            nn.Flatten(),
        )
        self.global_ = nn.Sequential(
            nn.Conv2d(2, half, 3, padding=1), nn.ReLU(),
            nn.Conv2d(half, half, 3, stride=2, padding=1), nn.ReLU(),
            nn.Flatten(),
        )
        local_dim = channels * (side - 4) ** 2
        coarse_out = (coarse + 1) // 2
        global_dim = half * coarse_out**2
        self.head = nn.Sequential(nn.Linear(local_dim + global_dim + 2, features_dim), nn.ReLU())

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        obs = observations.float()
        window, agent = egocentric_window(obs)
        h, w = self.height, self.width
        r = self.local_radius
        # The window's centre is the agent; pad so a local radius beyond the window still works.
        padded = window
        if r > h - 1 or r > w - 1:
            extra_h, extra_w = max(0, r - (h - 1)), max(0, r - (w - 1))
            padded = torch.cat((F.pad(window[:, :1], (extra_w,) * 2 + (extra_h,) * 2, value=1.0),
                                F.pad(window[:, 1:], (extra_w,) * 2 + (extra_h,) * 2, value=0.0)), dim=1)
        ch, cw = padded.shape[2] // 2, padded.shape[3] // 2
        local = padded[:, :, ch - r : ch + r + 1, cw - r : cw + r + 1]
        coarse = torch.cat((
            F.adaptive_avg_pool2d(window[:, :1], self.coarse),
            F.adaptive_max_pool2d(window[:, 1:], self.coarse),
        ), dim=1)
        goal_flat = obs[:, 1].reshape(len(obs), -1).argmax(dim=1)
        goal = torch.stack((goal_flat // w, goal_flat % w), dim=1)
        offset = (goal - agent).float() / torch.tensor([max(h - 1, 1), max(w - 1, 1)], device=obs.device)
        return self.head(torch.cat((self.local(local), self.global_(coarse), offset), dim=1))


__all__ = ["GridNavCNN", "egocentric_window"]
