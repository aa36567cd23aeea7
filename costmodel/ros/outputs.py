"""ROS-native encodings of maps, costmaps and paths: arrays in, rosbridge-style dicts out.

Every function is pure (no ROS, no I/O): the dicts are what rosbridge sends (NaN as ``None``,
i.e. JSON ``null``), with ROS 2 field names unless ``ros=1`` is asked for, and
:mod:`costmodel.ros.bags.writer` turns the same dicts into bag messages. docs/formats.md
("ROS outputs") documents each mapping; the ``FORMATS`` names are those of the CLI's
``--format`` and the service's ``?format=``.

* ``grid_map`` / ``grid_map_ros1``: ``grid_map_msgs/GridMap``, the map's layers with the
  ``cost`` (and ``cost_sigma``) layers beside them, laid out as grid_map's ``toMessage``
  writes it (column-major, ``column_index`` first, start indices 0, no basic layers); the
  inverse of :func:`costmodel.ros.gridmap.gridmap_from_json`, which reads it back exactly;
* ``nav2_costmap``: ``nav2_msgs/Costmap`` (uint8: 0 free … 252, 253 inscribed, 254 lethal,
  255 unknown), see :func:`nav2_costmap_values`;
* ``occupancy_grid``: ``nav_msgs/OccupancyGrid`` (int8 0…100, −1 unknown), see
  :func:`occupancy_values`;
* ``path`` / ``path_ros1``: ``nav_msgs/Path``, one ``PoseStamped`` per pose, the
  orientation a rotation by the heading about z.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from costmodel.core.errors import MapError
from costmodel.core.run import C_MAX
from costmodel.core.terrain_map import TerrainMap

COSTMAP_FORMATS = ("grid_map", "grid_map_ros1", "nav2_costmap", "occupancy_grid")
PATH_FORMATS = ("path", "path_ros1")
# formats that carry an ensemble's σ as a cost_sigma layer beside cost (mcap: its GridMap messages)
SIGMA_LAYER_FORMATS = ("grid_map", "grid_map_ros1", "mcap")
FREE_COST = 1.0     # the cost of easy terrain (thesis Eq. 6-10): free space
LETHAL_COST = C_MAX  # the Eq. 9 bound: no learned cost reaches it
NAV2_FREE, NAV2_MAX_COST, NAV2_INSCRIBED, NAV2_LETHAL, NAV2_UNKNOWN = 0, 252, 253, 254, 255
P_STUCK = "p_stuck"   # the layer of a traversability model's P(not traversable) (costmodel.learn.classify)


def lethal_cells(p_stuck: np.ndarray | None, lethal_p: float | None) -> np.ndarray | None:
    """Cells whose P(not traversable) is above ``lethal_p`` (``--lethal-p``; NaN cells are not),
    None without both; a clear error for a ``lethal_p`` outside 0…1 or without a ``p_stuck`` layer."""
    if lethal_p is None:
        return None
    if not (isinstance(lethal_p, (int, float)) and 0.0 <= lethal_p <= 1.0):
        raise MapError(f"lethal-p must be a probability in 0..1, got {lethal_p!r}")
    if p_stuck is None:
        raise MapError("lethal-p needs a p_stuck layer: a traversability model (terrex train --cost traversable)")
    with np.errstate(invalid="ignore"):
        return np.asarray(p_stuck, dtype=np.float64) > lethal_p


# --- headers ---------------------------------------------------------------------------------

def stamp(stamp_ns: int, ros: int = 2) -> dict:
    """``builtin_interfaces/Time`` (ROS 2: sec, nanosec) or ROS 1 ``time`` (secs, nsecs)."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return {"sec": sec, "nanosec": nanosec} if ros == 2 else {"secs": sec, "nsecs": nanosec}


def header(frame: str, stamp_ns: int = 0, ros: int = 2) -> dict:
    """``std_msgs/Header`` (ROS 1 adds ``seq``)."""
    head = {"stamp": stamp(stamp_ns, ros), "frame_id": frame}
    return head if ros == 2 else {"seq": 0, **head}


