"""Windows of a map around cells, which windows are scored, and training samples from runs.

**Centre convention.** The window of cell ``(r, c)`` for a width of ``w`` cells covers rows
``r - w//2 … r - w//2 + w - 1`` and the same columns. For odd ``w`` the cell is the true
centre; for even ``w`` (8, 16) it is the upper-right one of the four middle cells (rows grow
with y, columns with x; index ``w//2`` of ``0 … w-1`` counted from the window's lower-left
corner). Training samples, ``CostModel.score_cells`` and ``CostModel.costmap`` all use it.

**Scored windows.** A cell gets a cost only when its window lies entirely on the map and at
most ``max_unknown_fraction`` of the window's ``w²`` cells are unknown (NaN in any of the
model's layers); every other cell is NaN in a costmap and dropped from training. Unknown cells
inside an accepted window are filled at the feature level (``costmodel.model.features``).

**Frames.** A model's windows are in the ``map`` frame (the map's own grid, above) or in the
``robot`` frame: the map resampled on a grid rotated to the pose's heading, the same
convention on the rotated grid, optionally ``ahead`` cells forward (``costmodel.model.oriented``
gives the exact rule). Training samples take each pose's yaw; scoring takes a heading bin's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from costmodel.core.traversability import TRAVERSABLE
from costmodel.core.errors import TerrexError
from costmodel.model.derived import derived_of, model_stack
from costmodel.model.features import compute_features, feature_channels, unknown_cells
from costmodel.model.oriented import DEFAULT_HEADINGS, bin_heading, heading_windows
from costmodel.core.robots import check_frame
from costmodel.core.run import Run

DEFAULT_MAX_UNKNOWN_FRACTION = 0.25


def max_unknown_cells(window: int, fraction: float) -> int:
    """How many unknown cells an accepted window of ``window × window`` cells may hold."""
    if not 0.0 <= fraction <= 1.0:
        raise TerrexError(f"max_unknown_fraction must be in [0, 1], got {fraction}")
    return int(math.floor(fraction * window * window + 1e-9))


def window_start(index: np.ndarray | int, window: int) -> np.ndarray | int:
    """First row (or column) of the window of cells at row (or column) ``index``."""
    return index - window // 2


def windows_on_map(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int], window: int) -> np.ndarray:
    """Boolean mask: the windows of cells ``(rows, cols)`` lie entirely on a map of ``shape``."""
    r0 = window_start(np.asarray(rows), window)
    c0 = window_start(np.asarray(cols), window)
    return (r0 >= 0) & (c0 >= 0) & (r0 + window <= shape[0]) & (c0 + window <= shape[1])


def unknown_counts(unknown: np.ndarray, window: int) -> np.ndarray:
    """Unknown cells (true flags of ``[H, W]``) in every on-map window: ``[H-w+1, W-w+1]`` ints,
    entry ``(i, j)`` for the window whose lower-left cell is ``(i, j)`` (exact integer box sums)."""
    # int32 sums are exact up to 2³¹ cells (far above the cell budget) and ~3x faster than int64
    kind = np.int32 if unknown.size < 2**31 else np.int64
    table = np.zeros((unknown.shape[0] + 1, unknown.shape[1] + 1), dtype=kind)
    np.cumsum(np.cumsum(unknown, axis=0, dtype=kind), axis=1, out=table[1:, 1:])
    return (table[window:, window:] - table[:-window, window:]
            - table[window:, :-window] + table[:-window, :-window])


def _windows_at(array: np.ndarray, r0: np.ndarray, c0: np.ndarray, size: int) -> np.ndarray:
    """Copies of the ``size × size`` blocks of ``[C, H, W]`` with lower-left corners ``(r0, c0)``."""
    view = sliding_window_view(array, (size, size), axis=(1, 2))   # [C, H-size+1, W-size+1, size, size]
    return np.ascontiguousarray(view[:, r0, c0].transpose(1, 0, 2, 3))


def cell_windows(cells: np.ndarray, rows: np.ndarray, cols: np.ndarray, window: int) -> np.ndarray:
    """The windows of cells ``(rows, cols)``: ``[N, C, w, w]`` from ``[C, H, W]`` (every window
    must lie on the map; see :func:`windows_on_map`)."""
    return _windows_at(cells, window_start(np.asarray(rows), window), window_start(np.asarray(cols), window), window)


def corner_windows(features: np.ndarray, rows: np.ndarray, cols: np.ndarray, window: int) -> np.ndarray:
    """The corner features of the windows of cells ``(rows, cols)``: ``[N, Cf, w-1, w-1]`` cut
    from a whole map's ``[Cf, H-1, W-1]`` — equal to computing them from each window alone."""
    return _windows_at(features, window_start(np.asarray(rows), window),
                       window_start(np.asarray(cols), window), window - 1)


