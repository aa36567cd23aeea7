"""The cell budget: how large a map or an output may be, checked before anything is allocated.

One number bounds every map Terrex reads or builds, in the service and the CLI alike:
``max_cells`` map cells (rows × columns, whatever the number of layers; default 4096 × 4096).
An output (a costmap) may hold up to ``OUTPUT_FACTOR`` × that many values (K headings × σ
layer × rows × columns), and so may an input, all its arrays together (a map's layers, a
run's trajectory, a point cloud's fields). Readers check what an input *declares* (an HDF5
dataset's shape, an image header, a point cloud's extent ÷ resolution, an npy header, a JSON
shape) against the budget before they allocate or decompress anything of that size.

The budget in force is process-wide: ``TERREX_MAX_CELLS`` sets it at start-up, and the
service (``--max-cells``) and the CLI (``--max-cells``) set it with :func:`set_max_cells`.

A second number bounds the poses of one run (``TERREX_MAX_POSES``, default 1 000 000: 27.8 h
at the 10 Hz pose rate), checked from what a run file's ``/trajectory/t`` declares or from
the time a bag's trajectory spans, before anything of that length is allocated.
"""

from __future__ import annotations

import os

from costmodel.core.errors import TerrexError

DEFAULT_MAX_CELLS = 4096 * 4096
OUTPUT_FACTOR = 4
ENV_VAR = "TERREX_MAX_CELLS"
DEFAULT_MAX_POSES = 1_000_000
POSES_ENV_VAR = "TERREX_MAX_POSES"
VALUE_BYTES = 4  # a map value (float32): what the budget's values weigh as bytes


class BudgetError(TerrexError):
    """An input or output larger than the cell budget allows."""


def _from_env(variable: str = ENV_VAR, default: int = DEFAULT_MAX_CELLS, unit: str = "cells") -> int:
    raw = os.environ.get(variable)
    if raw is None or raw.strip() == "":
        return default
    try:
        value = int(raw)
    except ValueError:
        raise TerrexError(f"{variable} must be a positive integer number of {unit}, got {raw!r}") from None
    if value <= 0:
        raise TerrexError(f"{variable} must be a positive integer number of {unit}, got {raw!r}")
    return value


_max_cells: int | None = None
_max_poses: int | None = None


def max_cells() -> int:
    """The largest number of map cells (rows × columns) accepted anywhere."""
    global _max_cells
    if _max_cells is None:
        _max_cells = _from_env()
    return _max_cells


def _positive(value: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise TerrexError(f"the {what} must be a positive integer, got {value!r}")
    return value


def set_max_cells(cells: int) -> None:
    """Set the process-wide budget (``--max-cells``)."""
    global _max_cells
    _max_cells = _positive(cells, "cell budget")


def max_poses() -> int:
    """The most poses one run may hold (``TERREX_MAX_POSES``)."""
    global _max_poses
    if _max_poses is None:
        _max_poses = _from_env(POSES_ENV_VAR, DEFAULT_MAX_POSES, "poses")
    return _max_poses


def set_max_poses(poses: int) -> None:
    """Set the process-wide poses budget (a worker process inherits the service's)."""
    global _max_poses
    _max_poses = _positive(poses, "poses budget")


def max_input_bytes() -> int:
    """The most bytes one decompressed piece of an input may hold: the input budget's values
    (:data:`OUTPUT_FACTOR` × the cell budget) as float32 (268 MB at the default budget)."""
    return OUTPUT_FACTOR * max_cells() * VALUE_BYTES


def check_poses(poses: float, what: str) -> None:
    """Refuse a run that declares more than :func:`max_poses` poses (also NaN or infinite)."""
    limit = max_poses()
    if not poses <= limit:
        raise BudgetError(f"{what}: {poses:.6g} poses exceed the poses budget of {limit} ({POSES_ENV_VAR})")


def check_map_cells(rows: float, cols: float, what: str, layers: int = 1) -> None:
    """Refuse a map of ``rows`` × ``cols`` cells over the budget (or not positive), or whose
    ``layers`` layers together hold more than an input may (:func:`check_input_values`).

    ``rows`` and ``cols`` may be floats (a declared extent ÷ resolution), so an absurd
    declaration gives this error, not an overflow. ``what`` names the input in the message.
    """
    limit = max_cells()
    if not (rows >= 1 and cols >= 1):
        raise BudgetError(f"{what}: a map must have at least one row and one column, got {rows:.6g} x {cols:.6g}")
    if rows * cols > limit:
        raise BudgetError(f"{what}: {rows:.6g} x {cols:.6g} cells exceed the cell budget of {limit} "
                          f"cells ({ENV_VAR} / --max-cells)")
    if layers > 1:
        check_input_values(float(layers) * rows * cols, f"{what} ({layers} layers of {rows:.6g} x {cols:.6g} cells)")


def check_input_values(values: float, what: str) -> None:
    """Refuse an input whose arrays together declare more than ``OUTPUT_FACTOR`` × the
    budget values (a map's layers, a run's trajectory and costs, a point cloud's fields)."""
    limit = OUTPUT_FACTOR * max_cells()
    if not values <= limit:  # also NaN
        raise BudgetError(f"{what}: {values:.6g} values exceed the input budget of {limit} "
                          f"({OUTPUT_FACTOR} x the cell budget, {ENV_VAR} / --max-cells)")


def check_output_values(values: float, what: str) -> None:
    """Refuse an output of more than ``OUTPUT_FACTOR`` × the budget values."""
    limit = OUTPUT_FACTOR * max_cells()
    if values > limit:
        raise BudgetError(f"{what}: {values:.6g} values exceed the output budget of {limit} "
                          f"({OUTPUT_FACTOR} x the cell budget, {ENV_VAR} / --max-cells)")
