"""How a body meets the terrain: walking speed, foot contacts and the body's pose.

Speed (fraction of the commanded speed, each factor in [0, 1], multiplied):

* sinkage ``f_sink = h_lift / (h_lift + z)``: a foot sinks ``z = softness * p`` into soft
  ground (p the foot pressure of the body) and must be pulled out of that hole on every step
  on top of its usual lift ``h_lift``; the swing takes ``(h_lift + z) / h_lift`` times longer,
  and in a tripod or crawl gait the swing sets the pace of the cycle;
* vegetation ``f_drag = 1 - F / T``: the drag ``F = rho * W * (phi * min(h, c) + max(h - c, 0))``
  of vegetation of height h on the legs (a fraction ``phi`` of the frontal width W below the
  belly clearance c) and on the belly ploughing through what is taller, against the sustained
  push ``T = eta * m g`` the legs can give;
* relief ``f_rough = 1 / (1 + (R / h_obs)^2)``: R the local relief (max - min of the detrended
  ground within a leg's reach), relative to the body's obstacle scale; relief above the body's
  highest climbable obstacle blocks it;
* climbing ``f_climb = 1 / (1 + sin(theta_up) / COT)``: at the walking power ``COT * m g v`` the
  extra work of lifting the body uphill slows it;
* traction ``f_trac = 1 - (tan(theta) / mu)^2``: as the slope approaches the friction cone the
  feet slip, and at ``tan(theta) >= mu`` the body slides back. The slope that matters is the
  one the feet stand on: the smaller of the body-scale slope and the cell-scale slope (on
  stairs the treads are level although the flight is steep).

Sinkage, vegetation and friction are averaged over the ground under the body; everything is
evaluated where the leading legs step (``front`` ahead of the centre). Below ``STUCK_FACTOR``
the robot makes no headway: it is stuck.

Pose: the body's attitude is the least-squares plane through its supporting feet (the three
stance feet of a tripod, or all four footholds of a body-levelling quadruped), its height the
plane's height at the centre plus the standing height, and the body follows that target with
a first-order lag (its inertia and the controller's bandwidth: ``Body.attitude_lag_s``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage, signal

from costmodel.sim.bodies import Body
from costmodel.sim.terrain import SimTerrain

VEGETATION_RESISTANCE = 150.0   # N per m^2 of vegetation front pushed through (dense grass)
STUCK_FACTOR = 0.03


def _disk(radius_cells: float) -> np.ndarray:
    r = max(int(np.floor(radius_cells)), 1)
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    return (xx * xx + yy * yy) <= max(radius_cells, 1.0) ** 2


def _disk_mean(values: np.ndarray, radius_cells: float) -> np.ndarray:
    kernel = _disk(radius_cells).astype(np.float64)
    return ndimage.correlate(values.astype(np.float64), kernel / kernel.sum(), mode="nearest")


def sinkage_m(body: Body, softness: np.ndarray) -> np.ndarray:
    """Sinkage of a supporting foot, m, for softness in mm/kPa."""
    return softness * body.foot_pressure_kpa / 1000.0


def relief_m(ground: np.ndarray, resolution: float, reach_m: float) -> np.ndarray:
    """Max - min of the ground within ``reach_m``, after removing the slope at twice that scale."""
    detrended = ground - ndimage.gaussian_filter(ground.astype(np.float64), 2.0 * reach_m / resolution,
                                                 mode="nearest")
    disk = _disk(reach_m / resolution)
    return ndimage.maximum_filter(detrended, footprint=disk, mode="nearest") - \
        ndimage.minimum_filter(detrended, footprint=disk, mode="nearest")


@dataclass(frozen=True)
class TerrainResponse:
    """What one body feels on one terrain, per cell: the direction-free speed factor (sinkage,
    vegetation, relief), the ground gradient under the body and the mean friction."""

    body: Body
    resolution: float
    ground_factor: np.ndarray
    grad_x: np.ndarray
    grad_y: np.ndarray
    foot_slope2: np.ndarray       # squared slope under the feet (cell scale)
    friction: np.ndarray

    def speed_factor(self, x: float, y: float, yaw: float) -> float:
        """Fraction of the commanded speed the body makes at ``(x, y)`` heading ``yaw``: one pose
        of :meth:`speed_factors`, in scalars (the simulator's step calls it once per time step;
        through the array path a call measured 3 × the time, 70 against 20 µs)."""
        cos, sin = np.cos(yaw), np.sin(yaw)
        h, w = self.ground_factor.shape
        row = min(max(int((y + self.body.front * sin) / self.resolution), 0), h - 1)
        col = min(max(int((x + self.body.front * cos) / self.resolution), 0), w - 1)
        return float(_factor(self._parts_at(row, col, cos, sin)))

    def speed_factors(self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """:meth:`speed_factor` of many poses at once (arrays of one shape): the product of
        :meth:`factor_parts`, 0 where it is below :data:`STUCK_FACTOR`."""
        return _factor(self.factor_parts(x, y, yaw))

    def front_cells(self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The cells ``(rows, cols)`` where the leading legs of poses ``(x, y, yaw)`` (m, m, radians
        counter-clockwise from +x) step: ``body.front`` ahead along the heading, clipped to the map."""
        return self._front_cells(x, y, np.cos(yaw), np.sin(yaw))

    def _front_cells(self, x, y, cos, sin) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`front_cells` for a heading given as its ``(cos, sin)`` (arrays)."""
        h, w = self.ground_factor.shape
        row = np.clip((np.asarray(y + self.body.front * sin) / self.resolution).astype(np.int64), 0, h - 1)
        col = np.clip((np.asarray(x + self.body.front * cos) / self.resolution).astype(np.int64), 0, w - 1)
        return row, col

    def factor_parts(self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> dict[str, np.ndarray]:
        """The speed factor's three parts (each in [0, 1]) at the leading legs' cell of each pose
        (:meth:`front_cells`): ``"ground"`` (sinkage, vegetation and relief, heading-free),
        ``"climb"`` (the uphill component of the body-scale gradient along the heading) and
        ``"traction"`` (the feet's slope against the friction cone); the speed factor is their
        product where it is at least :data:`STUCK_FACTOR` (module docstring)."""
        cos, sin = np.cos(yaw), np.sin(yaw)   # once, for the cell and the parts
        row, col = self._front_cells(x, y, cos, sin)
        return self._parts_at(row, col, cos, sin)

    def _parts_at(self, row, col, cos, sin) -> dict:
        """:meth:`factor_parts` at cell ``row, col`` heading ``(cos, sin)``; scalars or arrays."""
        gx, gy = self.grad_x[row, col], self.grad_y[row, col]
        forward = gx * cos + gy * sin
        climb = 1.0 / (1.0 + np.maximum(forward, 0.0) / np.sqrt(1.0 + forward * forward) / self.body.cost_of_transport)
        slope2 = np.minimum(gx * gx + gy * gy, self.foot_slope2[row, col])
        traction = np.maximum(1.0 - slope2 / self.friction[row, col] ** 2, 0.0)
        return {"ground": self.ground_factor[row, col], "climb": climb, "traction": traction}


def _factor(parts: dict):
    """The speed factor of :meth:`TerrainResponse.factor_parts`: their product, 0 below
    :data:`STUCK_FACTOR`."""
    factor = parts["ground"] * parts["climb"] * parts["traction"]
    return np.where(factor >= STUCK_FACTOR, factor, 0.0)


def terrain_response(terrain: SimTerrain, body: Body) -> TerrainResponse:
    """The per-cell fields :meth:`TerrainResponse.speed_factor` reads, for ``body`` on ``terrain``."""
    res = terrain.map.resolution
    radius = body.footprint_radius / res
    softness = _disk_mean(terrain.softness, radius)
    vegetation = _disk_mean(terrain.vegetation, radius)
    friction = _disk_mean(terrain.friction, radius)
    lift = body.step_height
    sink = lift / (lift + sinkage_m(body, softness))
    drag_force = VEGETATION_RESISTANCE * body.width * (
        body.leg_fraction * np.minimum(vegetation, body.clearance) + np.maximum(vegetation - body.clearance, 0.0))
    drag = np.clip(1.0 - drag_force / (body.thrust_ratio * body.weight), 0.0, 1.0)
    relief = relief_m(terrain.ground, res, body.leg_reach)
    rough = np.where(relief > body.max_obstacle, 0.0, 1.0 / (1.0 + (relief / body.obstacle_scale) ** 2))
    ground = terrain.ground.astype(np.float64)
    grad_y, grad_x = np.gradient(ndimage.gaussian_filter(ground, radius / 2, mode="nearest"), res)
    fine_y, fine_x = np.gradient(ndimage.gaussian_filter(ground, 1.0, mode="nearest"), res)
    return TerrainResponse(body=body, resolution=res, ground_factor=sink * drag * rough, grad_x=grad_x,
                           grad_y=grad_y, foot_slope2=fine_x ** 2 + fine_y ** 2, friction=friction)


def foot_contacts(terrain: SimTerrain, body: Body, x: np.ndarray, y: np.ndarray, yaw: np.ndarray,
                  commanded_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Foot positions ``[N, F, 3]`` (world, m; z on the ground minus sinkage) and stance mask ``[N, F]``."""
    offset, stance = body.gait(commanded_m)
    nominal = np.asarray(body.feet_xy)
    fx_body = nominal[None, :, 0] + offset
    fy_body = np.broadcast_to(nominal[None, :, 1], offset.shape)
    cos, sin = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    fx = x[:, None] + cos * fx_body - sin * fy_body
    fy = y[:, None] + sin * fx_body + cos * fy_body
    res = terrain.map.resolution
    # Cell centres sit at (index + 0.5) * res: interpolate between them.
    coords = np.stack([fy.ravel() / res - 0.5, fx.ravel() / res - 0.5])
    ground = ndimage.map_coordinates(terrain.ground, coords, order=1, mode="nearest")
    softness = ndimage.map_coordinates(terrain.softness, coords, order=1, mode="nearest")
    fz = (ground - sinkage_m(body, softness)).reshape(fx.shape)
    return np.stack([fx, fy, fz], axis=-1), stance


def body_pose(body: Body, feet: np.ndarray, stance: np.ndarray, x: np.ndarray, y: np.ndarray,
              yaw: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(z, roll, pitch)`` of the body (m, rad; ZYX Euler) from the plane through its support,
    for poses ``dt_s`` apart."""
    z, roll, pitch = support_plane(body, feet, stance, x, y, yaw)
    tau = body.attitude_lag_s
    return lag(z, tau, dt_s) + body.standing_height, lag(roll, tau, dt_s), lag(pitch, tau, dt_s)


def support_plane(body: Body, feet: np.ndarray, stance: np.ndarray, x: np.ndarray, y: np.ndarray,
                  yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pose, the least-squares plane through the supporting feet: its height at the body
    centre (m) and its roll and pitch (rad) — the targets the body settles on."""
    dx = feet[..., 0] - x[:, None]
    dy = feet[..., 1] - y[:, None]
    cos, sin = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    forward = cos * dx + sin * dy
    left = -sin * dx + cos * dy
    # Swing feet keep a tiny weight so the fit stays defined when only three feet support.
    weight = np.ones(stance.shape) if body.fit_all_feet else np.where(stance, 1.0, 1e-6)
    design = np.stack([np.ones_like(forward), forward, left], axis=-1)          # [N, F, 3]
    normal = np.einsum("nf,nfi,nfj->nij", weight, design, design)
    rhs = np.einsum("nf,nfi,nf->ni", weight, design, feet[..., 2])
    c = np.linalg.solve(normal, rhs[..., None])[..., 0]
    pitch = -np.arctan(c[:, 1])
    roll = np.arctan(c[:, 2] / np.sqrt(1.0 + c[:, 1] ** 2))
    return c[:, 0], roll, pitch


def lag(target: np.ndarray, tau_s: float, dt_s: float) -> np.ndarray:
    """First-order lag of sampled signals (along the last axis) toward ``target``, each starting
    settled on its first value."""
    alpha = dt_s / (tau_s + dt_s)
    state, _ = signal.lfilter([alpha], [1.0, alpha - 1.0], target, axis=-1,
                              zi=(1.0 - alpha) * target[..., :1])
    return state
