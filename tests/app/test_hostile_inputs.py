"""Issue 11's hostile inputs against the core readers and the CLI, built for real.

Each must give a clean TerrexError of the right kind, read nothing outside the file, and
allocate nothing of the size it declares: the worst ones are read in a fresh process that
reports seconds and peak RSS growth (tests/hostile_files.py), which must stay under 1 s and
200 MB. The server side of the leak is in test_service_hostile_files.py.
"""

from __future__ import annotations

import json
import os
import re
import struct
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
from tests.testkit.dense import random_model

from tests.testkit import hostile_files as hf
from costmodel.core import budget
from costmodel.model.artifact import CARD_FILE, WEIGHTS_FILE, network_from_bytes, read_artifact, sha256
from costmodel.model.card_checks import parse_card
from costmodel.core.budget import BudgetError
from costmodel.core.errors import FormatError, MapError, ModelError
from costmodel.io.h5files import file_format, read_map, read_run, write_map, write_run
from costmodel.io.h5safety import MAX_DEPTH
from costmodel.io.importers import import_map
from costmodel.io.json_input import parse_json
from costmodel.ros.gridmap import gridmap_from_json
from costmodel.core.terrain_map import TerrainMap
from tests.testkit.files import make_run
from tests.testkit.timing import loaded_limit

from app.cli.main import main

TERREX = Path(sys.executable).with_name("terrex")
MAX_SECONDS = 1.0  # on an idle machine; scaled by the load per core (a refused PCD line took 1.02 s beside two busy loops)
MAX_GROWTH_MB = 200.0


@pytest.fixture()
def secret(tmp_path) -> Path:
    return hf.secret_file(tmp_path / "secret.txt")


@pytest.fixture()
def budget_of():
    """Set the process-wide cell budget for one test, restored afterwards."""
    saved = budget.max_cells()
    yield budget.set_max_cells
    budget.set_max_cells(saved)


def assert_no_secret(text: str) -> None:
    assert hf.SECRET.decode() not in text and "TERREX-TEST" not in text, text


# --- 1. self-contained HDF5 ----------------------------------------------------------------------

def test_external_storage_is_refused_naming_the_layer_and_reading_nothing(tmp_path, secret):
    path = hf.leak_h5(tmp_path / "leak.h5", secret)
    for reader in (read_map, read_run, file_format, import_map):
        with pytest.raises(FormatError) as caught:
            reader(path)
        message = str(caught.value)
        assert "/map/elevation uses external storage" in message and "self-contained" in message, message
        assert str(path) in message
        assert_no_secret(message)


@pytest.mark.parametrize("build, expected", [
    (lambda d, s: hf.external_link_h5(d / "x.h5", hf.secret_h5(d / "s.h5")), "/map/elevation is an external link"),
    (lambda d, s: hf.external_group_h5(d / "x.h5", hf.secret_h5(d / "s.h5")), "/map is an external link"),
    (lambda d, s: hf.soft_link_h5(d / "x.h5"), "/map/elevation is a soft link (to /hidden)"),
    (lambda d, s: hf.virtual_h5(d / "x.h5", hf.secret_h5(d / "s.h5")), "/map/elevation is a virtual dataset"),
    (lambda d, s: hf.lzf_h5(d / "x.h5"), "/map/elevation uses the HDF5 filter lzf"),
    (lambda d, s: hf.deep_groups_h5(d / "x.h5"), f"nested deeper than {MAX_DEPTH} groups"),
], ids=["external-link", "external-group", "soft-link", "virtual", "lzf-filter", "deep-groups"])
def test_links_and_storage_leaving_the_file_are_refused(tmp_path, secret, build, expected):
    path = build(tmp_path, secret)
    with pytest.raises(FormatError) as caught:
        read_map(path)
    assert expected in str(caught.value), caught.value
    assert_no_secret(str(caught.value))


def test_a_run_file_with_an_external_trajectory_is_refused(tmp_path, secret):
    run_file = write_run(tmp_path / "run.h5", make_run())
    path = hf.external_run_h5(tmp_path / "leak-run.h5", run_file, secret)
    with pytest.raises(FormatError, match="/trajectory/x uses external storage") as caught:
        read_run(path)
    assert_no_secret(str(caught.value))
    assert len(read_run(run_file).trajectory) == 30  # the untouched original still reads


