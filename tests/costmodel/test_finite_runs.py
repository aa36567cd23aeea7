"""Finite runs or none (issue 26): every source of a run refuses non-finite times, positions,
attitudes, commands, feet and costs (NaN only where the format allows it: costs) naming the
field, and training on whatever a run file may legitimately hold — unknown costs, no usable
pose, poses far off the map, extreme but finite values — never meets an internal error: it
trains, or says what is wrong (a TerrexError)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

import costmodel
from tests.testkit import hostile_uploads as hu
from costmodel.core.errors import FormatError, TerrexError
from costmodel.core.run import MAX_ABS_POSITION, Run, Trajectory
from costmodel.io.h5files import read_run


def trajectory(n: int = 5, **changed: np.ndarray) -> dict:
    zeros = np.zeros(n)
    fields = {"t": np.arange(n) * 0.1, "x": zeros + 1.0, "y": zeros + 1.0, "z": zeros, "roll": zeros,
              "pitch": zeros, "yaw": zeros, "v_cmd": zeros + 0.3}
    return {**fields, **changed}


@pytest.mark.parametrize("field", ["t", "x", "y", "z", "roll", "pitch", "yaw", "v_cmd"])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_a_trajectory_is_finite(field, value):
    values = np.zeros(5) if field != "t" else np.arange(5) * 0.1
    values[3] = value
    with pytest.raises(FormatError, match=rf"trajectory field '{field}' must be finite.* at pose 3"):
        Trajectory(**trajectory(**{field: values}))


def test_positions_and_feet_are_bounded():
    with pytest.raises(FormatError, match=r"'x' must be finite and within ±1e\+09: 1e\+300 at pose 0"):
        Trajectory(**trajectory(x=np.array([1e300, 0, 0, 0, 0])))
    Trajectory(**trajectory(x=np.full(5, MAX_ABS_POSITION)))  # the bound itself is a position
    feet = np.zeros((5, 4, 3))
    feet[2, 1, 0] = np.nan
    with pytest.raises(FormatError, match=r"trajectory feet must be finite.* at index \(2, 1, 0\)"):
        Trajectory(**trajectory(), feet=feet)


def test_costs_are_finite_or_unknown():
    terrain = hu.run().map
    for bad in (np.inf, -np.inf):
        with pytest.raises(FormatError, match=r"cost 'angle' must be finite and within ±3.40282e\+38 \(or NaN\)"):
            Run("spot", "a", "s", terrain, Trajectory(**trajectory()), {"angle": np.array([1, 1, bad, 1, 1])})
    Run("spot", "a", "s", terrain, Trajectory(**trajectory()), {"angle": np.array([1, np.nan, 1, 1, 1])})
    with pytest.raises(FormatError, match=r"cost 'angle' must be finite and within ±3.40282e\+38 \(or NaN\): 1e\+300"):
        Run("spot", "a", "s", terrain, Trajectory(**trajectory()), {"angle": np.array([1, 1e300, 1, 1, 1])})
    with pytest.raises(FormatError, match="c_max must be a positive finite number"):
        Run("spot", "a", "s", terrain, Trajectory(**trajectory()), {"angle": np.ones(5)}, c_max=np.inf)


def test_the_text_of_a_run_is_bounded():
    terrain, poses = hu.run().map, Trajectory(**trajectory())
    with pytest.raises(FormatError, match="robot must have 1 to 64 characters, got 65"):
        Run("r" * 65, "a", "s", terrain, poses, {"angle": np.ones(5)})
    with pytest.raises(FormatError, match="source .* holds the control character U\\+0000"):
        Run("spot", "a", "s\x00", terrain, poses, {"angle": np.ones(5)})


@pytest.mark.parametrize("dataset, value", [("trajectory/t", np.inf), ("trajectory/yaw", np.nan),
                                            ("trajectory/feet", np.inf), ("costs/angle", -np.inf)])
def test_a_run_file_breaking_the_rules_is_refused_naming_the_file(tmp_path, dataset, value):
    path = hu.run_file(tmp_path / "run.h5")
    with h5py.File(path, "a") as handle:
        values = handle[dataset][()]
        values.flat[-1] = value
        handle[dataset][...] = values
    with pytest.raises(FormatError, match=str(path)):
        read_run(path)


def accepted(tmp_path, name: str, change) -> Run:
    """A spot run file changed by ``change(handle)`` as a file could legitimately be, read back."""
    path = hu.run_file(tmp_path / f"{name}.h5", n=120, seed=3)
    with h5py.File(path, "a") as handle:
        change(handle)
    return read_run(path)


def _set(name: str, values):
    def change(handle):
        handle[name][...] = values(handle[name][()])
    return change


VARIANTS = {
    "some-costs-unknown": _set("costs/angle", lambda v: np.where(np.arange(v.size) % 3 == 0, np.nan, v)),
    "every-cost-unknown": _set("costs/angle", lambda v: np.full_like(v, np.nan)),
    "costs-zero-or-negative": _set("costs/angle", lambda v: -v),
    "costs-huge": _set("costs/angle", lambda v: np.full_like(v, 1e30)),  # (finite in float32: 1e300 is refused)
    "poses-off-the-map": _set("trajectory/x", lambda v: v + 1e6),
    "poses-at-the-bound": _set("trajectory/y", lambda v: np.full_like(v, -MAX_ABS_POSITION)),
    "attitude-huge": _set("trajectory/yaw", lambda v: np.full_like(v, 1e300)),
    "commands-huge": _set("trajectory/v_cmd", lambda v: np.full_like(v, 1e300)),
    "times-huge": _set("trajectory/t", lambda v: 1e15 + np.arange(v.size) * 1e5),
    "map-mostly-unknown": _set("map/elevation", lambda v: np.where(np.arange(v.size).reshape(v.shape) % 97, np.nan, v)),
}


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_training_on_accepted_runs_trains_or_says_what_is_wrong(tmp_path, name):
    run = accepted(tmp_path, name, VARIANTS[name])
    try:
        model = costmodel.train([run, run], robot="spot", cost="angle", epochs=1, val_runs=[run])
    except TerrexError as exc:  # a clear refusal (no usable sample, ...) is an answer
        print(f"\n{name}: {type(exc).__name__}: {exc}")
        return
    costs = model.costmap(run.map)
    assert costs.shape == run.map.shape and not np.isinf(costs).any(), name
