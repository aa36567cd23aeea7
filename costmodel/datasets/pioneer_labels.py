"""The traversability label of the source paper (Chavez-Garcia et al. 2018) for the public Pioneer
runs: did the robot advance along its heading within a short horizon (``costmodel.datasets.pioneer``
imports the runs, its ``pose_labels`` maps this label to their poses, and the import stores it as
their ``traversable`` label, inverted: 1 not traversable). The rule is ``costmodel.core.traversability``'s, on the CSV's rows as the paper's
script applies it, with the script's exclusions."""

from __future__ import annotations

import numpy as np

from costmodel.core.traversability import heading_advance


LABEL_ROWS = 75          # the label looks this many CSV rows ahead (~1.9 s at the CSVs' ~25 ms rows)
LABEL_ADVANCE_M = 0.10   # ... and calls a row traversable when the robot advanced more than this
LABEL_TIME_S = (2.0, 18.0)   # rows outside this TIMESTAMP window are not labelled
LABEL_MAX_ANGLE_RAD = 2.0    # nor rows with |roll| or |pitch| above this (flipped over)


def paper_advance(columns: dict[str, np.ndarray]) -> np.ndarray:
    """The advance (m) the source paper's label thresholds, for each CSV row (float ``[rows]``):
    the robot's displacement over the next :data:`LABEL_ROWS` rows projected on its heading at the
    row; NaN where the row is unlabelled (a TIMESTAMP outside :data:`LABEL_TIME_S`, fewer rows
    ahead, or |roll| or |pitch| above :data:`LABEL_MAX_ANGLE_RAD`). ``columns``: ``pioneer.read_run_csv``."""
    t, x, y, yaw = columns["t"], columns["x"], columns["y"], columns["yaw"]
    advance = np.full(t.shape, np.nan)
    n = t.size - LABEL_ROWS
    if n <= 0:
        return advance
    ahead = heading_advance(x[:n], y[:n], yaw[:n], x[LABEL_ROWS:], y[LABEL_ROWS:])
    keep = ((t[:n] >= LABEL_TIME_S[0]) & (t[:n] <= LABEL_TIME_S[1])
            & (np.abs(columns["roll"][:n]) <= LABEL_MAX_ANGLE_RAD) & (np.abs(columns["pitch"][:n]) <= LABEL_MAX_ANGLE_RAD))
    advance[:n][keep] = ahead[keep]
    return advance


def paper_labels(columns: dict[str, np.ndarray]) -> np.ndarray:
    """The label of Chavez-Garcia et al.'s dataset script for each CSV row (float ``[rows]``:
    1 traversable, 0 not, NaN unlabelled): traversable when :func:`paper_advance` exceeds
    :data:`LABEL_ADVANCE_M`, unlabelled where it is NaN."""
    advance = paper_advance(columns)
    return np.where(np.isfinite(advance), (advance > LABEL_ADVANCE_M).astype(float), np.nan)


def at_run_times(columns: dict[str, np.ndarray], rows: np.ndarray, t_run: np.ndarray) -> np.ndarray:
    """Per-row values ``rows`` of the CSV ``columns`` at the times ``t_run`` of the run imported
    from it (s from its first row): each time takes the value of the row nearest in time."""
    t = columns["t"]
    query = t_run + t[0]
    right = np.clip(np.searchsorted(t, query), 1, t.size - 1)
    nearest = np.where(np.abs(t[right - 1] - query) <= np.abs(t[right] - query), right - 1, right)
    return rows[nearest]


def labels_at(columns: dict[str, np.ndarray], t_run: np.ndarray) -> np.ndarray:
    """:func:`paper_labels` of the CSV ``columns`` at the times ``t_run`` of the run imported
    from it (:func:`at_run_times`)."""
    return at_run_times(columns, paper_labels(columns), t_run)