def test_too_many_links_are_refused(tmp_path, monkeypatch):
    path = hf.plain_map_h5(tmp_path / "m.h5")
    with h5py.File(path, "a") as handle:
        for k in range(20):
            handle.create_group(f"extra{k}")
    read_map(path)
    monkeypatch.setattr("costmodel.io.h5safety.MAX_LINKS", 10)
    with pytest.raises(FormatError, match="more than 10 links"):
        read_map(path)


def test_a_hard_link_cycle_ends_the_walk(tmp_path):
    path = hf.plain_map_h5(tmp_path / "m.h5")
    with h5py.File(path, "a") as handle:
        handle["loop"] = handle["/"]  # a hard link from the root to itself
    assert read_map(path).shape == (8, 8)


def test_multi_and_family_driver_files_are_refused(tmp_path):
    with h5py.File(tmp_path / "split", "w", driver="split") as handle:
        handle.create_group("map")
    with h5py.File(tmp_path / "fam%d.h5", "w", driver="family", memb_size=4096) as handle:
        handle.create_dataset("x", data=np.zeros(4096))
    for name in ("split-m.h5", "fam0.h5"):
        with pytest.raises(FormatError, match="not a readable HDF5 file"):
            read_map(tmp_path / name)


def test_a_user_block_is_harmless(tmp_path):
    terrain = TerrainMap({"elevation": np.arange(12.0).reshape(3, 4)}, 0.1)
    with h5py.File(tmp_path / "ub.h5", "w", userblock_size=512) as handle:
        handle.attrs.update(format="terrex-map", version=1)
        from costmodel.io.h5files import write_map_group
        write_map_group(handle.create_group("map"), terrain)
    np.testing.assert_array_equal(read_map(tmp_path / "ub.h5").layer("elevation"), terrain.layer("elevation"))


# --- 2. declared sizes, read in a fresh process (time and memory measured) -------------------------