def _check_ros(ros: int) -> int:
    if ros not in (1, 2):
        raise MapError(f"ROS version must be 1 or 2, got {ros!r}")
    return ros


def _pose(x: float, y: float, yaw: float = 0.0) -> dict:
    return {"position": {"x": float(x), "y": float(y), "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2.0), "w": math.cos(yaw / 2.0)}}


def _nulls(values: np.ndarray) -> list:
    """A flat float32 array as a list of Python floats, NaN as None (JSON null)."""
    flat = np.asarray(values, dtype=np.float32).ravel()
    out = flat.astype(np.float64).astype(object)
    out[np.isnan(flat)] = None
    return out.tolist()


def _costs_on(grid: TerrainMap, costs: np.ndarray, what: str) -> np.ndarray:
    costs = np.asarray(costs)
    if costs.shape != grid.shape:
        raise MapError(f"{what} has shape {costs.shape}, the map it lies on {grid.shape}")
    return costs


# --- grid_map_msgs/GridMap -------------------------------------------------------------------

def gridmap_message(terrain: TerrainMap, extra_layers: Mapping[str, np.ndarray] | None = None, *,
                    ros: int = 2, stamp_ns: int = 0, as_arrays: bool = False) -> dict:
    """``terrain``'s layers, then ``extra_layers`` (e.g. ``cost``, ``cost_sigma``; ``[H, W]``
    each, on ``terrain``'s grid), as a ``grid_map_msgs/GridMap`` dict.

    grid_map's matrix index ``(i, j)`` grows towards −x and −y (``(0, 0)`` is the cell with the
    largest x and y), so ``U = layer[::-1, ::-1].T`` (``size_x`` = W rows along x); stored
    column-major (``column_index`` first, ``dim[0].size`` = ``size_y`` = H), the data is
    ``layer[::-1, ::-1]`` read row by row. ``info.pose.position`` is the map's centre, the
    orientation the identity; ``ros=1`` puts the header in ``info`` (grid_map's ROS 1 layout),
    ``ros=2`` at the top. ``as_arrays``: each layer's data as a float32 array (NaN kept), for
    a bag writer, instead of a JSON list (NaN as None).
    """
    ros = _check_ros(ros)
    layers = dict(terrain.layers)
    for name, values in (extra_layers or {}).items():
        if name in layers:
            raise MapError(f"layer {name!r} is already in the map")
        layers[name] = _costs_on(terrain, values, f"layer {name!r}")
    height, width = terrain.shape
    res = terrain.resolution
    encode = (lambda values: np.asarray(values, dtype=np.float32).ravel()) if as_arrays else _nulls
    data = [{"layout": {"dim": [{"label": "column_index", "size": height, "stride": height * width},
                                {"label": "row_index", "size": width, "stride": width}],
                        "data_offset": 0},
             "data": encode(np.asarray(values)[::-1, ::-1])} for values in layers.values()]
    centre = (terrain.origin_x + width * res / 2.0, terrain.origin_y + height * res / 2.0)
    info = {"resolution": res, "length_x": width * res, "length_y": height * res, "pose": _pose(*centre)}
    message = {"info": info, "layers": list(layers), "basic_layers": [], "data": data,
               "outer_start_index": 0, "inner_start_index": 0}
    if ros == 1:
        return {"info": {"header": header(terrain.frame, stamp_ns, 1), **info}, **{k: v for k, v in message.items()
                                                                                  if k != "info"}}
    return {"header": header(terrain.frame, stamp_ns, 2), **message}


# --- nav2_msgs/Costmap and nav_msgs/OccupancyGrid --------------------------------------------

def _scaled(costs: np.ndarray, free: float, lethal: float, top: int) -> np.ndarray:
    if not (math.isfinite(free) and math.isfinite(lethal) and lethal > free):
        raise MapError(f"the lethal cost ({lethal}) must be a number above the free cost ({free})")
    with np.errstate(invalid="ignore"):
        return np.clip(np.rint(top * (np.asarray(costs, dtype=np.float64) - free) / (lethal - free)), 0, top)


def nav2_costmap_values(costs: np.ndarray, free: float = FREE_COST, lethal: float = LETHAL_COST, *,
                        inflation_cells: float | None = None, stuck: np.ndarray | None = None) -> np.ndarray:
    """uint8 nav2 costs of Terrex costs ``[H, W]`` (NaN unknown).

    ``v = round(252 · (c − free) / (lethal − free))`` clipped to 0…252 for ``c < lethal``
    (so ``c ≤ free`` is 0, free space); ``c ≥ lethal`` is 254 (lethal); NaN is 255 (no
    information). With ``inflation_cells`` (the robot's inscribed radius in cells), a known,
    non-lethal cell whose centre lies within that distance of a lethal cell's centre is 253
    (inscribed-inflated, as nav2's inflation layer marks it); without it 253 never occurs.
    ``stuck``: cells lethal besides (:func:`lethal_cells`, P(not traversable) above ``--lethal-p``).
    """
    costs = np.asarray(costs, dtype=np.float64)
    out = _scaled(costs, free, lethal, NAV2_MAX_COST)
    lethal_cells = costs >= lethal
    if stuck is not None:
        lethal_cells |= stuck
    if inflation_cells is not None:
        if not (math.isfinite(inflation_cells) and inflation_cells >= 0):
            raise MapError(f"inflation radius must be a non-negative number of cells, got {inflation_cells}")
        if lethal_cells.any():
            from scipy import ndimage

            distance = ndimage.distance_transform_edt(~lethal_cells)
            out[(distance <= inflation_cells) & ~lethal_cells] = NAV2_INSCRIBED
    out[lethal_cells] = NAV2_LETHAL
    out[np.isnan(costs)] = NAV2_UNKNOWN
    return out.astype(np.uint8)


def nav2_costmap_message(costs: np.ndarray, grid: TerrainMap, *, free: float = FREE_COST,
                         lethal: float = LETHAL_COST, inflation_m: float | None = None,
                         stamp_ns: int = 0, layer: str = "terrex", stuck: np.ndarray | None = None) -> dict:
    """A ``nav2_msgs/Costmap`` dict of ``costs`` on ``grid``'s cells (its resolution, origin,
    frame): data row-major from the origin cell (x fastest), as nav2 stores it.
    ``inflation_m``: the inscribed radius in metres that turns cells near lethal ones to 253;
    ``stuck``: cells lethal besides (:func:`lethal_cells`)."""
    costs = _costs_on(grid, costs, "costmap")
    cells = None if inflation_m is None else float(inflation_m) / grid.resolution
    height, width = costs.shape
    when = stamp(stamp_ns)
    return {"header": header(grid.frame, stamp_ns),
            "metadata": {"map_load_time": when, "update_time": when, "layer": layer,
                         "resolution": grid.resolution, "size_x": width, "size_y": height,
                         "origin": _pose(grid.origin_x, grid.origin_y)},
            "data": nav2_costmap_values(costs, free, lethal, inflation_cells=cells, stuck=stuck).ravel().tolist()}


def occupancy_values(costs: np.ndarray, free: float = FREE_COST, lethal: float = LETHAL_COST,
                     stuck: np.ndarray | None = None) -> np.ndarray:
    """int8 occupancy of Terrex costs: ``round(100 · (c − free) / (lethal − free))`` clipped to
    0…100, and 100 where ``stuck`` (:func:`lethal_cells`); NaN is −1 (unknown)."""
    scaled = _scaled(costs, free, lethal, 100)
    if stuck is not None:
        scaled[stuck] = 100
    return np.where(np.isnan(np.asarray(costs, dtype=np.float64)), -1, scaled).astype(np.int8)


def occupancy_grid_message(costs: np.ndarray, grid: TerrainMap, *, free: float = FREE_COST,
                           lethal: float = LETHAL_COST, stamp_ns: int = 0, ros: int = 2,
                           stuck: np.ndarray | None = None) -> dict:
    """A ``nav_msgs/OccupancyGrid`` dict of ``costs`` on ``grid``'s cells (row-major from the
    origin, the lower-left corner)."""
    ros = _check_ros(ros)
    costs = _costs_on(grid, costs, "costmap")
    height, width = costs.shape
    return {"header": header(grid.frame, stamp_ns, ros),
            "info": {"map_load_time": stamp(stamp_ns, ros), "resolution": grid.resolution, "width": width,
                     "height": height, "origin": _pose(grid.origin_x, grid.origin_y)},
            "data": occupancy_values(costs, free, lethal, stuck).ravel().tolist()}


# --- nav_msgs/Path ---------------------------------------------------------------------------

def path_message(xy: np.ndarray, yaw: np.ndarray, frame: str, *, stamp_ns: int = 0, ros: int = 2) -> dict:
    """A ``nav_msgs/Path`` dict: one ``PoseStamped`` per pose ``xy[k]`` (m, z = 0) with the
    orientation ``(0, 0, sin(yaw/2), cos(yaw/2))`` of its heading ``yaw[k]`` (rad from +x,
    counter-clockwise; ``planner.world.path_yaw`` gives the direction to the next pose)."""
    ros = _check_ros(ros)
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    yaw = np.asarray(yaw, dtype=np.float64).ravel()
    if yaw.shape[0] != xy.shape[0]:
        raise MapError(f"a path needs one heading per pose, got {yaw.shape[0]} for {xy.shape[0]} poses")
    head = header(frame, stamp_ns, ros)
    return {"header": head, "poses": [{"header": head, "pose": _pose(x, y, angle)}
                                      for (x, y), angle in zip(xy.tolist(), yaw.tolist())]}


def output_layers(costs: np.ndarray, sigma: np.ndarray | None = None, p_stuck: np.ndarray | None = None,
                  cost_layer: str = "cost") -> dict[str, np.ndarray]:
    """The layers a grid_map carries beside the map's: ``cost_layer`` (``cost``, or ``p_stuck``
    for a traversability model's costmap), its ``_sigma`` (given), and a ``p_stuck`` layer (given)."""
    extra = {cost_layer: costs, **({f"{cost_layer}_sigma": sigma} if sigma is not None else {})}
    if p_stuck is not None and cost_layer != P_STUCK:
        extra[P_STUCK] = p_stuck
    return extra


def costmap_message(fmt: str, costs: np.ndarray, grid: TerrainMap, *, sigma: np.ndarray | None = None,
                    free: float = FREE_COST, lethal: float = LETHAL_COST, inflation_m: float | None = None,
                    stamp_ns: int = 0, p_stuck: np.ndarray | None = None, lethal_p: float | None = None,
                    cost_layer: str = "cost") -> dict:
    """The costmap ``costs`` on ``grid`` in format ``fmt`` (one of :data:`COSTMAP_FORMATS`):
    the grid_map formats carry ``grid``'s layers and :func:`output_layers`; nav2_costmap and
    occupancy_grid mark lethal the cells whose ``p_stuck`` is above ``lethal_p`` (given)."""
    stuck = lethal_cells(p_stuck, lethal_p)
    if fmt in ("grid_map", "grid_map_ros1"):
        return gridmap_message(grid, output_layers(costs, sigma, p_stuck, cost_layer),
                               ros=1 if fmt == "grid_map_ros1" else 2, stamp_ns=stamp_ns)
    if fmt == "nav2_costmap":
        return nav2_costmap_message(costs, grid, free=free, lethal=lethal, inflation_m=inflation_m, stamp_ns=stamp_ns,
                                    stuck=stuck)
    if fmt == "occupancy_grid":
        return occupancy_grid_message(costs, grid, free=free, lethal=lethal, stamp_ns=stamp_ns, stuck=stuck)
    raise MapError(f"unknown costmap format {fmt!r} (known: {', '.join(COSTMAP_FORMATS)})")
