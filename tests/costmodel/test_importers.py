"""Map importers on the real grid_map files and on inputs whose right answer is known."""

import json
import re
import struct
import time
import warnings

import numpy as np
import pytest
from PIL import Image
from skimage.color import rgb2lab

from tests.testkit.data import shared_data
from costmodel.core.budget import BudgetError
from costmodel.core.errors import FormatError, MapError, TerrexError
from costmodel.io.importers import (bin_max, heightmap_from_png, import_map, pointcloud_to_map, read_map_source, read_pcd,
                                 resample_max)
from costmodel.ros.gridmap import gridmap_from_bag, gridmap_from_json, message_to_dict
from costmodel.io.importers.pointcloud import lzf_decompress
from costmodel.core.terrain_map import TerrainMap
from tests.testkit.timing import loaded_limit


# --- grid_map ----------------------------------------------------------------------------------

def bag_message():
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    path = shared_data("grid_map") / "grid_map.bag"
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
        connection, _, raw = next(iter(reader.messages()))
        return reader.deserialize(raw, connection.msgtype)


def as_rosbridge_json(message) -> dict:
    """What rosbridge would send: plain JSON, NaN as null."""
    plain = message_to_dict(message)
    for array in plain["data"]:
        array["data"] = [None if np.isnan(v) else float(v) for v in array["data"]]
    return json.loads(json.dumps(plain))


def test_bag_geometry_and_nan():
    terrain = gridmap_from_bag(shared_data("grid_map") / "grid_map.bag")
    # 1.2 m along x (40 cells) by 3.6 m along y (120 cells): Terrex arrays are [y, x]
    assert terrain.shape == (120, 40)
    assert terrain.resolution == pytest.approx(0.03)
    assert (terrain.origin_x, terrain.origin_y) == pytest.approx((-0.6, -1.8))
    assert terrain.frame == "map"
    elevation = terrain.layer("elevation")
    raw = bag_message().data[0].data
    assert np.isnan(elevation).sum() == np.isnan(raw).sum() == 3894
    np.testing.assert_allclose(np.unique(elevation[np.isfinite(elevation)]), [-0.1, 0.1], rtol=1e-6)


def test_bag_orientation_matches_the_text_it_spells():
    # The demo map spells "ETH" (cells at -0.1) and "zurich" (+0.1), legible in ROS's top-down
    # view (x up, y to the left): "ETH" comes first, i.e. at larger y, and the letters stand
    # on their baseline at the lowest x, ascenders (h, i) reaching up to the largest x.
    terrain = gridmap_from_bag(shared_data("grid_map") / "grid_map.bag")
    elevation = terrain.layer("elevation")
    rows, cols = np.indices(elevation.shape)
    eth, zurich = elevation < 0, elevation > 0
    assert rows[eth].min() > rows[zurich].max()
    lowest, highest = cols[zurich].min(), cols[zurich].max()
    baseline = np.isin(cols[zurich], (lowest, lowest + 1)).sum()
    top = np.isin(cols[zurich], (highest, highest - 1)).sum()
    assert baseline > 3 * top > 0


def test_rosbridge_json_equals_bag():
    bag = gridmap_from_bag(shared_data("grid_map") / "grid_map.bag")
    message = as_rosbridge_json(bag_message())
    from_json = gridmap_from_json(message)
    np.testing.assert_array_equal(from_json.layer("elevation"), bag.layer("elevation"))
    assert (from_json.resolution, from_json.origin_x, from_json.origin_y) == (bag.resolution, bag.origin_x, bag.origin_y)
    envelope = gridmap_from_json({"op": "publish", "topic": "/grid_map", "msg": message})
    np.testing.assert_array_equal(envelope.layer("elevation"), bag.layer("elevation"))


