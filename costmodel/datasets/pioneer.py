"""The public Pioneer 3AT runs (Chavez-Garcia et al. 2018, ``data/chavez2018``) as Terrex run files.

Each CSV is a 20 s Gazebo roll-out over one 513 × 513 heightmap spanning 10 m × 10 m
centred on the simulation origin. The heightmap's pixels are height samples spaced
10 m / 512 (pixel column ``c`` at ``x = -5 + c * 10 / 512``, row ``r`` at
``y = 5 - r * 10 / 512``: image row 0 is the highest y), 8-bit, ``height = grey / 255 · Z``
m, with ``Z`` the height of a white pixel in the authors' Gazebo world of that heightmap
(``heightmaps/height_scales.csv``; :func:`height_scales`).
That mapping is the one the data supports: ``costmodel.datasets.pioneer_tilt`` compares the
body pitch and roll the robot measured with the slope of the heightmap under its footprint,
for this mapping and its flips, transpositions and sign conventions (docs/pioneer.md), and
fits a heightmap's height from them. ``costmodel.datasets.pioneer_labels`` has the source
paper's traversability label of each pose.

A run file keeps the heightmap resampled to the maximal elevation per 0.075 m cell
(:func:`costmodel.io.importers.resample_max`), the ``S_`` poses resampled to
:data:`costmodel.core.run.POSE_RATE_HZ`, ``v_cmd = 0.15`` m/s, and the costs of
:func:`costmodel.core.costs.compute_costs` for the robot's methods, and as its ``traversable``
label the source paper's (``costmodel.datasets.pioneer_labels``).
"""

from __future__ import annotations

import csv
import os
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy import ndimage

from costmodel.core.costs import compute_costs
from costmodel.core.traversability import TRAVERSABLE
from costmodel.datasets.pioneer_labels import at_run_times, labels_at, paper_advance
from costmodel.core.errors import FormatError
from costmodel.io.h5files import write_run
from costmodel.io.importers.binning import resample_max
from costmodel.io.importers.heightmap import read_heightmap_image
from costmodel.core.robots import get_robot
from costmodel.core.run import POSE_RATE_HZ, Run, Trajectory
from costmodel.core.terrain_map import ELEVATION, TerrainMap

ROBOT = "pioneer3at"
V_CMD = 0.15          # m/s, the authors' constant forward command
AREA_SIZE_M = 10.0    # the heightmap spans [-5, 5] m in x and y
HEIGHT_SCALES_FILE = "height_scales.csv"   # in heightmaps/: heightmap,height_of_white_m,source
# Heightmaps the data's scale file gives no height for, with the height Terrex decided from the
# data: the one under which the measured body tilt best follows the terrain under the robot
# (fit_height_scale; docs/pioneer.md "Heights" gives the evidence and how it was checked on
# the maps whose height is known).
INFERRED_HEIGHT_SCALES_M = {"bars3": 0.3}
# Runs shorter than this are skipped: the velocity cost looks 1 s around each pose.
MIN_DURATION_S = 1.0
# Poses tilted more than this have tipped over and no longer rest on the terrain under them.
TIPPED_DEG = 45.0
# CSV column of each trajectory field (the authors' simulation-frame ``S_`` columns).
CSV_COLUMNS = {"t": "TIMESTAMP", "x": "S_RCP_X", "y": "S_RCP_Y",
               "roll": "S_RCO_A", "pitch": "S_RCO_B", "yaw": "S_RCO_G"}
_RUN_NAME = re.compile(r"^(?P<area>.+)_(?:training|evaluation)_\d+$")

# Candidate heightmap-to-world mappings: each turns the image (row 0 = top) into a Terrex
# array (row 0 = lowest y, column 0 = lowest x). "readme" is the authors' mapping.
MAPPINGS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "readme": lambda image: image[::-1],
    "flipped_y": lambda image: image,
    "flipped_x": lambda image: image[::-1, ::-1],
    "rotated_180": lambda image: image[:, ::-1],
    "transposed": lambda image: image[::-1].T,
    "transposed_flipped_y": lambda image: image.T,
    "transposed_flipped_x": lambda image: image[::-1, ::-1].T,
    "anti_transposed": lambda image: image[:, ::-1].T,
}