@pytest.fixture(scope="module")
def hostile(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("hostile")
    run_file = write_run(d / "run.h5", make_run())
    model_dir = random_model(["elevation", "a", "b"], 8).save(d / "model")
    card = json.loads((model_dir / CARD_FILE).read_text())
    wide = d / "wide-card"
    wide.mkdir()
    (wide / WEIGHTS_FILE).write_bytes((model_dir / WEIGHTS_FILE).read_bytes())
    channels = [f"c{k}" for k in range(8000)]
    card_wide = dict(card, channels=channels, architecture=dict(card["architecture"], layers=dict(
        card["architecture"]["layers"], conv1=4096, conv2=4096, dense=4096)))
    (wide / CARD_FILE).write_text(json.dumps(card_wide))
    nested = d / "nested-card"
    nested.mkdir()
    (nested / WEIGHTS_FILE).write_bytes((model_dir / WEIGHTS_FILE).read_bytes())
    (nested / CARD_FILE).write_text(hf.nested_json(100_000))
    (d / "grid_map.json").write_text(json.dumps(hf.gridmap_message(1e6)))
    return {
        "fill": hf.fill_value_h5(d / "fill.h5", 20000),
        "declared": hf.fill_value_h5(d / "declared.h5", 100000),
        "bomb": hf.gzip_bomb_h5(d / "bomb.h5", 1024),
        "small_bomb": hf.gzip_bomb_h5(d / "small-bomb.h5", 256),
        "chunk": hf.huge_chunk_h5(d / "chunk.h5"),
        "run": hf.long_run_h5(d / "long-run.h5", run_file),
        "png": hf.grey_png(d / "big.png", 13000, 13000),
        "pcd": hf.two_point_pcd(d / "two.pcd"),
        "pcd_points": hf.compressed_pcd(d / "many.pcd", 70_000_000, 1000),
        "pcd_lzf": hf.compressed_pcd(d / "lzf.pcd", 1, 1_400_000 * 88),
        "pcd_line": hf.long_line_pcd(d / "line.pcd", 64),
        "npy": hf.npy_header_only(d / "huge.npy", (10**11, 3)),
        "grid_map": d / "grid_map.json",
        "wide_card": wide,
        "nested_card": nested,
    }


CASES = [  # (name, call, arguments, error class, words in the message)
    ("fill", "costmodel.io.h5files:read_map", {}, "costmodel.core.budget.BudgetError", "20000 x 20000 cells exceed"),
    ("declared", "costmodel.io.h5files:read_map", {}, "costmodel.core.budget.BudgetError", "100000 x 100000 cells exceed"),
    ("bomb", "costmodel.io.h5files:read_map", {}, "costmodel.core.errors.FormatError", "decompression bomb"),
    ("chunk", "costmodel.io.h5files:read_map", {}, "costmodel.core.errors.FormatError", "chunks of 5000 x 5000"),
    ("run", "costmodel.io.h5files:read_run", {}, "costmodel.core.budget.BudgetError", "exceed the input budget"),
    ("png", "costmodel.io.importers:import_map", {"resolution": 0.1}, "costmodel.core.budget.BudgetError",
     "PNG of 13000 x 13000 pixels"),
    ("pcd", "costmodel.io.importers:import_map", {"resolution": 0.0001001}, "costmodel.core.budget.BudgetError",
     "cells exceed the cell budget"),
    ("pcd_points", "costmodel.io.importers:import_map", {}, "costmodel.core.budget.BudgetError", "70000000 points"),
    ("pcd_lzf", "costmodel.io.importers:import_map", {}, "costmodel.core.errors.FormatError", "more than the declared 12"),
    ("pcd_line", "costmodel.io.importers:import_map", {}, "costmodel.core.errors.FormatError", "line is longer"),
    ("npy", "costmodel.io.importers:import_map", {}, "costmodel.core.budget.BudgetError", "exceed the input budget"),
    ("grid_map", "costmodel.io.importers:import_map", {}, "costmodel.core.budget.BudgetError", "1e+08 x 1e+08 cells"),
    ("wide_card", "costmodel.model.artifact:read_artifact", {}, "costmodel.core.errors.ModelError", "1..1024, got 4096"),
    ("nested_card", "costmodel.model.artifact:read_artifact", {}, "costmodel.core.errors.ModelError", "nested deeper"),
]


def test_hostile_inputs_fail_fast_and_small(hostile):
    calls = [(call, [str(hostile[name])], options) for name, call, options, _, _ in CASES]
    control = [("numpy:ones", [40_000_000], {}),                              # 320 MB: the probe sees memory
               ("hostile_files:read_with_h5py", [str(hostile["small_bomb"])], {})]  # h5py alone inflates it
    reports = hf.probe(calls + control)
    max_seconds = loaded_limit(MAX_SECONDS)
    failures = []
    for (name, _, _, error, words), report in zip(CASES, reports):
        if (report["error"] != error or words not in (report["message"] or "")
                or report["seconds"] >= max_seconds or report["rss_growth_mb"] >= MAX_GROWTH_MB):
            failures.append((name, report))
    assert not failures, failures
    print("\n" + "\n".join(f"{name:12s} {r['seconds'] * 1000:7.1f} ms {r['rss_growth_mb']:6.1f} MB  {r['message'][:90]}"
                           for (name, *_), r in zip(CASES, reports)))
    ones, raw_bomb = reports[len(CASES):]
    assert ones["error"] is None and ones["rss_growth_mb"] > 250, ones
    assert raw_bomb["error"] is None and raw_bomb["rss_growth_mb"] > 200, raw_bomb


def test_the_budget_setting_moves_every_limit(tmp_path, budget_of):
    png = hf.grey_png(tmp_path / "g.png", 40, 30)
    np.save(tmp_path / "p.npy", np.zeros((1500, 3)))
    assert import_map(png, resolution=0.1).shape == (30, 40)
    budget_of(1000)
    with pytest.raises(BudgetError, match="40 x 30 pixels: 30 x 40 cells exceed the cell budget of 1000"):
        import_map(png, resolution=0.1)
    with pytest.raises(BudgetError, match="input budget of 4000"):  # 4500 values > 4 x 1000
        import_map(tmp_path / "p.npy")
    with pytest.raises(BudgetError):
        TerrainMap({"elevation": np.zeros((40, 30))}, 0.1)
    with pytest.raises(BudgetError, match="5 layers"):
        TerrainMap({f"l{k}": np.zeros((30, 30)) for k in range(5)}, 0.1)  # 900 cells, 4500 values


def test_npy_headers_are_checked_before_the_data(tmp_path):
    for shape in [(100, 4), (100,), (10, 3, 1)]:
        with pytest.raises(FormatError, match=r"\[N, 3\]"):
            import_map(hf.npy_header_only(tmp_path / "s.npy", shape))
    with pytest.raises(FormatError, match="truncated"):
        import_map(hf.npy_header_only(tmp_path / "t.npy", (100, 3)))
    with pytest.raises(FormatError, match="not a plain numeric"):
        import_map(hf.npy_header_only(tmp_path / "c.npy", (4, 3), "<c16"))
    points = np.asfortranarray(np.array([[0.0, 0.0, 1.0], [0.2, 0.0, 3.0]]))
    np.save(tmp_path / "f.npy", points)
    assert import_map(tmp_path / "f.npy", resolution=0.1).layer("elevation")[0, 2] == 3.0


def test_pcd_point_counts_are_checked(tmp_path):
    path = tmp_path / "neg.pcd"
    path.write_text(hf._pcd_header(-1, "binary").replace("WIDTH -1", "WIDTH 1"))
    with pytest.raises(FormatError, match="must not be negative"):
        import_map(path)
    uneven = tmp_path / "uneven.pcd"
    uneven.write_text(hf._pcd_header(2, "ascii") + "0 0 0\n1 1\n")
    with pytest.raises(FormatError, match="ascii"):
        import_map(uneven)


def test_grid_map_json_declared_size_is_checked_before_allocating():
    with pytest.raises(BudgetError, match=r"grid_map message .*1e\+08 x 1e\+08 cells"):
        gridmap_from_json(hf.gridmap_message(1e6))
    with pytest.raises(FormatError):  # within the budget, but the data do not fill it
        gridmap_from_json(hf.gridmap_message(10.0))


# --- 3. values --------------------------------------------------------------------------------------

@pytest.mark.parametrize("options, words", [
    ({"resolution": 1e308}, "resolution must be 0.0001 to 1000"),
    ({"resolution": float("nan")}, "resolution"),
    ({"resolution": 0.0}, "resolution"),
    ({"resolution": 5e-5}, "resolution"),
    ({"resolution": True}, "resolution must be a number"),
    ({"origin_x": float("inf")}, "origin"),
    ({"origin_y": 1e12}, "origin"),
    ({"frame": "ma\x00p"}, "control character U+0000"),
    ({"frame": "map\n"}, "control character U+000A"),
    ({"frame": ""}, "1 to 256 characters"),
    ({"frame": "x" * 300}, "1 to 256 characters"),
    ({"frame": "\ud800"}, "U+D800"),
    ({"layers": {"a/b": np.zeros((2, 2))}}, "must not contain '/'"),
    ({"layers": {".": np.zeros((2, 2))}}, "must not contain '/'"),
    ({"layers": {"elevation": np.array([[0.0, np.inf]])}}, "infinite values"),
    ({"layers": {"elevation": np.array([[0.0, -np.inf]])}}, "infinite values"),
    ({"layers": {"elevation": np.array([[0.0, 1e39]])}}, "beyond float32's range"),
])
def test_maps_refuse_absurd_geometry_names_and_values(options, words):
    arguments = {"layers": {"elevation": np.zeros((2, 2))}, "resolution": 0.1, **options}
    with pytest.raises(MapError, match=re.escape(words)):
        TerrainMap(**arguments)


def test_nan_is_unknown_and_float32_extremes_are_values():
    big = float(np.finfo(np.float32).max)
    terrain = TerrainMap({"elevation": np.array([[np.nan, big], [-big, 0.0]])}, 1e-4, -1e9, 1e9, "odom/ü")
    assert np.isnan(terrain.layer("elevation")[0, 0]) and terrain.layer("elevation")[0, 1] == np.float32(big)


@pytest.mark.parametrize("attrs, values, dtype, words", [
    ({"resolution": 1e308}, None, "f4", "resolution must be"),
    ({"origin_x": np.inf}, None, "f4", "origin"),
    ({"frame": np.bytes_(b"ma\x00p")}, None, "f4", "control character U+0000"),
    ({"frame": np.bytes_(b"\xff\xfe")}, None, "f4", "not UTF-8"),
    ({"resolution": np.full(1000, 0.1)}, None, "f4", "must be a single value"),
    ({}, np.full((4, 4), 1e39), "f8", "beyond float32's range"),
    ({}, np.full((4, 4), -np.inf), "f4", "infinite values"),
    ({}, np.zeros((4, 4), bool), "?", "2-D numeric array"),
])
def test_map_files_with_absurd_attributes_or_values_are_format_errors(tmp_path, attrs, values, dtype, words):
    path = hf.plain_map_h5(tmp_path / "m.h5", values, dtype, **attrs)
    with pytest.raises(FormatError, match=re.escape(words)) as caught:
        read_map(path)
    assert str(path) in str(caught.value)


def test_a_map_that_reads_writes_back(tmp_path):
    terrain = TerrainMap({"elevation": np.ones((3, 3))}, 0.075, frame="odom/ü")
    assert read_map(write_map(tmp_path / "m.h5", terrain)).frame == "odom/ü"


# --- 4. model artifacts ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def artifact(tmp_path_factory):
    directory = random_model(["elevation", "a", "b"], 8).save(tmp_path_factory.mktemp("artifact") / "model")
    return (directory / WEIGHTS_FILE).read_bytes(), json.loads((directory / CARD_FILE).read_text())


def _layers(card: dict, **widths) -> dict:
    return dict(card, architecture=dict(card["architecture"], layers=dict(card["architecture"]["layers"], **widths)))


@pytest.mark.parametrize("change, words", [
    (lambda c: dict(c, window=10**12), "window must be an integer of 6 to 128 cells"),
    (lambda c: _layers(c, conv1=4096), "conv1 must be an integer in 1..1024"),
    (lambda c: _layers(c, dense=0), "dense must be an integer in 1..1024"),
    (lambda c: _layers(c, c_max=1e300), "c_max must be a positive number up to"),
    (lambda c: _layers(c, dropout=float("nan")), "dropout"),
    (lambda c: dict(c, channels=[f"c{k}" for k in range(8000)]), "8000 channels, at most 32"),
    (lambda c: dict(c, channels=["elevation", "a\x00"]), "control character"),
    (lambda c: dict(c, resolution=1e308), "resolution must be in"),
    (lambda c: dict(c, max_unknown_fraction=float("nan")), "max_unknown_fraction"),
    (lambda c: dict(c, version=0), "version must be in"),
    (lambda c: dict(c, normalisation=dict(c["normalisation"], scales={"a": 1e300, "b": 0.02})), "scales"),
    (lambda c: dict(c, lineage={"teacher": None, "adapter": None, "frozen_layers": 99}), "frozen_layers"),
])
def test_cards_with_absurd_declarations_are_refused_before_building(artifact, change, words):
    weights, card = artifact
    with pytest.raises(ModelError, match=re.escape(words)):
        network_from_bytes(weights, change(card))


def test_card_json_depth_and_numbers_are_bounded(artifact, tmp_path):
    weights, card = artifact
    for text, words in [(hf.nested_json(100_000), "nested deeper than 64"),
                        (json.dumps({"metrics": json.loads(hf.nested_json(900))}), "nested deeper than 64"),
                        ("1" * 5000, "not valid JSON"), ("[1, 2", "not valid JSON"), ("[1]", "JSON object")]:
        with pytest.raises(ModelError, match=words):
            parse_card(text)
    with pytest.raises(ModelError, match="more than a card may have"):
        parse_card(" " * (9 << 20))
    assert parse_card(json.dumps(card)) == card
    assert parse_json('{"a": [[1]]}', "x") == {"a": [[1]]}
    (tmp_path / WEIGHTS_FILE).write_bytes(weights)
    (tmp_path / CARD_FILE).write_text(json.dumps(dict(card, max_unknown_fraction=float("nan"))))  # NaN literal
    with pytest.raises(ModelError, match="max_unknown_fraction"):
        read_artifact(tmp_path)


def _safetensors(header: dict, data: bytes = b"") -> bytes:
    text = json.dumps(header).encode()
    return struct.pack("<Q", len(text)) + text + data


def test_weight_shapes_are_checked_from_the_header_before_loading(artifact):
    weights, card = artifact
    (size,) = struct.unpack("<Q", weights[:8])
    header = json.loads(weights[8:8 + size])
    # a header declaring a 4096 x 4096 x 2 x 2 conv2 over a few bytes of data: refused from the header
    header["body.conv2.weight"] = {"dtype": "F32", "shape": [4096, 4096, 2, 2], "data_offsets": [0, 268435456]}
    forged = _safetensors(header, weights[8 + size:])
    with pytest.raises(ModelError, match=r"body.conv2.weight' is F32 \(4096, 4096, 2, 2\), the card's architecture "
                                         r"needs F32 \(64, 32, 2, 2\)"):
        network_from_bytes(forged, dict(card, weights_sha256=sha256(forged)))
    nested = struct.pack("<Q", 200_000) + hf.nested_json(100_000).encode()
    with pytest.raises(ModelError, match="not a safetensors file"):
        network_from_bytes(nested, dict(card, weights_sha256=sha256(nested)))


# --- 5. the CLI --------------------------------------------------------------------------------------

def terrex(*args, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    # the timeout: a hang guard of an idle machine, scaled by the load per core
    return subprocess.run([str(TERREX), *map(str, args)], capture_output=True, text=True, timeout=loaded_limit(120),
                          env={**os.environ, **(env or {})})


def terrex_here(capsys, *args) -> SimpleNamespace:
    """``terrex ARGS`` run by :func:`app.cli.main.main` in this process, its output captured: the
    same answer without a fresh Python's imports (~1.5 CPU-s a command). Not for ``--max-cells``,
    which sets the process's budget (and its environment, for the processes it starts)."""
    assert "--max-cells" not in args
    returncode = main([str(arg) for arg in args])
    out, err = capsys.readouterr()
    return SimpleNamespace(returncode=returncode, stdout=out, stderr=err)


def assert_one_error(result: subprocess.CompletedProcess | SimpleNamespace, words: str) -> str:
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 1, (result.returncode, result.stderr)
    assert len(lines) == 1 and lines[0].startswith("terrex: error: ") and words in lines[0], result.stderr
    assert "Traceback" not in result.stderr
    assert_no_secret(result.stdout + result.stderr)
    return lines[0]


def test_cli_refuses_the_leak_and_writes_nothing(tmp_path, secret):
    leak = hf.leak_h5(tmp_path / "leak.h5", secret)
    assert_one_error(terrex("map", "import", leak, "--out", tmp_path / "x.h5"),
                     f"{leak}: /map/elevation uses external storage ({secret})")
    assert not (tmp_path / "x.h5").exists()
    link = hf.external_link_h5(tmp_path / "link.h5", hf.secret_h5(tmp_path / "s.h5"))
    assert_one_error(terrex("map", "show", link, "--png", tmp_path / "x.png"), "is an external link")
    assert not (tmp_path / "x.png").exists()


def test_cli_cell_budget_option_and_variable(tmp_path):
    png = hf.grey_png(tmp_path / "g.png", 20, 20)
    out = tmp_path / "m.h5"
    assert terrex("map", "import", png, "--resolution", 0.1, "--out", out).returncode == 0
    assert_one_error(terrex("--max-cells", 100, "map", "import", png, "--resolution", 0.1, "--out", out),
                     "20 x 20 cells exceed the cell budget of 100 cells")
    assert_one_error(terrex("map", "import", png, "--resolution", 0.1, "--out", out, env={"TERREX_MAX_CELLS": "100"}),
                     "cell budget of 100 cells")
    assert terrex("--max-cells", 400, "map", "import", png, "--resolution", 0.1, "--out", out,
                  env={"TERREX_MAX_CELLS": "100"}).returncode == 0  # the option wins over the variable
    assert_one_error(terrex("--max-cells", 0, "map", "show", out, "--png", tmp_path / "x.png"), "positive integer")
    assert_one_error(terrex("map", "show", out, "--png", tmp_path / "x.png", env={"TERREX_MAX_CELLS": "lots"}),
                     "TERREX_MAX_CELLS must be a positive integer")


@pytest.mark.slow  # the module's hostile files (1.5 CPU-s to build) and six commands in this process
def test_cli_refuses_declared_sizes_and_hostile_cards(tmp_path, hostile, capsys):
    # in this process: the two tests above run the command itself (its exit status, stderr's one line)
    assert_one_error(terrex_here(capsys, "map", "import", hostile["npy"], "--out", tmp_path / "x.h5"),
                     "exceed the input budget")
    assert_one_error(terrex_here(capsys, "map", "import", hostile["fill"], "--out", tmp_path / "x.h5"),
                     "exceed the cell budget")
    terrain = write_map(tmp_path / "m.h5", TerrainMap({"elevation": np.zeros((20, 20))}, 0.075))
    assert_one_error(terrex_here(capsys, "costmap", "--model", hostile["nested_card"], "--map", terrain,
                                 "--out", tmp_path / "c.npy"), "nested deeper than 64")
    assert not (tmp_path / "c.npy").exists()
    huge = hf.npy_header_only(tmp_path / "huge-cost.npy", (100000, 100000))
    assert_one_error(terrex_here(capsys, "plan", "--costmap", huge, "--start", "0,0", "--goal", "1,1"),
                     "costmap: 100000 x 100000 cells exceed the cell budget")
    np.save(tmp_path / "blocked.npy", np.array([[1.0, np.inf], [1.0, 1.0]]))  # inf: a blocked cell, drawn blank
    assert terrex_here(capsys, "plan", "--costmap", tmp_path / "blocked.npy", "--start", "0,0", "--goal", "1,1",
                       "--png", tmp_path / "p.png").returncode == 0