def synthetic_message(layout="column_index", start=(3, 5), size=(6, 9), resolution=0.5, centre=(2.0, -1.0),
                      offset=0):
    """A GridMap whose elevation at each cell is x + 100 y of the cell centre, by grid_map's rules.

    grid_map: unwrapped index (i, j) has centre position + length / 2 - (i + 0.5, j + 0.5) * res,
    and is stored at buffer index ((i + start_i) mod size_x, (j + start_j) mod size_y).
    """
    size_x, size_y = size
    i, j = np.indices(size)
    x = centre[0] + size_x * resolution / 2 - (i + 0.5) * resolution
    y = centre[1] + size_y * resolution / 2 - (j + 0.5) * resolution
    unwrapped = x + 100 * y
    stored = np.empty_like(unwrapped)
    stored[(i + start[0]) % size_x, (j + start[1]) % size_y] = unwrapped
    stored[0, 0] = np.nan  # one empty cell, sent as null
    if layout == "column_index":
        flat, dims = stored.ravel(order="F"), [("column_index", size_y, size_x * size_y), ("row_index", size_x, size_x)]
    else:
        flat, dims = stored.ravel(order="C"), [("row_index", size_x, size_x * size_y), ("column_index", size_y, size_y)]
    data = [0.0] * offset + [None if np.isnan(v) else float(v) for v in flat]
    return {
        "header": {"frame_id": "odom"},
        "info": {"resolution": resolution, "length_x": size_x * resolution, "length_y": size_y * resolution,
                 "pose": {"position": {"x": centre[0], "y": centre[1], "z": 0.0},
                          "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}},
        "layers": ["elevation"], "basic_layers": [],
        "data": [{"layout": {"dim": [{"label": l, "size": s, "stride": st} for l, s, st in dims],
                             "data_offset": offset}, "data": data}],
        "outer_start_index": start[0], "inner_start_index": start[1],
    }


@pytest.mark.parametrize("layout", ["column_index", "row_index"])
@pytest.mark.parametrize("start", [(0, 0), (3, 5), (5, 1)])
def test_circular_buffer_and_layout_unwrapped(layout, start):
    terrain = gridmap_from_json(synthetic_message(layout, start))
    assert terrain.shape == (9, 6)
    assert terrain.frame == "odom"
    assert (terrain.origin_x, terrain.origin_y) == pytest.approx((2.0 - 1.5, -1.0 - 2.25))
    rows, cols = np.indices(terrain.shape)
    x, y = terrain.cell_centers(rows, cols)
    elevation = terrain.layer("elevation")
    known = np.isfinite(elevation)
    assert known.sum() == 9 * 6 - 1
    np.testing.assert_allclose(elevation[known], (x + 100 * y)[known], rtol=0, atol=1e-3)


def test_data_offset_honoured():
    terrain = gridmap_from_json(synthetic_message(offset=4))
    x, y = terrain.cell_centers(*np.indices(terrain.shape))
    known = np.isfinite(terrain.layer("elevation"))
    np.testing.assert_allclose(terrain.layer("elevation")[known], (x + 100 * y)[known], atol=1e-3)


def test_basic_layers_and_color():
    message = synthetic_message(start=(0, 0))
    values = message["data"][0]["data"]
    mask = [None if k == 7 else 1.0 for k in range(len(values))]
    red = struct.unpack("<f", struct.pack("<I", 0xFF0000))[0]
    message["layers"] = ["elevation", "valid", "color"]
    message["basic_layers"] = ["valid"]
    message["data"] += [dict(message["data"][0], data=mask), dict(message["data"][0], data=[red] * len(values))]
    terrain = gridmap_from_json(message)
    assert terrain.channels == ["elevation", "valid", "a", "b"]
    assert np.isnan(terrain.layer("elevation")).sum() == 2  # the null cell and the invalid one
    lab = rgb2lab(np.array([[[1.0, 0.0, 0.0]]]))[0, 0]
    known = np.isfinite(terrain.layer("a"))
    np.testing.assert_allclose(terrain.layer("a")[known], lab[1], rtol=1e-5)
    np.testing.assert_allclose(terrain.layer("b")[known], lab[2], rtol=1e-5)


@pytest.mark.parametrize("edit, message", [
    (lambda m: m["info"].pop("resolution"), "info.resolution is missing"),
    (lambda m: m["data"][0]["layout"]["dim"][0].update(label="rows"), "column_index or row_index"),
    (lambda m: m["data"][0]["data"].pop(), "values"),
    (lambda m: m.update(layers=["height"]), "no 'elevation' layer"),
    (lambda m: m.update(outer_start_index=6), "outside the buffer"),
    (lambda m: m["info"].update(length_x=3.2), "whole number"),
    (lambda m: m["info"]["pose"]["orientation"].update(z=0.7, w=0.7), "identity"),
    (lambda m: m["data"][0].update(data=[None] * 54), r"unknown \(NaN\) in every cell"),
])
def test_bad_gridmap_messages(edit, message):
    bad = synthetic_message()
    edit(bad)
    with pytest.raises(TerrexError, match=message):
        gridmap_from_json(bad)


# --- point clouds ------------------------------------------------------------------------------

def write_pcd(path, table: np.ndarray, mode: str, types: dict[str, str] | None = None) -> None:
    """A PCD v0.7 file of structured array ``table`` (fields in order), DATA ``mode``."""
    types = types or {}
    names = table.dtype.names
    sizes = [table.dtype[n].base.itemsize for n in names]
    kinds = [types.get(n, {"f": "F", "i": "I", "u": "U"}[table.dtype[n].base.kind]) for n in names]
    counts = [int(np.prod(table.dtype[n].shape, dtype=int)) for n in names]
    header = (f"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {' '.join(n if not n.startswith('_') else '_' for n in names)}\n"
              f"SIZE {' '.join(map(str, sizes))}\nTYPE {' '.join(kinds)}\nCOUNT {' '.join(map(str, counts))}\n"
              f"WIDTH {len(table)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(table)}\nDATA {mode}\n")
    if mode == "ascii":
        lines = []
        for row in table:
            lines.append(" ".join(repr(float(v)) for name in names for v in np.atleast_1d(row[name])))
        body = ("\n".join(lines) + "\n").encode()
    elif mode == "binary":
        body = table.tobytes()
    else:  # binary_compressed: fields one after another, LZF with literal runs only
        raw = b"".join(np.ascontiguousarray(table[name]).tobytes() for name in names)
        chunks = [raw[k:k + 32] for k in range(0, len(raw), 32)]
        compressed = b"".join(bytes([len(c) - 1]) + c for c in chunks)
        body = struct.pack("<II", len(compressed), len(raw)) + compressed
    path.write_bytes(header.encode() + body)


def cloud_table(n=200, seed=0):
    rng = np.random.default_rng(seed)
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("_pad", "u1", (4,)), ("rgb", "<f4")])
    table = np.zeros(n, dtype)
    table["x"], table["y"], table["z"] = rng.uniform(-1, 2, n), rng.uniform(-3, -1, n), rng.uniform(0, 0.5, n)
    colour = rng.integers(0, 256, (n, 3)).astype(np.uint32)
    table["rgb"] = ((colour[:, 0] << 16) | (colour[:, 1] << 8) | colour[:, 2]).view(np.float32)
    if n > 5:
        table["x"][5] = np.nan
    return table, colour


