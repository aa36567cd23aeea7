"""The bounds of issue 26 in the core, one by one: compressed data inflated up to what they
declare (bz2, lz4, zstd), bag declarations counted before rosbags parses them, compressed ROS 2
bags refused, PNG data checked against their header, chunks bounded to their dataset, text
bounded, and the poses budget read from the environment."""

from __future__ import annotations

import bz2
import io
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from PIL import Image

from tests.testkit import hostile_files as hf
from tests.testkit import hostile_uploads as hu
from costmodel.core import budget
from costmodel.core.budget import BudgetError
from costmodel.core.errors import FormatError
from costmodel.core.text import check_text
from costmodel.io.decompress import decompress_bounded
from costmodel.experiments.tasks import PREDICTIONS_FILE, load_predictions, model_dir
from costmodel.io.h5files import read_map
from costmodel.io.importers import import_map
from costmodel.io.importers.heightmap import check_png_data, read_heightmap_image
from costmodel.ros.bags.limits import check_ros2_metadata, field_lines
from costmodel.ros.bags.writer import write_bag
from tests.testkit.timing import loaded_limit

RAW = os.urandom(3000) + bytes(200_000)


def compressors():
    import lz4.frame

    try:
        from compression import zstd  # type: ignore[import-not-found]  # Python 3.14 only
    except ImportError:
        from backports import zstd  # type: ignore[no-redef]  # the backport, same name
    return {"bz2": bz2.compress, "lz4": lz4.frame.compress, "zstd": zstd.compress}


