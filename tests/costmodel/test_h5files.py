import h5py
import numpy as np
import pytest

from costmodel import FormatError, TerrainMap, read_map, read_run, write_map, write_run
from costmodel.core.errors import MapError
from tests.testkit.files import make_map, make_run



def test_map_geometry():
    m = make_map()
    assert m.shape == (12, 20)
    x, y = m.cell_centers(np.array([0]), np.array([0]))
    assert (x[0], y[0]) == pytest.approx((-1.0 + 0.0375, 2.0 + 0.0375))
    rows, cols = m.world_to_cell(x, y)
    assert (rows[0], cols[0]) == (0, 0)
    assert m.stack(["b", "elevation"]).shape == (2, 12, 20)
    with pytest.raises(MapError, match="no layer 'rgb'"):
        m.layer("rgb")


def test_layers_of_different_shapes_rejected():
    with pytest.raises(MapError, match="shape"):
        TerrainMap({"elevation": np.zeros((3, 4)), "a": np.zeros((4, 3))}, 0.1)


def test_map_round_trip(tmp_path):
    m = make_map()
    write_map(tmp_path / "m.h5", m)
    back = read_map(tmp_path / "m.h5")
    assert back.channels == m.channels
    assert (back.resolution, back.origin_x, back.origin_y, back.frame) == (0.075, -1.0, 2.0, "odom")
    np.testing.assert_array_equal(back.layer("elevation"), m.layer("elevation"))


def test_run_round_trip_and_map_of_run(tmp_path):
    run = make_run()
    write_run(tmp_path / "r.h5", run)
    back = read_run(tmp_path / "r.h5")
    assert (back.robot, back.area, back.source, back.c_max) == ("spot", "hall", "test", 10.0)
    for name in ("t", "x", "y", "z", "roll", "pitch", "yaw", "v_cmd", "feet"):
        np.testing.assert_array_equal(getattr(back.trajectory, name), getattr(run.trajectory, name))
    np.testing.assert_array_equal(back.costs["angle"], run.costs["angle"])
    assert read_map(tmp_path / "r.h5").shape == (12, 20)


def test_bare_map_group_accepted(tmp_path):
    with h5py.File(tmp_path / "bare.h5", "w") as f:
        g = f.create_group("map")
        g.attrs.update(resolution=0.1, origin_x=0.0, origin_y=0.0)
        g["elevation"] = np.zeros((3, 3), np.float32)
    assert read_map(tmp_path / "bare.h5").shape == (3, 3)


def test_truncated_file(tmp_path):
    write_run(tmp_path / "r.h5", make_run())
    data = (tmp_path / "r.h5").read_bytes()
    (tmp_path / "t.h5").write_bytes(data[: len(data) // 3])
    with pytest.raises(FormatError, match="not a readable HDF5 file"):
        read_run(tmp_path / "t.h5")


def test_foreign_hdf5(tmp_path):
    with h5py.File(tmp_path / "f.h5", "w") as f:
        f["data"] = np.arange(3)
    with pytest.raises(FormatError, match="not a Terrex run file"):
        read_run(tmp_path / "f.h5")
    with pytest.raises(FormatError, match="no /map group"):
        read_map(tmp_path / "f.h5")


def test_missing_field_named(tmp_path):
    write_run(tmp_path / "r.h5", make_run())
    with h5py.File(tmp_path / "r.h5", "a") as f:
        del f["trajectory/yaw"]
    with pytest.raises(FormatError, match="/trajectory/yaw is missing"):
        read_run(tmp_path / "r.h5")


def test_all_nan_map_rejected(tmp_path):
    m = TerrainMap({"elevation": np.full((4, 4), np.nan)}, 0.1)
    write_map(tmp_path / "n.h5", m)
    with pytest.raises(FormatError, match="unknown"):
        read_map(tmp_path / "n.h5")


@pytest.mark.parametrize("dtype", ["<f4", ">f8", ">i2", "u1"])
def test_gzip_layers_decode_exactly_as_hdf5_does(tmp_path, dtype):
    # costmodel.io.h5safety decodes gzip chunks itself (to bound what they inflate to): every
    # pipeline of shuffle, fletcher32 and gzip, edge chunks and never-written chunks (fill
    # value) must give HDF5's own values
    from costmodel.io.h5safety import read_array

    rng = np.random.default_rng(1)
    data = (rng.standard_normal((37, 53)) * 100).astype(dtype)
    with h5py.File(tmp_path / "g.h5", "w") as handle:
        for shuffle in (False, True):
            for fletcher32 in (False, True):
                layer = handle.create_dataset(f"s{shuffle:d}f{fletcher32:d}", shape=data.shape, dtype=dtype,
                                              chunks=(16, 20), compression="gzip", shuffle=shuffle,
                                              fletcher32=fletcher32, fillvalue=np.array(7, dtype))
                layer[:20, :30] = data[:20, :30]
        handle.create_dataset("full", data=data, chunks=(5, 50), compression="gzip", shuffle=True)
    with h5py.File(tmp_path / "g.h5", "r") as handle:
        for name, layer in handle.items():
            values = read_array(layer, "g.h5")
            assert values.dtype == layer.dtype
            np.testing.assert_array_equal(values, layer[()], err_msg=name)
