"""The heading-bin rule written out independently of ``planner.headings`` / ``planner.traversal``,
for the oriented tests to check the planner against (a helper, not a test module)."""

from __future__ import annotations

import math

import numpy as np


def heading_layer(costs: np.ndarray, d_row: float, d_col: float) -> np.ndarray:
    """``[H, W]`` (or padded): what a move or motion ``(d_row, d_col)`` of ``costs`` ``[K, ...]``
    reads — the bin whose centre 2πk/K is nearest its heading, the mean of two at a tie."""
    headings = costs.shape[0]
    position = (math.atan2(d_row, d_col) % (2 * math.pi)) * headings / (2 * math.pi)
    low = math.floor(position)
    if abs(position - low - 0.5) < 1e-9:
        return 0.5 * (costs[low % headings] + costs[(low + 1) % headings])
    return costs[round(position) % headings]