@dataclass
class SampleSet:
    """Training or evaluation samples: window features → measured cost.

    ``features``: float32 ``[N, Cf, w-1, w-1]`` with channels ``channels``; ``costs``: float32
    ``[N]``; ``runs``: index of the run each sample came from; ``dropped``: poses left out, by
    reason (``off_map``: the window leaves the map; ``unknown``: too many unknown cells;
    ``bad_cost``: a cost that is not a positive finite number, or an unlabelled pose of the
    ``traversable`` label); ``yaw``: float64 ``[N]`` each
    sample's heading in radians (the pose's measured yaw; with ``average_cells`` the circular
    mean of the poses averaged), what a heading-aware model (``costmodel.model.fourier``) is
    trained at; None for samples made without it. ``cells``: int64 ``[N, 2]``, the first row and
    column of each map-frame sample's window on its run's map (so that the windows of one run
    can be put back together into the map's crop they overlap in, ``costmodel.learn.crops``);
    None for robot-frame samples and samples made without it.
    """

    features: np.ndarray
    costs: np.ndarray
    runs: np.ndarray
    channels: list[str]
    window: int
    dropped: dict[str, int] = field(default_factory=lambda: {"off_map": 0, "unknown": 0, "bad_cost": 0})
    yaw: np.ndarray | None = None
    cells: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.costs.shape[0])

    def subset(self, mask: np.ndarray) -> SampleSet:
        """The samples where ``mask`` is true (``dropped`` is kept as it was)."""
        return SampleSet(self.features[mask], self.costs[mask], self.runs[mask], list(self.channels),
                         self.window, dict(self.dropped), None if self.yaw is None else self.yaw[mask],
                         None if self.cells is None else self.cells[mask])


