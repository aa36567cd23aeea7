"""The hand-made geometric cost model, ``builtin:geometric``: a costmap from the elevation alone,
no training, for any robot with a profile — what a user without data gets.

It follows the traversability filters of ETH's ``traversability_estimation`` (slope, step and
roughness filters against critical values, combined by an equal-weight sum), with the critical
values taken from the robot's physical limits and the footprint from its profile:

* **slope** θ: the gradient (central differences) of the footprint-mean elevation, in degrees;
  critical ``max_slope_deg``;
* **step** h: the relief under the footprint — max − min of the elevation minus its footprint
  mean (so a plane has no relief and a slope is not a step); critical ``max_step_m``, the
  highest obstacle the robot climbs;
* **roughness** ρ: the standard deviation of that detrended elevation under the footprint;
  critical ``max_step_m / 2`` (the deviation of a footprint standing half on a step of the
  critical height).

With penalties ``p = value / critical``: a cell where any ``p >= 1`` is untraversable and costs
``C_MAX`` (10, the ceiling of every cost method, a stuck robot); any other cell costs
``1 + (C_MAX − 1) · (p_slope + p_step + p_rough) / 3`` — 1 on level, smooth ground. The same
costmap serves every cost method of the robot (it ranks difficulty; it does not imitate one
method's numbers).

**Footprint.** ``r`` is half the footprint's larger side (half its width for a heading-aware
robot), the footprint a square of ``2·round(r / resolution) + 1`` cells a side (a disk's
stand-in for separable max / min / mean filters). A robot whose footprint is elongated (length ≥ ``ELONGATED`` × width: Spot,
1.1 × 0.5 m) is **heading-aware**: for heading bin k (centred on 2πk/K from +x,
counter-clockwise) the footprint is a square of side = width swept along the heading over the
length (squares every third of their side: the robot's body lying along the heading); its
relief and roughness are taken over that, the slope is heading-free. Such a model gives ``[K, H, W]``
costmaps; the others ``[H, W]``.

**Unknown cells** (NaN elevation) are left out of every filter (normalised convolution; max
and min over known cells). A cell is NaN (unknown to the planner, whose ``unknown_cost`` rule
applies) when it is unknown itself or more than ``max_unknown_fraction`` (0.25) of its
footprint square is unknown or off the map.

**Limits** (:data:`LIMITS`), not fitted on any data: Spot ±30° slopes and 30 cm steps (Boston
Dynamics' published figures); the Pioneer 3-AT a 35 % grade (19.3°) and 10 cm steps (its
published specification); Scarab II, which has no published figures, the 0.14 m obstacle its
body climbs (docs/simulator.md) and the 30° of a legged robot (Spot's rating).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage

from costmodel.core.costs import C_MAX
from costmodel.core.errors import ModelError
from costmodel.core.resample import same_grid
from costmodel.core.robots import RobotProfile, get_robot
from costmodel.core.terrain_map import ELEVATION, TerrainMap

BUILTIN_PREFIX = "builtin:"
GEOMETRIC = "builtin:geometric"
ELONGATED = 1.25                 # length / width from which a footprint is heading-aware
DEFAULT_HEADINGS = 16
MAX_UNKNOWN_FRACTION = 0.25


@dataclass(frozen=True)
class Limits:
    """A robot's physical limits the geometric model measures the terrain against."""

    max_slope_deg: float
    max_step_m: float
    source: str

    @property
    def max_roughness_m(self) -> float:
        return self.max_step_m / 2.0


LIMITS: dict[str, Limits] = {
    "scarab2": Limits(30.0, 0.14, "the 0.14 m obstacle its body climbs (docs/simulator.md); 30° as a legged robot "
                                  "(Spot's rating: Scarab II has no published figure)"),
    "spot": Limits(30.0, 0.30, "Boston Dynamics' published figures: slopes ±30°, steps 30 cm"),
    "pioneer3at": Limits(math.degrees(math.atan(0.35)), 0.10,
                         "the Pioneer 3-AT's published specification: 35 % grade, 10 cm step"),
}