# --- reading ---------------------------------------------------------------------------------

def read_height_scales(data_dir: str | os.PathLike, required: bool = True) -> dict[str, float | None]:
    """``{heightmap: Z}`` from ``data_dir/heightmaps/height_scales.csv`` (Z in metres: the
    height of a white pixel; None where the file lists a heightmap without a height); a
    missing file is an error when ``required``, else no heights."""
    path = Path(data_dir) / "heightmaps" / HEIGHT_SCALES_FILE
    if not path.is_file() and not required:
        return {}
    if not path.is_file():
        raise FormatError(f"{path} is missing: it gives each heightmap's height (pass --height-scale NAME=Z "
                          f"for every heightmap instead)")
    scales: dict[str, float | None] = {}
    with path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        if reader.fieldnames is None or not {"heightmap", "height_of_white_m"} <= set(reader.fieldnames):
            raise FormatError(f"{path}: expected the columns heightmap,height_of_white_m")
        for line, row in enumerate(reader, start=2):
            text = (row["height_of_white_m"] or "").strip()
            try:
                scales[row["heightmap"].strip()] = check_height_scale(float(text), f"{path}:{line}") if text else None
            except ValueError:
                raise FormatError(f"{path}:{line}: height {text!r} is not a number") from None
    return scales


def check_height_scale(value: float, what: str) -> float:
    """``value`` as a height scale (a positive, finite number of metres); FormatError otherwise."""
    if not (np.isfinite(value) and 0 < value <= 100):
        raise FormatError(f"{what}: a heightmap's height must be a positive number of metres (at most 100), "
                          f"got {value}")
    return float(value)


def height_scales(data_dir: str | os.PathLike, overrides: dict[str, float] | None = None) -> dict[str, dict]:
    """Every heightmap's height as the import uses it: ``{name: {"z": metres, "from": how}}``,
    ``how`` one of ``"override"`` (``overrides``, e.g. ``--height-scale``), ``"height_scales.csv"``
    or ``"inferred"`` (:data:`INFERRED_HEIGHT_SCALES_M`); heightmaps with none of these are
    absent (importing a run on one is an error that names it)."""
    found = {name: {"z": z, "from": HEIGHT_SCALES_FILE}
             for name, z in read_height_scales(data_dir, required=not overrides).items() if z is not None}
    for name, z in INFERRED_HEIGHT_SCALES_M.items():
        found.setdefault(name, {"z": z, "from": "inferred"})
    for name, z in (overrides or {}).items():
        found[name] = {"z": check_height_scale(z, f"height scale of {name}"), "from": "override"}
    return found


def read_heightmap(path: str | os.PathLike, height_scale: float, mapping: str = "readme") -> TerrainMap:
    """A Chavez heightmap at its own sample spacing, in the world frame of its runs, with
    elevation = grey (0-1) × ``height_scale`` metres.

    Cell centres sit on the height samples (spacing ``10 / (n - 1)`` m), so the map's outer
    edges lie half a sample beyond ±5 m.
    """
    image = read_heightmap_image(path) * height_scale
    if image.shape[0] != image.shape[1]:
        raise FormatError(f"{path}: a Pioneer heightmap must be square, got {image.shape}")
    spacing = AREA_SIZE_M / (image.shape[0] - 1)
    corner = -AREA_SIZE_M / 2 - spacing / 2
    return TerrainMap({ELEVATION: MAPPINGS[mapping](image)}, spacing, corner, corner, "world")