@pytest.mark.parametrize("mode", ["ascii", "binary", "binary_compressed"])
def test_pcd_modes_padding_and_packed_rgb(tmp_path, mode):
    table, colour = cloud_table()
    write_pcd(tmp_path / "c.pcd", table, mode)
    points = read_pcd(tmp_path / "c.pcd")
    assert points.shape == (200, 6)
    np.testing.assert_array_equal(points[:, :3], np.column_stack([table[a] for a in "xyz"]).astype(np.float64))
    np.testing.assert_array_equal(points[:, 3:], colour)


def test_pcd_separate_rgb_fields(tmp_path):
    dtype = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
    table = np.zeros(3, dtype)
    table["x"], table["z"], table["r"], table["b"] = [0, 1, 2], [1, 2, 3], [255, 0, 9], [1, 2, 3]
    write_pcd(tmp_path / "c.pcd", table, "binary")
    points = read_pcd(tmp_path / "c.pcd")
    np.testing.assert_array_equal(points[:, 3], [255, 0, 9])
    np.testing.assert_array_equal(points[:, 5], [1, 2, 3])


def test_lzf_back_references():
    # "abc" literally, then a back reference of 6 bytes at distance 3 (overlapping), then "d"
    stream = bytes([2]) + b"abc" + bytes([(4 << 5) | 0, 2]) + bytes([0]) + b"d"
    assert lzf_decompress(stream, 10) == b"abcabcabcd"
    with pytest.raises(ValueError, match="before the start"):
        lzf_decompress(bytes([(1 << 5), 9]), 3)