@pytest.mark.parametrize("codec", ["bz2", "lz4", "zstd"])
def test_decompression_gives_exactly_what_is_declared(codec):
    data = compressors()[codec](RAW)
    assert decompress_bounded(data, codec, len(RAW), "chunk") == RAW
    assert decompress_bounded(data + data, codec, 2 * len(RAW), "chunk") == RAW + RAW  # concatenated streams
    with pytest.raises(FormatError, match="inflate beyond the 202999 bytes declared"):
        decompress_bounded(data, codec, len(RAW) - 1, "chunk")
    with pytest.raises(FormatError, match="hold 203000 bytes, 203005 declared"):
        decompress_bounded(data, codec, len(RAW) + 5, "chunk")
    with pytest.raises(FormatError, match="chunk: (truncated|corrupt)"):
        decompress_bounded(data[: len(data) // 2], codec, len(RAW), "chunk")
    with pytest.raises(FormatError, match="chunk: corrupt"):
        decompress_bounded(b"not compressed at all" * 8, codec, len(RAW), "chunk")


def test_a_declaration_over_the_input_budget_is_refused_before_inflating(budget_of):
    budget_of(1000)  # 16 000 bytes of input
    with pytest.raises(BudgetError, match="declares 16001 bytes once decompressed, more than the input budget of 1600"):
        decompress_bounded(b"", "bz2", 16_001, "chunk")


@pytest.fixture()
def budget_of():
    saved = budget.max_cells()
    yield budget.set_max_cells
    budget.set_max_cells(saved)


def test_field_lines_count_what_a_definition_declares():
    definition = ("# a comment\nstd_msgs/Header header\n\nfloat64 x  # trailing\nuint8 A=1\n" + "=" * 80 +
                  "\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\n")
    assert field_lines(definition) == 5


def test_a_ros2_bag_compressed_as_a_whole_is_refused(tmp_path):
    bag = write_bag(tmp_path / "bag", [("/odom", "nav_msgs/msg/Odometry", 10**18, {})], ros=2, storage="sqlite3")
    check_ros2_metadata(bag)  # uncompressed: fine
    text = (bag / "metadata.yaml").read_text()
    (bag / "metadata.yaml").write_text(text.replace("compression_mode: ''", "compression_mode: file")
                                       .replace("compression_format: ''", "compression_format: zstd"))
    with pytest.raises(FormatError, match="compression_mode file.*inflate without a declared size"):
        check_ros2_metadata(bag)


@pytest.mark.parametrize("mode, shape", [("L", (37, 53)), ("RGB", (37, 53, 3)), ("RGBA", (37, 53, 4)),
                                         ("LA", (37, 53, 2)), ("I;16", (37, 53))])
@pytest.mark.parametrize("interlace", [0, 1])
def test_well_formed_pngs_pass_the_data_check(tmp_path, mode, shape, interlace):
    rng = np.random.default_rng(1)
    pixels = rng.integers(0, 65535 if mode == "I;16" else 255, shape).astype(np.uint16 if mode == "I;16" else np.uint8)
    path = tmp_path / "image.png"
    (Image.fromarray(pixels) if mode == "I;16" else Image.fromarray(pixels, mode=mode)).save(path, interlace=interlace)
    check_png_data(path)
    grey = read_heightmap_image(path)
    assert grey.shape == (37, 53) and np.isfinite(grey).all()
    # rows in map order are the image's upside down
    assert np.array_equal(read_heightmap_image(path, bottom_up=True, dtype=np.float64), grey[::-1])


@pytest.mark.parametrize("build, words", [
    (lambda p: hf.png(p, 4096, 4096, rows=3), "truncated PNG: its image data hold 12291 of the 16781312 bytes"),
    (lambda p: hf.png(p, 64, 64, rows=65), "inflate beyond the 4160 bytes"),
    (lambda p: p.write_bytes(hf.png(p, 64, 64).read_bytes()[:60]), "truncated PNG"),
], ids=["short-data", "padded-data", "cut-file"])
def test_a_png_that_does_not_hold_what_it_declares_is_refused(tmp_path, build, words):
    path = tmp_path / "bad.png"
    build(path)
    with pytest.raises(FormatError, match=words):
        import_map(path, resolution=0.1)


@pytest.mark.slow  # h5py compresses a 4096² chunk to write the file (about 0.5 s of CPU)
def test_chunks_are_bounded_to_their_dataset(tmp_path):
    with pytest.raises(FormatError, match="2 x 2 elements declares chunks of 4096 x 4096"):
        read_map(hu.chunked_map_h5(tmp_path / "chunky.h5"))
    fine = hu.chunked_map_h5(tmp_path / "fine.h5", shape=(2, 2), chunks=(512, 512))  # under SMALL_CHUNK: allowed
    assert read_map(fine).shape == (2, 2)


def test_text_is_bounded_and_printable():
    assert check_text("hall", "area", 4) == "hall"
    for bad, words in (("hall!", "must have 0 to 4 characters"), ("a\nb", r"U\+000A"), ("\ud800", r"U\+D800"),
                       (3, "must be text")):
        with pytest.raises(FormatError, match=words):
            check_text(bad, "area", 4)


def test_the_poses_budget_comes_from_the_environment(tmp_path):
    path = hu.run_file(tmp_path / "run.h5", n=40)
    code = ("import sys; from costmodel.io.h5files import read_run\n"
            "try: read_run(sys.argv[1])\nexcept Exception as exc: print(type(exc).__name__, exc)")
    done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=loaded_limit(120),
                          env={**os.environ, "TERREX_MAX_POSES": "39"})
    assert "BudgetError" in done.stdout and "40 poses exceed the poses budget of 39" in done.stdout, done
    bad = subprocess.run([sys.executable, "-c", "from costmodel.core.budget import max_poses; max_poses()"],
                         capture_output=True, text=True, timeout=loaded_limit(120), env={**os.environ, "TERREX_MAX_POSES": "x"})
    assert "TERREX_MAX_POSES must be a positive integer number of poses" in bad.stderr


def _npz(path, members: dict[str, bytes], compression=zipfile.ZIP_DEFLATED):
    with zipfile.ZipFile(path, "w", compression) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return path


def _npy_bytes(shape, data: bytes = b"", dtype: str = "<f4") -> bytes:
    handle = io.BytesIO()
    np.lib.format.write_array_header_1_0(handle, {"descr": dtype, "fortran_order": False, "shape": shape})
    return handle.getvalue() + data


def test_stored_predictions_are_read_within_the_budgets(tmp_path):
    """An experiment cache is a user's folder: its predictions.npz is read as outside input, each
    array's header checked (one value per pose, the poses budget, the input budget) before its
    data; a member holding less than it declares is refused, however its zip entry inflates."""
    folder = model_dir(tmp_path, "k")
    folder.mkdir(parents=True)
    stored = {"run_a": np.linspace(0.0, 1.0, 7, dtype=np.float32), "run_b": np.arange(3, dtype=np.float64)}
    np.savez_compressed(folder / PREDICTIONS_FILE, **stored)
    found = load_predictions(tmp_path, "k")
    assert found.keys() == stored.keys()
    for name, values in stored.items():
        np.testing.assert_array_equal(found[name], values)
        assert found[name].dtype == values.dtype and found[name].flags.writeable
    _npz(folder / PREDICTIONS_FILE, {"huge.npy": _npy_bytes((budget.max_poses() + 1,))})
    with pytest.raises(BudgetError, match=r"\(huge\).*poses budget"):
        load_predictions(tmp_path, "k")
    _npz(folder / PREDICTIONS_FILE, {"short.npy": _npy_bytes((1000,), b"\0" * 40)})
    with pytest.raises(FormatError, match="truncated"):
        load_predictions(tmp_path, "k")
    _npz(folder / PREDICTIONS_FILE, {"flat.npy": _npy_bytes((2, 2), b"\0" * 16)})
    with pytest.raises(FormatError, match="not one value per pose"):
        load_predictions(tmp_path, "k")
    _npz(folder / PREDICTIONS_FILE, {"code.pkl": b"not an array"})
    with pytest.raises(FormatError, match="not an .npz of arrays"):
        load_predictions(tmp_path, "k")
    np.savez_compressed(folder / PREDICTIONS_FILE, run_a=np.random.default_rng(0).random(5000))
    damaged = bytearray((folder / PREDICTIONS_FILE).read_bytes())
    damaged[4000:4060] = bytes(60)  # inside the data's deflate stream: zlib's error or the CRC check's
    (folder / PREDICTIONS_FILE).write_bytes(bytes(damaged))
    with pytest.raises(FormatError, match="not a readable .npz"):
        load_predictions(tmp_path, "k")
    (folder / PREDICTIONS_FILE).write_bytes(b"PK\x03\x04 broken")
    with pytest.raises(FormatError, match="not a readable .npz"):
        load_predictions(tmp_path, "k")