def read_run_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The trajectory columns of one run CSV (keys of :data:`CSV_COLUMNS`), float64 ``[rows]``."""
    path = Path(path)
    with path.open(newline="") as handle:
        header = next(csv.reader(handle), None)
        if header is None:
            raise FormatError(f"{path}: empty file (no CSV header)")
        header = [name.strip() for name in header]
        for column in CSV_COLUMNS.values():
            if column not in header:
                raise FormatError(f"{path}: column {column} is missing")
        lines = [line for line in handle.read().splitlines() if line.strip()]
    table = np.zeros((0, len(CSV_COLUMNS)))
    if lines:
        try:
            table = np.loadtxt(lines, delimiter=",", ndmin=2, usecols=[header.index(c) for c in CSV_COLUMNS.values()])
        except ValueError as exc:
            raise FormatError(f"{path}: malformed CSV row ({exc})") from None
    return {field: table[:, k] for k, field in enumerate(CSV_COLUMNS)}


def area_of(csv_path: str | os.PathLike) -> str:
    """The heightmap name of a run CSV: ``bars1_training_3.csv`` → ``bars1``."""
    stem = Path(csv_path).stem
    match = _RUN_NAME.match(stem)
    if not match:
        raise FormatError(f"{csv_path}: run files are named NAME_training_K.csv or NAME_evaluation_K.csv")
    return match["area"]


# --- conversion ------------------------------------------------------------------------------

def _unwrap_interp(t_new: np.ndarray, t: np.ndarray, angle: np.ndarray) -> np.ndarray:
    wrapped = np.interp(t_new, t, np.unwrap(angle))
    return (wrapped + np.pi) % (2 * np.pi) - np.pi


def elevation_at(terrain: TerrainMap, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear elevation of ``terrain`` at world points (clamped to the map's edge)."""
    rows = (np.asarray(y) - terrain.origin_y) / terrain.resolution - 0.5
    cols = (np.asarray(x) - terrain.origin_x) / terrain.resolution - 0.5
    values = ndimage.map_coordinates(terrain.layer(ELEVATION), [np.ravel(rows), np.ravel(cols)],
                                     order=1, mode="nearest")
    return values.reshape(np.shape(rows))


def pioneer_trajectory(columns: dict[str, np.ndarray], heightmap: TerrainMap,
                       rate_hz: float = POSE_RATE_HZ, v_cmd: float = V_CMD) -> Trajectory:
    """The CSV poses resampled to ``rate_hz`` (linear; angles unwrapped first).

    Repeated timestamps keep their first row. ``z`` is the heightmap's elevation under the
    robot (the CSV's ``S_RCP_Z`` is a constant and says nothing about the terrain).
    """
    t, first = np.unique(columns["t"], return_index=True)
    t_new = t[0] + np.arange(int(np.floor((t[-1] - t[0]) * rate_hz + 1e-9)) + 1) / rate_hz
    x = np.interp(t_new, t, columns["x"][first])
    y = np.interp(t_new, t, columns["y"][first])
    angles = {name: _unwrap_interp(t_new, t, columns[name][first]) for name in ("roll", "pitch", "yaw")}
    return Trajectory(t=t_new - t_new[0], x=x, y=y, z=elevation_at(heightmap, x, y),
                      v_cmd=np.full(t_new.shape, v_cmd), **angles)


def pioneer_run(csv_path: str | os.PathLike, heightmap: TerrainMap, grid: TerrainMap,
                v_cmd: float = V_CMD) -> Run | None:
    """The run file content of one CSV; None when the run is shorter than ``MIN_DURATION_S``.

    ``heightmap`` is the full-resolution map (for ``z``), ``grid`` the 0.075 m map stored.
    """
    columns = read_run_csv(csv_path)
    if columns["t"].size < 2 or np.ptp(columns["t"]) < MIN_DURATION_S:
        return None
    if not all(np.isfinite(values).all() for values in columns.values()):
        raise FormatError(f"{csv_path}: the trajectory columns hold a non-numeric value")
    trajectory = pioneer_trajectory(columns, heightmap, v_cmd=v_cmd)
    robot = get_robot(ROBOT)
    costs = compute_costs(trajectory, robot.cost_methods)
    # the paper's own label (1 traversable) as the traversable label (1 not traversable)
    costs[TRAVERSABLE] = 1.0 - labels_at(columns, trajectory.t)
    return Run(robot=ROBOT, area=area_of(csv_path), source=f"chavez2018/{Path(csv_path).name}",
               map=grid, trajectory=trajectory, costs=costs)


def _source_csv(run: Run, data_dir: str | os.PathLike) -> dict[str, np.ndarray]:
    """The CSV columns an imported run came from: ``data_dir/runs/<name>`` of its ``source``."""
    name = run.source.removeprefix("chavez2018/")
    if name == run.source:
        raise FormatError(f"run {run.source!r} is not an imported chavez2018 run (source chavez2018/<csv name>)")
    return read_run_csv(Path(data_dir) / "runs" / name)