def test_real_pcd_binned_to_max_elevation():
    path = shared_data("grid_map") / "input_cloud.pcd"
    points = read_pcd(path)
    assert points.shape == (56423, 3)
    start = time.perf_counter()
    terrain = pointcloud_to_map(points, 0.05)
    seconds = time.perf_counter() - start
    assert seconds < loaded_limit(1.0), f"binning 56,423 points took {seconds:.3f} s"
    # independent per-point reference
    reference: dict[tuple[int, int], float] = {}
    for x, y, z in points:
        key = (int(np.floor(y / 0.05)), int(np.floor(x / 0.05)))
        reference[key] = max(reference.get(key, -np.inf), z)
    row0, col0 = min(k[0] for k in reference), min(k[1] for k in reference)
    assert (terrain.origin_x, terrain.origin_y) == pytest.approx((col0 * 0.05, row0 * 0.05))
    elevation = terrain.layer("elevation")
    assert np.isfinite(elevation).sum() == len(reference)
    for (row, col), z in reference.items():
        assert elevation[row - row0, col - col0] == np.float32(z)


def test_colour_of_the_highest_point_and_world_alignment():
    points = np.array([[-0.26, 0.01, 1.0, 255, 0, 0],
                       [-0.24, 0.02, 2.0, 0, 0, 255],   # same cell, higher: its colour wins
                       [0.35, 0.45, 0.5, 0, 255, 0]])
    terrain = pointcloud_to_map(points, 0.1)
    assert (terrain.origin_x, terrain.origin_y) == pytest.approx((-0.3, 0.0))
    assert terrain.shape == (5, 7)
    assert terrain.layer("elevation")[0, 0] == 2.0
    blue = rgb2lab(np.array([[[0.0, 0.0, 1.0]]]))[0, 0]
    assert terrain.layer("a")[0, 0] == pytest.approx(blue[1], rel=1e-5)
    assert terrain.layer("b")[0, 0] == pytest.approx(blue[2], rel=1e-5)
    same = pointcloud_to_map(np.column_stack([points[:, :3], points[:, 3:] / 255]), 0.1)
    np.testing.assert_allclose(same.layer("a"), terrain.layer("a"), rtol=1e-6)
    cropped = pointcloud_to_map(points, 0.1, origin=(0.0, 0.0), shape=(10, 10))
    assert np.isfinite(cropped.layer("elevation")).sum() == 1


def test_empty_and_bad_clouds(tmp_path):
    table, _ = cloud_table(0)
    write_pcd(tmp_path / "empty.pcd", table, "binary")
    with pytest.raises(FormatError, match="no points"):
        read_pcd(tmp_path / "empty.pcd")
    table, _ = cloud_table(10)
    write_pcd(tmp_path / "short.pcd", table, "binary")
    data = (tmp_path / "short.pcd").read_bytes()
    (tmp_path / "short.pcd").write_bytes(data[:-20])
    with pytest.raises(FormatError, match="truncated"):
        read_pcd(tmp_path / "short.pcd")
    (tmp_path / "text.pcd").write_text("hello world\n")
    with pytest.raises(FormatError, match="not a PCD file"):
        read_pcd(tmp_path / "text.pcd")
    with pytest.raises(MapError, match="finite"):
        pointcloud_to_map(np.full((4, 3), np.nan), 0.1)
    with pytest.raises(MapError, match=r"\[N, 3\]"):
        pointcloud_to_map(np.zeros((4, 4)), 0.1)
    with pytest.raises(BudgetError, match="coarser resolution"):
        pointcloud_to_map(np.array([[0, 0, 0], [1e4, 1e4, 0]]), 0.01)


