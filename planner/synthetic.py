"""Synthetic costmaps (costs ≥ 1, NaN impassable) used by the tests, the benchmark and the
figures, deterministic for a seed."""

from __future__ import annotations

import numpy as np


def random_costmap(size: int, seed: int = 0, low: float = 1.0, high: float = 10.0) -> np.ndarray:
    """``[size, size]`` costs uniform in ``[low, high)``: no structure, A* cannot prune."""
    return np.random.default_rng(seed).uniform(low, high, size=(size, size))


def open_costmap(size: int, seed: int = 0, fraction: float = 0.01, radius: int = 6,
                 cost: float = 50.0) -> np.ndarray:
    """Cost 1 with random discs of ``cost`` covering ``fraction`` of the cells (corners kept free):
    mostly free terrain, where A*'s heuristic is nearly exact."""
    rng = np.random.default_rng(seed)
    costmap = np.ones((size, size))
    rows, cols = np.ogrid[:size, :size]
    while np.mean(costmap > 1.0) < fraction:
        r, c = rng.integers(0, size, size=2)
        costmap[(rows - r) ** 2 + (cols - c) ** 2 <= radius ** 2] = cost
    costmap[0, 0] = costmap[-1, -1] = 1.0
    return costmap


def smooth_costmap(size: int = 256, seed: int = 0) -> np.ndarray:
    """Smooth costs in [1, 10] (Gaussian-filtered noise, σ = 10 cells) with eight discs and two
    walls impassable (NaN); cells (5, 5) and (size - 6, size - 6) stay free."""
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    field = gaussian_filter(rng.random((size, size)), 10)
    costmap = 1.0 + 9.0 * (field - field.min()) / (field.max() - field.min())
    rows, cols = np.ogrid[:size, :size]
    for _ in range(8):
        r, c = rng.integers(20, size - 20, size=2)
        costmap[(rows - r) ** 2 + (cols - c) ** 2 <= rng.integers(6, 18) ** 2] = np.nan
    costmap[size * 60 // 256:size * 70 // 256, size * 30 // 256:size * 150 // 256] = np.nan
    costmap[size * 150 // 256:size * 230 // 256, size * 180 // 256:size * 190 // 256] = np.nan
    costmap[5, 5] = costmap[size - 6, size - 6] = 1.0
    return costmap
