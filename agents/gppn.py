"""Gated Path Planning Networks (Lee et al., ICML 2018): VIN's value-iteration update replaced by an LSTM.

Where a VIN iterates ``v = max_c (conv(r) + conv(v))``, a GPPN keeps a hidden and a cell state of ``l_h``
channels at every cell and iterates a per-cell LSTM whose only input is one ``f x f`` convolution of the hidden
map: the gates decide what each cell keeps, so the update is learned rather than fixed to a max. As in a VIN
the whole computation depends on the map only, never on the agent's cell: one pass gives the action logits at
every cell (:meth:`GPPN.logits_map`), and a greedy rollout reads them.

The layout follows the paper: ``hid`` (3x3 conv of the two input channels to ``l_h``), ``h0`` and ``c0`` (3x3
convs of ``hid`` to the initial states), ``k - 1`` LSTM steps driven by ``conv`` (``l_h -> 1``, ``f x f``), and
``policy`` (1x1 conv, ``l_h -> 8``, no bias) on the last hidden map.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from gridnav_env.checks import check_int

from .vin import MapLogitsNet

#: The shipped GPPN's shape at every size: hidden channels, LSTM steps and the update's kernel.
#: Chosen for these 2-core machines (docs/results/leaderboard.md has the training cost this buys).
DEFAULT_GPPN: dict[int, dict[str, int]] = {
    8: {"l_h": 16, "k": 8, "f": 3},
    16: {"l_h": 16, "k": 12, "f": 5},
    28: {"l_h": 16, "k": 20, "f": 5},
}


class GPPN(MapLogitsNet):
    """Gated Path Planning Network over the VIN's two input channels (:func:`agents.vin.vin_input`).

    Args:
        k: LSTM steps plus one (the number of planning iterations, as the paper counts them).
        l_h: hidden and cell channels.
        f: the update convolution's kernel (odd); an iteration spreads information ``f // 2`` cells.
        num_actions: outputs (8).
    """

    def __init__(self, k: int, l_h: int = 16, f: int = 5, num_actions: int = 8) -> None:
        super().__init__()
        check_int("k", k, minimum=1, numpy=False)
        check_int("l_h", l_h, minimum=1, numpy=False)
        check_int("f", f, minimum=1, numpy=False)
        if f % 2 == 0:
            raise ValueError(f"f must be odd (the update keeps the map's shape), got {f}")
        self.k, self.l_h, self.f = k, l_h, f
        self.hid = nn.Conv2d(2, l_h, kernel_size=3, padding=1, bias=True)
        self.h0 = nn.Conv2d(l_h, l_h, kernel_size=3, padding=1, bias=True)
        self.c0 = nn.Conv2d(l_h, l_h, kernel_size=3, padding=1, bias=True)
        self.conv = nn.Conv2d(l_h, 1, kernel_size=f, padding=f // 2, bias=True)
        self.lstm = nn.LSTMCell(1, l_h)
        self.policy = nn.Conv2d(l_h, num_actions, kernel_size=1, bias=False)

    def hyperparameters(self) -> dict[str, int]:
        """What a checkpoint records to build the same network: ``k``, ``l_h``, ``f``."""
        return {"k": self.k, "l_h": self.l_h, "f": self.f}

    def hidden_map(self, x: torch.Tensor) -> torch.Tensor:
        """The last hidden map, ``(B, l_h, H, W)``, for input ``(B, 2, H, W)``.

        The LSTM cell (:attr:`lstm`, an ``nn.LSTMCell(1, l_h)`` applied at every cell, gates in its order
        i, f, g, o) runs on whole maps: its hidden-to-gate product is a 1x1 convolution with its weights, so the
        maps never leave the channels-first layout (1.3x faster than gathering the cells into rows for
        ``nn.LSTMCell``, and the same function up to float rounding, which the tests check against that form).
        """
        hid = self.hid(x)
        h, c = self.h0(hid), self.c0(hid)
        w_hh = self.lstm.weight_hh[:, :, None, None]  # (4 l_h, l_h, 1, 1)
        w_ih = self.lstm.weight_ih.view(1, -1, 1, 1)  # the cell's one input channel
        bias = (self.lstm.bias_ih + self.lstm.bias_hh).view(1, -1, 1, 1)
        for _ in range(self.k - 1):
            gates = F.conv2d(h, w_hh) + self.conv(h) * w_ih + bias
            i, f, g, o = gates.chunk(4, dim=1)
            c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
            h = torch.sigmoid(o) * torch.tanh(c)
        return h

    def logits_map(self, x: torch.Tensor) -> torch.Tensor:
        """Action logits at every cell, ``(B, 8, H, W)``."""
        return self.policy(self.hidden_map(x))


__all__ = ["DEFAULT_GPPN", "GPPN"]
