"""Checking the Pioneer heightmaps against the runs (``costmodel.datasets.pioneer``): the body
pitch and roll the robot measured against the slope of the heightmap under its footprint, for
each candidate image-to-world mapping (:func:`tilt_correlations`), and a heightmap's height
from the size of the measured tilt (:func:`fit_height_scale`; docs/pioneer.md)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from costmodel.core.costs import tilt_deg
from costmodel.core.errors import FormatError
from costmodel.core.robots import get_robot
from costmodel.core.terrain_map import TerrainMap
from costmodel.datasets.pioneer import (MAPPINGS, MIN_DURATION_S, ROBOT, TIPPED_DEG, area_of, elevation_at,
                                        height_scales, read_heightmap, read_run_csv)
from costmodel.io.importers.binning import resample_max


def footprint_slopes(terrain: TerrainMap, x: np.ndarray, y: np.ndarray, yaw: np.ndarray,
                     footprint: tuple[float, float] | None = None,
                     samples: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """Slopes (m/m) of the plane fitted to the terrain under a robot footprint at each pose.

    ``footprint`` is (length, width) in metres (default: the Pioneer's); the plane is a
    least-squares fit to ``samples × samples`` bilinear elevations on the footprint
    rectangle, oriented by ``yaw``. Returns the rise per metre forward (along the heading)
    and to the left. For a robot resting on that plane, ROS's ZYX angles are
    ``pitch = -atan(forward)`` (nose down is positive) and ``roll = atan(left)``.
    """
    length, width = footprint or get_robot(ROBOT).footprint
    along, across = np.meshgrid(np.linspace(-length / 2, length / 2, samples),
                                np.linspace(-width / 2, width / 2, samples), indexing="ij")
    along, across = along.ravel(), across.ravel()
    cos, sin = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    px = np.asarray(x)[:, None] + cos * along - sin * across
    py = np.asarray(y)[:, None] + sin * along + cos * across
    z = elevation_at(terrain, px, py)
    return z @ along / (along @ along), z @ across / (across @ across)


def tilt_pairs(data_dir: str | os.PathLike, *, pattern: str = "*.csv", mapping: str = "readme",
               resolution: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Predicted and measured body angles (rad) of the resting poses of ``runs/<pattern>``.

    Returns two ``[2, n]`` arrays, rows (pitch, roll): the prediction from the terrain slope
    under the footprint (:func:`footprint_slopes`, ROS signs) for heightmap ``mapping``, and
    the CSV's measured angles. Poses tilted more than ``TIPPED_DEG`` (tipped over, no longer
    resting on the terrain under them) are left out; so are runs shorter than
    ``MIN_DURATION_S``. ``resolution`` None uses the full-resolution heightmap, otherwise
    the max-resampled map that run files store.
    """
    return _tilt_pairs(Path(data_dir), _read_runs(Path(data_dir), pattern), mapping, resolution)


def tilt_correlations(data_dir: str | os.PathLike, *, pattern: str = "*.csv",
                      mappings: tuple[str, ...] = tuple(MAPPINGS),
                      resolution: float | None = None) -> dict[str, dict[str, float]]:
    """Pearson correlations of measured with predicted pitch and roll, per heightmap mapping.

    See :func:`tilt_pairs`. A negative value means the data follow the opposite sign
    convention. Returns ``{mapping: {"pitch", "roll", "pitch_vs_roll_column",
    "roll_vs_pitch_column", "n"}}``; the two cross terms are for the reading in which the
    CSV's roll and pitch columns are swapped.
    """
    data_dir = Path(data_dir)
    runs = _read_runs(data_dir, pattern)
    result: dict[str, dict[str, float]] = {}
    for mapping in mappings:
        predicted, measured = _tilt_pairs(data_dir, runs, mapping, resolution)
        r = np.corrcoef(np.concatenate([predicted, measured]))
        result[mapping] = {"pitch": float(r[0, 2]), "roll": float(r[1, 3]),
                           "pitch_vs_roll_column": float(r[0, 3]), "roll_vs_pitch_column": float(r[1, 2]),
                           "n": int(predicted.shape[1])}
    return result


def _read_runs(data_dir: Path, pattern: str) -> list[tuple[str, dict[str, np.ndarray]]]:
    runs = []
    for csv_path in sorted((data_dir / "runs").glob(pattern)):
        columns = read_run_csv(csv_path)
        if columns["t"].size >= 2 and np.ptp(columns["t"]) >= MIN_DURATION_S:
            runs.append((area_of(csv_path), columns))
    if not runs:
        raise FormatError(f"{data_dir / 'runs'}: no run of at least {MIN_DURATION_S} s matches {pattern!r}")
    return runs


def _tilt_pairs(data_dir: Path, runs: list[tuple[str, dict[str, np.ndarray]]], mapping: str,
                resolution: float | None) -> tuple[np.ndarray, np.ndarray]:
    scales = height_scales(data_dir)
    maps: dict[str, TerrainMap] = {}
    predicted, measured = [], []
    for area, c in runs:
        if area not in maps:
            terrain = read_heightmap(data_dir / "heightmaps" / f"{area}.png", scales[area]["z"], mapping)
            maps[area] = terrain if resolution is None else resample_max(terrain, resolution)
        forward, left = footprint_slopes(maps[area], c["x"], c["y"], c["yaw"])
        resting = tilt_deg(c["roll"], c["pitch"]) < TIPPED_DEG
        predicted.append(np.stack([-np.arctan(forward), np.arctan(left)])[:, resting])
        measured.append(np.stack([c["pitch"], c["roll"]])[:, resting])
    return np.concatenate(predicted, axis=1), np.concatenate(measured, axis=1)


# --- a heightmap's height from the measured tilt ---------------------------------------------

SCALE_CANDIDATES_M = tuple(round(0.05 * k, 2) for k in range(1, 61))   # 0.05 .. 3.0 m


def fit_height_scale(data_dir: str | os.PathLike, area: str, *,
                     candidates: tuple[float, ...] = SCALE_CANDIDATES_M, pattern: str | None = None) -> dict:
    """How well each candidate height ``Z`` of heightmap ``area`` explains the body tilt its
    runs measured: ``{"best": Z, "gain": g, "rms_deg": {Z: rms}, "n": poses}``.

    A wheeled robot resting on the terrain pitches and rolls with the slope under its
    footprint (:func:`footprint_slopes`), and that slope scales with ``Z``: the prediction for
    height ``Z`` is ``pitch = -atan(Z · forward₁)``, ``roll = atan(Z · left₁)`` with the slopes
    ``forward₁, left₁`` of the heightmap at ``Z`` = 1 m. ``rms_deg`` is the root mean square of
    measured minus predicted pitch and roll (both angles pooled, degrees) over the resting
    poses (tilt below ``TIPPED_DEG``) of the runs ``runs/<area>_*.csv`` (or ``pattern``);
    ``best`` the candidate with the smallest; ``gain`` the least-squares factor ``g`` of
    ``measured ≈ g · (-forward₁, left₁)`` (the height at which small tilts fit best).
    Correlations cannot tell heights apart (they hardly change with a scale); the size of the
    tilt can. On maps of thin obstacles (bars, rails, holes) both are biased, by a factor
    that depends on the kind of map: docs/pioneer.md compares them with the known heights.
    """
    data_dir = Path(data_dir)
    runs = _read_runs(data_dir, pattern or f"{area}_*.csv")
    terrain = read_heightmap(data_dir / "heightmaps" / f"{area}.png", 1.0)
    slopes, measured = [], []
    for _, c in runs:
        forward, left = footprint_slopes(terrain, c["x"], c["y"], c["yaw"])
        resting = tilt_deg(c["roll"], c["pitch"]) < TIPPED_DEG
        slopes.append(np.stack([-forward, left])[:, resting])
        measured.append(np.stack([c["pitch"], c["roll"]])[:, resting])
    unit, angles = np.concatenate(slopes, axis=1), np.concatenate(measured, axis=1)
    rms = {float(z): float(np.degrees(np.sqrt(np.mean((angles - np.arctan(z * unit)) ** 2)))) for z in candidates}
    gain = float(np.sum(unit * angles) / np.sum(unit * unit))
    return {"best": min(rms, key=rms.get), "gain": gain, "rms_deg": rms, "n": int(unit.shape[1])}
