"""Hostile ROS bags of issue 26 uploaded to a real ``terrex serve`` (token set): definitions of
thousands of fields, chunks that inflate beyond what they declare (bz2, lz4) or declare more
than the budget. Each is a 4xx naming the upload within 2 s, the server and its parse workers
grow by less than 300 MB, liveness stays under 50 ms p99 during it, nothing is stored, and
ordinary requests after them are answered as before. Honest bags of both compressions are
stored."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.testkit import hostile_bags as hb
from tests.testkit.measured import Server, assert_in_time, assert_refused, measure, serving

TOKEN = "hostile-bags-token"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    # no compute worker processes: bags are uploads, parsed in the parse workers (whose memory is
    # measured), and never reach one; nothing here plans (TERREX_WARM_UP=0: no planner kernels loaded)
    with serving(tmp_path_factory.mktemp("hostile-bags") / "data", env={"TERREX_API_TOKEN": TOKEN},
                 compute_workers=False, warm_up=False) as server:
        yield server


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bags")
    return {
        "wide200k": hb.wide_definition_bag(d / "wide200k.bag", 200_000),
        "wide50k": hb.wide_definition_bag(d / "wide50k.bag", 50_000),
        "wide2k": hb.wide_definition_bag(d / "wide2k.bag", 2_000),
        "bz2": hb.chunk_bomb_bag(d / "bz2.bag", "bz2", 1536),
        "bz2-declared": hb.chunk_bomb_bag(d / "bz2-declared.bag", "bz2", 256, declared=2**32 - 1),
        "lz4": hb.chunk_bomb_bag(d / "lz4.bag", "lz4", 1024),
        "lz4-declared": hb.chunk_bomb_bag(d / "lz4-declared.bag", "lz4", 16, declared=2**32 - 1),
        "honest-bz2": hb.gridmap_bag(d / "honest-bz2.bag", compression="bz2"),
        "honest-lz4": hb.gridmap_bag(d / "honest-lz4.bag", compression="lz4"),
    }


def upload(path: Path, name: str | None = None):
    files = {"file": (name or path.name, path.read_bytes(), "application/octet-stream")}
    return lambda client: client.post("/v1/maps", files=files, headers={"Authorization": f"Bearer {TOKEN}"})


def stored_maps(server: Server) -> list[dict]:
    with server.client(TOKEN) as client:
        return client.get("/v1/maps").json()["maps"]


@pytest.mark.parametrize("name, status, words", [
    ("wide200k", 422, ["wide200k.bag", "/grid_map (grid_map_msgs/msg/GridMap)", "characters, more than"]),
    ("wide50k", 422, ["wide50k.bag", "characters, more than"]),
    ("wide2k", 422, ["wide2k.bag", "fields, more than 1024"]),
    ("bz2", 422, ["bz2.bag", "bz2 chunk", "decompression bomb"]),
    ("bz2-declared", 413, ["bz2-declared.bag", "declares 4294967295 bytes", "input budget"]),
    ("lz4", 422, ["lz4.bag", "lz4 chunk", "decompression bomb"]),
    ("lz4-declared", 413, ["lz4-declared.bag", "declares 4294967295 bytes"]),
])
def test_a_hostile_bag_is_refused_fast_and_small(server, bags, name, status, words):
    before = stored_maps(server)
    assert_refused(measure(server, upload(bags[name])), status, *words)
    assert stored_maps(server) == before
    assert not [p for p in (server.data_dir / "tmp").iterdir()]


def test_ordinary_bad_bags_after_the_hostile_ones_are_answered_as_before(server, bags, tmp_path):
    for name in ("wide200k", "bz2", "lz4"):  # (issue 26: after the first, five bad bags got no answer)
        measure(server, upload(bags[name]))
    truncated = tmp_path / "truncated.bag"
    truncated.write_bytes(bags["honest-lz4"].read_bytes()[:3000])
    for _ in range(5):
        assert_refused(measure(server, upload(truncated)), 422, "truncated.bag", "not a readable ROS 1 bag")


@pytest.mark.parametrize("name", ["honest-bz2", "honest-lz4"])
def test_honest_compressed_bags_are_stored(server, bags, name):
    measured = measure(server, upload(bags[name]))
    assert measured.response.status_code in (200, 201), measured.response.text
    assert measured.response.json()["shape"] == [8, 8] and measured.response.json()["source"] == "bag"
    assert_in_time(measured)
    # an 8 x 8 map decodes to 256 bytes: the growth is the noise floor of any request (a few MB)
    assert measured.server_mb < 32 and measured.worker_mb < 32, measured.line()
