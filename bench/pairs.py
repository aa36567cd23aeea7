"""The pairs of bench/paths.py: start and goal cells far enough apart, and whether a path gets
stuck on the simulator's truth (per heading bin)."""

from __future__ import annotations

import numpy as np

from planner.headings import move_bins, move_index


def path_stuck(stuck: np.ndarray, cells: np.ndarray) -> bool:
    """True when a step of the grid path ``cells`` [N, 2] crosses a stuck (heading bin, cell) of
    ``stuck`` [K, H, W]: the cell it leaves or enters, in the step's bin (either bin at a tie)."""
    cells = np.asarray(cells)
    if len(cells) < 2:
        return bool(stuck[:, cells[0, 0], cells[0, 1]].all())
    steps = np.diff(cells, axis=0)
    bins_a, bins_b = move_bins(stuck.shape[0])
    move = move_index(steps[:, 0], steps[:, 1])
    for bins in (bins_a[move], bins_b[move]):
        if stuck[bins, cells[1:, 0], cells[1:, 1]].any() or stuck[bins, cells[:-1, 0], cells[:-1, 1]].any():
            return True
    return False


def choose_pairs(eligible: np.ndarray, count: int, min_cells: float, rng: np.random.Generator) -> list:
    """Up to ``count`` (start, goal) cells of ``eligible`` [H, W] at least ``min_cells`` apart."""
    rows, cols = np.nonzero(eligible)
    pairs: list[tuple[tuple[int, int], tuple[int, int]]] = []
    for _ in range(200 * count):
        if len(pairs) == count or rows.size == 0:
            break
        i, j = rng.integers(0, rows.size, size=2)
        if np.hypot(rows[i] - rows[j], cols[i] - cols[j]) >= min_cells:
            pairs.append(((int(rows[i]), int(cols[i])), (int(rows[j]), int(cols[j]))))
    return pairs


def bench_pairs(eligible: np.ndarray, resolution: float, settings, seed: int, robot: str) -> list:
    """bench/paths.py's pairs of a terrain: :func:`choose_pairs` on ``eligible`` [H, W] less a
    ``settings.edge_m`` border, ``settings.min_pair_m`` apart (cells of ``resolution`` m), drawn
    with the terrain's and robot's own generator."""
    eligible = eligible.copy()
    edge = int(np.ceil(settings.edge_m / resolution))
    eligible[:edge] = eligible[-edge:] = False
    eligible[:, :edge] = eligible[:, -edge:] = False
    return choose_pairs(eligible, settings.pairs, settings.min_pair_m / resolution,
                        np.random.default_rng([seed, len(robot)]))