class GeometricModel:
    """``builtin:geometric`` for one robot: the scoring interface of :class:`costmodel.model.cost_model.CostModel`
    (``costmap``, ``channels``, ``window``, ``resolution``, ``robot``, ``cost_method``,
    ``headings``, ``card``) with no network and no training."""

    def __init__(self, robot: str, *, cost: str | None = None, headings: int = DEFAULT_HEADINGS) -> None:
        profile = get_robot(robot)
        if robot not in LIMITS:
            raise ModelError(f"{GEOMETRIC} has no physical limits for robot {robot!r} (it knows "
                             f"{', '.join(LIMITS)})")
        cost = profile.default_cost if cost is None else cost
        if cost not in profile.cost_methods:
            raise ModelError(f"robot {robot!r} has no {cost!r} cost (its methods: {', '.join(profile.cost_methods)})")
        if isinstance(headings, bool) or not isinstance(headings, int) or headings < 1:
            raise ModelError(f"headings must be a positive integer, got {headings!r}")
        self._profile = profile
        self._cost = cost
        self.limits = LIMITS[robot]
        length, width = profile.footprint
        self._oriented = max(length, width) >= ELONGATED * min(length, width)
        self._headings = headings if self._oriented else None

    @property
    def name(self) -> str:
        return GEOMETRIC

    @property
    def robot(self) -> str:
        return self._profile.name

    @property
    def channels(self) -> list[str]:
        return [ELEVATION]

    @property
    def window(self) -> int:
        """The robot's window, cells (the footprint square is at most this wide)."""
        return self._profile.window

    @property
    def resolution(self) -> float:
        return self._profile.resolution

    @property
    def cost_method(self) -> str:
        return self._cost

    @property
    def headings(self) -> int | None:
        """K for a heading-aware robot (costmaps ``[K, H, W]`` with ``heading="all"``), else None."""
        return self._headings

    @property
    def max_unknown_fraction(self) -> float:
        return MAX_UNKNOWN_FRACTION

    @property
    def layer_names(self) -> tuple[str, ...]:
        """The layers of its costmaps: the cost (``"mean"``) alone, the model has no uncertainty."""
        return ("mean",)

    @property
    def card(self) -> dict:
        """What the model is, in the shape of a model card's main fields."""
        return copy.deepcopy({
            "name": GEOMETRIC, "architecture": "terrex-geometric-v1", "robot": self.robot,
            "channels": self.channels, "window": self.window, "resolution": self.resolution,
            "cost_method": self.cost_method, "headings": self.headings, "trained": False,
            "limits": {**asdict(self.limits), "max_roughness_m": self.limits.max_roughness_m},
            "footprint": list(self._profile.footprint), "c_max": C_MAX,
            "max_unknown_fraction": MAX_UNKNOWN_FRACTION,
        })

    def check_map(self, terrain: TerrainMap) -> None:
        """Raise ModelError when the map has no elevation or another resolution."""
        if ELEVATION not in terrain.layers:
            raise ModelError(f"{GEOMETRIC} needs an {ELEVATION!r} layer; the map has {', '.join(terrain.channels)}")
        if not same_grid(terrain.resolution, self.resolution):
            raise ModelError(f"map resolution {terrain.resolution:g} m does not fit {GEOMETRIC} for "
                             f"{self.robot} ({self.resolution:g} m per cell; resample the map)")

    def costmap(self, terrain: TerrainMap, *, heading: str | int = "min", layer: str = "mean",
                device: str | None = None) -> np.ndarray:
        """float32 costmap of ``terrain``: ``[H, W]`` for ``heading="min"`` (the cheapest
        heading) or a bin index, ``[K, H, W]`` for ``heading="all"`` (a heading-free robot's
        costmap is the same for every heading: ``all`` gives ``[H, W]``). ``layer="sigma"`` is
        refused: the model has no uncertainty. ``device`` is accepted and ignored (NumPy)."""
        self.check_map(terrain)
        _check_layer(layer)
        costs = geometric_costs(terrain.layer(ELEVATION), terrain.resolution, self._profile, self.limits,
                                self.headings)
        if costs.ndim == 2 or heading == "all":
            return costs
        if heading == "min":
            with np.errstate(invalid="ignore"):
                return np.fmin.reduce(costs, axis=0)
        if isinstance(heading, bool) or not isinstance(heading, (int, np.integer)) or not 0 <= heading < costs.shape[0]:
            raise ModelError(f"heading must be 'min', 'all' or a bin index 0..{costs.shape[0] - 1}, got {heading!r}")
        return costs[int(heading)]

    def costmap_layers(self, terrain: TerrainMap, *, heading: str | int = "min", layers: Sequence[str] | None = None,
                       device: str | None = None) -> dict[str, np.ndarray]:
        """:meth:`costmap` as ``{"mean": ...}``, the interface ``costmodel.model.costmaps.score``
        takes (``layers`` other than ``("mean",)`` are refused as :meth:`costmap` refuses them)."""
        self.check_map(terrain)
        for name in self.layer_names if layers is None else layers:
            _check_layer(name)
        return {"mean": self.costmap(terrain, heading=heading, device=device)}


def _check_layer(layer: str) -> None:
    if layer != "mean":
        raise ModelError(f"{GEOMETRIC} has no {layer!r} layer (it has no uncertainty): layer must be 'mean'")