def test_npy_points_and_no_pickles(tmp_path):
    points = np.array([[0.0, 0.0, 1.0], [0.2, 0.0, 3.0]])
    np.save(tmp_path / "p.npy", points)
    terrain = import_map(tmp_path / "p.npy", resolution=0.1)
    assert terrain.shape == (1, 3) and terrain.layer("elevation")[0, 2] == 3.0
    np.save(tmp_path / "obj.npy", np.array([{"x": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(FormatError, match="not a plain numeric"):
        import_map(tmp_path / "obj.npy")


# --- heightmaps --------------------------------------------------------------------------------

def test_terrain_png_flipped_and_scaled():
    path = shared_data("grid_map") / "terrain.png"
    image = np.asarray(Image.open(path).convert("L"), dtype=np.float64)
    terrain = heightmap_from_png(path, 0.02, 0.5)
    assert terrain.shape == (500, 500) and terrain.resolution == 0.02
    elevation = terrain.layer("elevation")
    # image row 0 (top) is the map's last row (largest y); colour turned grey, alpha ignored
    np.testing.assert_allclose(elevation[-1], image[0] / 255 * 0.5, atol=0.01)
    np.testing.assert_allclose(elevation[0], image[-1] / 255 * 0.5, atol=0.01)
    assert np.isfinite(elevation).all()


def test_chavez_heightmap_grey_and_grey_alpha():
    folder = shared_data("chavez2018") / "heightmaps"
    bars = heightmap_from_png(folder / "bars1.png", 10 / 512)
    assert bars.layer("elevation").max() == pytest.approx(76 / 255)
    custom = heightmap_from_png(folder / "custom1.png", 10 / 512)  # grey + alpha: height in channel 0
    first = np.asarray(Image.open(folder / "custom1.png"))[..., 0]
    np.testing.assert_allclose(custom.layer("elevation"), np.flipud(first) / 255, atol=1e-6)


def test_16_bit_png(tmp_path):
    values = np.array([[0, 65535], [32768, 1000]], dtype=np.uint16)
    Image.fromarray(values).save(tmp_path / "h.png")
    terrain = heightmap_from_png(tmp_path / "h.png", 0.1, 2.0)
    np.testing.assert_allclose(terrain.layer("elevation"), np.flipud(values) / 65535 * 2.0, rtol=1e-6)


# --- dispatch and resampling -------------------------------------------------------------------

def test_import_map_dispatch_and_errors(tmp_path):
    folder = shared_data("grid_map")
    assert import_map(folder / "grid_map.bag").shape == (120, 40)
    assert import_map(folder / "terrain.png", resolution=0.05, height_scale=2.0).layer("elevation").max() <= 2.0
    coarse = import_map(folder / "grid_map.bag", resolution=0.06)
    assert coarse.resolution == 0.06 and coarse.shape[1] <= 21
    (tmp_path / "m.xyz").write_text("1 2 3\n")
    with pytest.raises(FormatError, match="unknown map format '.xyz'"):
        import_map(tmp_path / "m.xyz")
    with pytest.raises(FormatError, match="no such file"):
        import_map(tmp_path / "missing.pcd")
    with pytest.raises(TerrexError, match="needs its resolution"):
        import_map(folder / "terrain.png")
    with pytest.raises(TerrexError, match="PNG heightmaps only"):
        import_map(folder / "grid_map.bag", height_scale=1.0)
    (tmp_path / "m.json").write_text("{not json")
    with pytest.raises(FormatError, match="m.json: not valid JSON"):
        import_map(tmp_path / "m.json")
    (tmp_path / "deep.json").write_text("[" * 200_000)      # a RecursionError in json, a FormatError here
    for read in (import_map, read_map_source):
        with pytest.raises(FormatError, match="deep.json: JSON nested deeper than"):
            read(tmp_path / "deep.json")


def assert_same_map(a: TerrainMap, b: TerrainMap) -> None:
    assert a.shape == b.shape and a.resolution == b.resolution and a.frame == b.frame
    assert (a.origin_x, a.origin_y) == (b.origin_x, b.origin_y) and a.channels == b.channels
    for name in a.channels:
        np.testing.assert_array_equal(a.layer(name), b.layer(name))


def test_import_map_chooses_by_content_whatever_the_name(tmp_path):
    from costmodel import write_map
    from costmodel.io.importers import map_format

    folder = shared_data("grid_map")
    native = {"resolution": 0.1, "origin": [1.0, -2.0], "frame": "odom",
              "layers": {"elevation": [[0.0, 0.5], [None, 1.5]], "a": [[1, 2], [3, 4]]}}
    (tmp_path / "native.json").write_text(json.dumps(native))
    points = np.random.default_rng(2).uniform([0, 0, 0], [1, 1, 0.2], size=(400, 3))
    np.save(tmp_path / "cloud.npy", points)
    write_map(tmp_path / "map.h5", TerrainMap({"elevation": np.arange(12.0).reshape(3, 4)}, 0.2))
    sources = {"bag": folder / "grid_map.bag", "pcd": folder / "input_cloud.pcd", "png": folder / "terrain.png",
               "json": tmp_path / "native.json", "npy": tmp_path / "cloud.npy", "hdf5": tmp_path / "map.h5"}
    options = {"png": {"resolution": 0.05}, "pcd": {"resolution": 0.1}}
    for kind, source in sources.items():
        expected = import_map(source, **options.get(kind, {}))
        for name in ("upload", "upload.bin", "wrong.png" if kind != "png" else "wrong.h5"):
            renamed = tmp_path / name
            renamed.write_bytes(source.read_bytes())
            assert map_format(renamed) == kind, (kind, name)
            assert_same_map(import_map(renamed, **options.get(kind, {})), expected)
        assert_same_map(import_map(renamed, format=kind, **options.get(kind, {})), expected)  # asked for
    assert import_map(tmp_path / "native.json").frame == "odom"
    with pytest.raises(FormatError, match="unknown map format 'las'"):
        import_map(tmp_path / "native.json", format="las")
    (tmp_path / "points.txt").write_text("1 2 3\n")   # a suffix no format has, content none knows
    with pytest.raises(FormatError, match="unknown map format '.txt'"):
        import_map(tmp_path / "points.txt")
    (tmp_path / "m.pcd").write_text("1 2 3\n")        # unknown content: the suffix names the reader
    with pytest.raises(FormatError, match="m.pcd: not a PCD file"):
        import_map(tmp_path / "m.pcd")


def test_sniff_reads_magic_numbers_and_structure():
    from costmodel.io.importers.sniff import describe, sniff

    assert sniff(b"\x89HDF\r\n\x1a\n\0\0") == "hdf5" and sniff(b"\x89PNG\r\n\x1a\n") == "png"
    assert sniff(b"#ROSBAG V2.0\nE") == "bag" and sniff(b"\x93NUMPY\x01\x00") == "npy"
    assert sniff(b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\n") == "pcd" and sniff(b"FIELDS x y z\n") == "pcd"
    assert sniff(b"\xef\xbb\xbf  \n{\"a\": 1}") == "json" and sniff(b"[1, 2]") == "json"
    assert sniff(b"1 2 3\n") is None and sniff(b"") is None and sniff(b"# only a comment\n") is None
    assert describe(b"PK\x03\x04") == "a zip archive (e.g. a torch.save file)" and describe(b"\x80\x04") == "a Python pickle"


@pytest.mark.parametrize("payload, words", [
    ([1, 2], "must be an object"),
    ({"resolution": 0.1, "layers": {"elevation": [[1]]}, "extra": 1}, "unknown field 'extra'"),
    ({"layers": {"elevation": [[1]]}}, "must be an object"),          # neither native nor grid_map
    ({"resolution": "0.1", "layers": {"elevation": [[1]]}}, "resolution must be numbers"),
    ({"resolution": 0.1, "origin": [0], "layers": {"elevation": [[1]]}}, "origin must be [x, y]"),
    ({"resolution": 0.1, "frame": 7, "layers": {"elevation": [[1]]}}, "frame must be a string"),
    ({"resolution": 0.1, "layers": {}}, "1 to 32 named layers"),
    ({"resolution": 0.1, "layers": {"elevation": [[1, 2], [3]]}}, "equal length"),
    ({"resolution": 0.1, "layers": {"elevation": [["x"]]}}, "numbers or null"),
    ({"resolution": 0.1, "layers": {"elevation": [[None]]}}, "every cell of every layer is unknown"),
    ({"resolution": 0.1, "layers": {"elevation": [[1e39]]}}, "beyond float32's range"),
    ({"resolution": -1, "layers": {"elevation": [[1]]}}, "resolution"),
    ({"resolution": 0.1, "layers": {"elevation": {"dtype": [[1]], "shape": [1, 1], "base64": "AACAPw=="}}},
     "base64 object"),
    ({"resolution": 0.1, "layers": {"elevation": {"shape": [2, 2], "base64": "AAAA"}}}, "cannot hold shape"),
    ({"resolution": 0.1, "layers": {"elevation": {"shape": [100000, 100000], "base64": ""}}}, "base64 object"),
    ({"resolution": 0.1, "layers": {"elevation": {"shape": [60000, 60000], "base64": ""}}}, "cell budget"),
])
def test_native_json_maps_name_what_is_wrong(payload, words):
    from costmodel.io.importers import map_from_json

    with pytest.raises(TerrexError, match=re.escape(words)):
        map_from_json(payload)


def test_native_json_base64_and_nested_layers_agree():
    import base64

    from costmodel.io.importers import map_from_json

    values = np.array([[0.0, 0.25], [np.nan, 2.0]], dtype=np.float32)
    nested = map_from_json({"resolution": 0.5, "layers": {"elevation": [[0.0, 0.25], [None, 2.0]]}})
    packed = map_from_json({"resolution": 0.5, "layers": {"elevation": {
        "dtype": "float64", "shape": [2, 2], "base64": base64.b64encode(values.astype("<f8").tobytes()).decode()}}})
    assert_same_map(nested, packed)
    np.testing.assert_array_equal(nested.layer("elevation"), values)   # row 0 is the bottom row, as given
    assert (nested.origin_x, nested.origin_y, nested.frame) == (0.0, 0.0, "map")


def test_resample_max_is_block_max():
    rng = np.random.default_rng(1)
    fine = rng.normal(size=(12, 18)).astype(np.float32)
    fine[0, 0] = np.nan
    terrain = TerrainMap({"elevation": fine, "a": fine * 2}, 0.1, origin_x=0.0, origin_y=0.0)
    coarse = resample_max(terrain, 0.3)
    expected = np.nanmax(fine.reshape(4, 3, 6, 3), axis=(1, 3))
    assert coarse.shape == (4, 6) and coarse.origin_x == 0.0
    np.testing.assert_array_equal(coarse.layer("elevation"), expected)
    np.testing.assert_array_equal(coarse.layer("a"), expected * 2)  # value of the highest sample
    with pytest.raises(MapError, match="finer"):
        resample_max(terrain, 0.05)


def test_bin_max_drops_points_off_a_given_grid():
    terrain = bin_max(np.array([0.05, 5.0]), np.array([0.05, 0.05]), np.array([1.0, 9.0]), 0.1,
                      origin=(0.0, 0.0), shape=(2, 2))
    assert np.nanmax(terrain.layer("elevation")) == 1.0


# --- corrupt input -----------------------------------------------------------------------------

@pytest.mark.parametrize("name, options", [("grid_map.bag", {}), ("input_cloud.pcd", {}),
                                           ("terrain.png", {"resolution": 0.1})])
def test_corrupt_files_give_terrex_errors(tmp_path, name, options):
    # Uploads are untrusted: truncated or bit-flipped files must fail with a TerrexError (a 4xx
    # in the service, one line in the CLI), never another exception or a warning.
    data = (shared_data("grid_map") / name).read_bytes()
    rng = np.random.default_rng(7)
    target = tmp_path / name
    for trial in range(40):
        corrupt = bytearray(data[: rng.integers(0, len(data))] if trial % 2 else data)
        if trial % 2 == 0:
            for index in rng.integers(0, len(corrupt), 40):
                corrupt[index] = rng.integers(0, 256)
        target.write_bytes(bytes(corrupt))
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            try:
                import_map(target, **options)
            except TerrexError:
                pass


def test_malformed_json_structures_give_terrex_errors():
    rng = np.random.default_rng(3)
    replacements = [None, "x", -1, 1e308, float("inf"), [], {}, [1, 2], True, 2.5, 10**20]
    for _ in range(300):
        message = synthetic_message()
        node, key = message, None
        # walk down to a random node, then replace or remove it
        while True:
            keys = list(node) if isinstance(node, dict) else list(range(len(node)))
            key = keys[rng.integers(0, len(keys))]
            child = node[key]
            if not isinstance(child, (dict, list)) or len(child) == 0 or len(child) > 10 or rng.random() < 0.3:
                break
            node = child
        if isinstance(node, dict) and rng.random() < 0.2:
            node.pop(key)
        else:
            node[key] = replacements[rng.integers(0, len(replacements))]
        try:
            gridmap_from_json(message)
        except TerrexError:
            pass