def pose_labels(run: Run, data_dir: str | os.PathLike) -> np.ndarray:
    """The source paper's label (``pioneer_labels.paper_labels``: 1 traversable) for each pose of
    an imported run (float ``[N]``): a pose takes the label of the CSV row nearest in time (the run's ``t`` plus the CSV's first
    TIMESTAMP). The CSV is ``data_dir/runs/<name>`` from the run's ``source``."""
    return labels_at(_source_csv(run, data_dir), run.trajectory.t)


def pose_advance(run: Run, data_dir: str | os.PathLike) -> np.ndarray:
    """The advance (m) the source paper's label thresholds at 0.10 m (``pioneer_labels.paper_advance``)
    for each pose of an imported run (float ``[N]``, NaN where unlabelled), matched to the CSV rows
    as :func:`pose_labels` matches them."""
    columns = _source_csv(run, data_dir)
    return at_run_times(columns, paper_advance(columns), run.trajectory.t)


def import_pioneer(data_dir: str | os.PathLike, out_dir: str | os.PathLike, *, pattern: str = "*.csv",
                   v_cmd: float = V_CMD, progress: bool = True, skipped: list[str] | None = None,
                   height_overrides: dict[str, float] | None = None,
                   heights_used: dict[str, dict] | None = None) -> list[Path]:
    """Write one run file ``out_dir/<csv stem>.h5`` per ``data_dir/runs/<pattern>`` CSV.

    ``data_dir`` holds ``runs/`` and ``heightmaps/``. Each heightmap's height comes from
    :func:`height_scales` (``height_overrides`` first, e.g. ``--height-scale``); a run on a
    heightmap with no height stops the import with an error naming it. The heights used are
    written into ``heights_used`` (``{name: {"z", "from"}}``). Runs shorter than ``MIN_DURATION_S``
    (the dataset has empty and near-empty CSVs) are skipped and their names appended to
    ``skipped``; a malformed CSV or a missing heightmap stops the import with a clear error.
    Shows a tqdm progress bar over files when ``progress`` (and stderr is a terminal).
    """
    from tqdm import tqdm

    data_dir, out_dir = Path(data_dir), Path(out_dir)
    runs_dir, maps_dir = data_dir / "runs", data_dir / "heightmaps"
    for folder in (runs_dir, maps_dir):
        if not folder.is_dir():
            raise FormatError(f"{data_dir}: expected a Chavez 2018 data folder with runs/ and heightmaps/ "
                              f"({folder.name}/ is missing)")
    csv_paths = sorted(runs_dir.glob(pattern))
    if not csv_paths:
        raise FormatError(f"{runs_dir}: no run CSV matches {pattern!r}")
    scales = height_scales(data_dir, height_overrides)
    for area in sorted({area_of(path) for path in csv_paths}):
        if area not in scales:
            raise FormatError(f"heightmap {area!r} has no height: {maps_dir / HEIGHT_SCALES_FILE} gives none; "
                              f"pass --height-scale {area}=Z (metres of a white pixel)")
    resolution = get_robot(ROBOT).resolution
    maps: dict[str, tuple[TerrainMap, TerrainMap]] = {}
    written: list[Path] = []
    for csv_path in tqdm(csv_paths, desc="pioneer runs", unit="run", disable=None if progress else True):
        area = area_of(csv_path)
        if area not in maps:
            png = maps_dir / f"{area}.png"
            if not png.is_file():
                raise FormatError(f"{csv_path}: its heightmap {png} is missing")
            heightmap = read_heightmap(png, scales[area]["z"])
            maps[area] = (heightmap, resample_max(heightmap, resolution))
            if heights_used is not None:
                heights_used[area] = dict(scales[area])
        run = pioneer_run(csv_path, *maps[area], v_cmd=v_cmd)
        if run is None:
            if skipped is not None:
                skipped.append(csv_path.name)
            continue
        written.append(write_run(out_dir / f"{csv_path.stem}.h5", run))
    return written