def geometric_costs(elevation: np.ndarray, resolution: float, profile: RobotProfile, limits: Limits,
                    headings: int | None) -> np.ndarray:
    """The geometric costs of an elevation map (module docstring): float32 ``[H, W]``, or
    ``[K, H, W]`` for ``headings`` bins (an elongated footprint)."""
    z = np.asarray(elevation, dtype=np.float32)
    known = np.isfinite(z)
    length, width = profile.footprint
    radius = (min(length, width) if headings else max(length, width)) / 2.0 / resolution   # cells
    size = 2 * max(int(round(radius)), 1) + 1
    weight = known.astype(np.float32)

    def box(values: np.ndarray) -> np.ndarray:  # sum over the footprint square / its cells
        return ndimage.uniform_filter(np.where(known, values, np.float32(0.0)), size=size, mode="constant")

    count = box(weight)                                   # known share of the footprint
    with np.errstate(invalid="ignore", divide="ignore"):
        trend = box(z) / count                            # footprint-mean elevation
    grad_y, grad_x = np.gradient(trend, resolution)
    slope = np.degrees(np.arctan(np.hypot(grad_x, grad_y))) / np.float32(limits.max_slope_deg)   # its penalty
    detrended = z - trend
    high = ndimage.maximum_filter(np.where(known, detrended, -np.inf), size=size, mode="constant", cval=-np.inf)
    low = ndimage.minimum_filter(np.where(known, detrended, np.inf), size=size, mode="constant", cval=np.inf)
    moments = [box(detrended), box(detrended * detrended)]
    # a footprint more than MAX_UNKNOWN_FRACTION unknown (or off the map) is not scored
    scored = known & (count >= 1.0 - MAX_UNKNOWN_FRACTION - 1e-6)
    if not headings:
        return _combine(slope, high - low, _deviation(moments, count), limits, scored)
    reach = max(length, width) / 2.0 / resolution - size // 2     # sweep beyond the square, cells
    pad = int(math.ceil(reach)) + 1
    sources = [(np.pad(values, pad, constant_values=fill), op, fill) for values, op, fill in
               ((high, np.maximum, -np.inf), (low, np.minimum, np.inf), (moments[0], np.add, 0.0),
                (moments[1], np.add, 0.0), (count, np.add, 0.0))]
    out = np.empty((headings, *z.shape), dtype=np.float32)
    for k in range(headings):
        if headings % 2 == 0 and k >= headings // 2:               # a body is the same both ways round
            out[k] = out[k - headings // 2]
            continue
        offsets = _sweep(2.0 * np.pi * k / headings, reach, max(size // 3, 1))
        swept_high, swept_low, *sums = (_reduce(padded, pad, z.shape, offsets, op) for padded, op, _ in sources)
        out[k] = _combine(slope, swept_high - swept_low, _deviation(sums[:2], sums[2]), limits, scored)
    return out


def _deviation(moments: list[np.ndarray], count: np.ndarray) -> np.ndarray:
    """Standard deviation from the sums of ``x`` and ``x²`` (as means over the window) and the
    known share ``count``."""
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = moments[0] / count
        return np.sqrt(np.maximum(moments[1] / count - mean * mean, 0.0))


def _sweep(angle: float, reach: float, spacing: int) -> list[tuple[int, int]]:
    """Integer (row, col) offsets from ``-reach`` to ``reach`` cells along ``angle`` (0 = +x =
    columns, counter-clockwise), ``spacing`` cells apart (the footprint squares they centre
    still overlap: a third of their side apart)."""
    steps = max(int(math.ceil(2.0 * reach / spacing)), 0)
    along = np.linspace(-reach, reach, steps + 1) if steps else np.zeros(1)
    offsets = {(int(round(s * math.sin(angle))), int(round(s * math.cos(angle)))) for s in along}
    return sorted(offsets)


def _reduce(padded: np.ndarray, pad: int, shape: tuple[int, int], offsets: list[tuple[int, int]], op) -> np.ndarray:
    """``op`` over the map padded by ``pad`` cells, shifted by each offset:
    ``out[i, j] = op_k values[i + dr_k, j + dc_k]`` (the padding's fill off the map)."""
    height, width = shape
    views = [padded[pad + dr:pad + dr + height, pad + dc:pad + dc + width] for dr, dc in offsets]
    if len(views) == 1:
        return views[0].copy()
    out = op(views[0], views[1])
    for view in views[2:]:
        op(out, view, out=out)
    return out


def _combine(slope: np.ndarray, step: np.ndarray, roughness: np.ndarray, limits: Limits,
             scored: np.ndarray) -> np.ndarray:
    """Penalties against the limits → cost in [1, C_MAX], NaN where not scored. ``slope`` is
    the slope's penalty already (it is the same for every heading)."""
    step = step / np.float32(limits.max_step_m)
    roughness = roughness / np.float32(limits.max_roughness_m)
    beyond = (slope >= 1.0) | (step >= 1.0) | (roughness >= 1.0)
    cost = step
    cost += roughness
    cost += slope
    cost *= np.float32((C_MAX - 1.0) / 3.0)
    cost += np.float32(1.0)
    cost[beyond] = C_MAX
    cost[~scored] = np.nan
    return cost.astype(np.float32, copy=False)


def is_builtin(reference: str) -> bool:
    """True for a reserved ``builtin:...`` model reference (model names cannot contain ':')."""
    return isinstance(reference, str) and reference.startswith(BUILTIN_PREFIX)


def builtin_model(reference: str, robot: str, *, cost: str | None = None) -> GeometricModel:
    """The built-in model ``reference`` (only ``builtin:geometric``) for ``robot``."""
    if reference != GEOMETRIC:
        raise ModelError(f"unknown built-in model {reference!r} (built-in: {GEOMETRIC})")
    return GeometricModel(robot, cost=cost)