def extract_samples(runs: Sequence[Run], *, channels: Sequence[str], window: int, cost: str,
                    max_unknown_fraction: float = DEFAULT_MAX_UNKNOWN_FRACTION,
                    average_cells: bool = False, scales: dict[str, float] | None = None,
                    frame: str = "map", ahead: int = 0, per_heading: bool = False) -> SampleSet:
    """Samples of ``runs``: for each pose, the window of ``window`` cells centred on the pose's
    cell (centre convention above) → the pose's ``cost``, with the pose's yaw (``SampleSet.yaw``).
    ``frame="robot"``: the window on the grid rotated to the pose's yaw, ``ahead`` cells forward
    (``costmodel.model.oriented``). With ``average_cells``, the poses of one run that fall in one
    cell (robot frame, or ``per_heading`` for a heading-aware map-frame model: one cell and one
    of 16 heading bins, at the circular mean of their yaws) become one sample with their mean
    cost. Poses whose window leaves the map or holds too many unknown cells, or whose cost is
    not positive, are dropped and counted. Map frame: features (colour ``scales`` as in
    ``compute_features``) are computed once per map and the windows cut from them with stride
    tricks; robot frame: from each resampled window."""
    if not runs:
        raise TerrexError("no runs given")
    check_frame(frame, ahead, window)
    limit = max_unknown_cells(window, max_unknown_fraction)
    names = feature_channels(channels)
    dropped = {"off_map": 0, "unknown": 0, "bad_cost": 0}
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    for index, run in enumerate(runs):
        cells = model_stack(run.map, channels, derived_of(channels))
        rows, cols = run.pose_cells()
        yaw = run.trajectory.yaw
        costs = run.cost(cost)
        # a cost is positive; the traversability label is 0 (traversable) or 1
        good_cost = np.isfinite(costs) & ((costs > 0) if cost != TRAVERSABLE else (costs >= 0))
        dropped["bad_cost"] += int((~good_cost).sum())
        rows, cols, yaw, costs = rows[good_cost], cols[good_cost], yaw[good_cost], costs[good_cost]
        if average_cells:
            rows, cols, yaw, costs = _average_per_cell(rows, cols, yaw, costs, frame == "robot" or per_heading)
        if frame == "map":
            on_map = windows_on_map(rows, cols, run.map.shape, window)
            dropped["off_map"] += int((~on_map).sum())
            rows, cols, yaw, costs = rows[on_map], cols[on_map], yaw[on_map], costs[on_map]
            if rows.size == 0:
                continue
            counts = unknown_counts(unknown_cells(cells), window)
            known = counts[window_start(rows, window), window_start(cols, window)] <= limit
            dropped["unknown"] += int((~known).sum())
            rows, cols, yaw, costs = rows[known], cols[known], yaw[known], costs[known]
            features = corner_windows(compute_features(cells, channels, run.map.resolution, scales),
                                      rows, cols, window)
            starts = np.stack([window_start(rows, window), window_start(cols, window)], axis=1)
        else:
            windows, outside = heading_windows(cells, run.map, rows, cols, yaw, window, ahead)
            on_map = ~outside.any(axis=(1, 2))
            known = unknown_cells(windows).sum(axis=(1, 2)) <= limit
            dropped["off_map"] += int((~on_map).sum())
            dropped["unknown"] += int((on_map & ~known).sum())
            costs, yaw = costs[on_map & known], yaw[on_map & known]
            features = compute_features(windows[on_map & known], channels, run.map.resolution, scales)
            starts = np.full((costs.size, 2), -1)
        parts.append((features, costs.astype(np.float32), np.full(costs.shape, index, dtype=np.int64),
                      np.asarray(yaw, dtype=np.float64), np.asarray(starts, dtype=np.int64)))
    if not parts:
        parts.append((np.zeros((0, len(names), window - 1, window - 1), dtype=np.float32),
                      np.zeros(0, dtype=np.float32), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.float64),
                      np.zeros((0, 2), dtype=np.int64)))
    features = np.concatenate([part[0] for part in parts])
    return SampleSet(features, np.concatenate([part[1] for part in parts]),
                     np.concatenate([part[2] for part in parts]), names, window, dropped,
                     np.concatenate([part[3] for part in parts]),
                     np.concatenate([part[4] for part in parts]) if frame == "map" else None)


def _average_per_cell(rows: np.ndarray, cols: np.ndarray, yaw: np.ndarray, costs: np.ndarray,
                      per_heading: bool) -> tuple[np.ndarray, ...]:
    """One entry per distinct cell (``per_heading``: per cell and heading bin of
    :data:`~costmodel.model.oriented.DEFAULT_HEADINGS`), with the mean cost of the poses in it and
    the circular mean of their yaws (first-visit order)."""
    keys = [rows, cols]
    if per_heading:
        width = bin_heading(1, DEFAULT_HEADINGS)
        keys.append(np.floor(np.mod(yaw + width / 2, 2 * np.pi) / width).astype(np.int64) % DEFAULT_HEADINGS)
    unique, first, inverse = np.unique(np.stack(keys, axis=1), axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(first)
    means = (np.bincount(inverse, weights=costs) / np.bincount(inverse))[order]
    mean_yaw = np.arctan2(np.bincount(inverse, weights=np.sin(yaw)), np.bincount(inverse, weights=np.cos(yaw)))[order]
    return unique[order, 0], unique[order, 1], mean_yaw, means
