"""Hostile files (issue 11 §1-§3) uploaded to a real ``terrex serve``: each is a 4xx problem
details answer in under a second, the server's peak RSS grows by less than 200 MB, nothing is
stored, and no byte of the secret that the leak points at ever comes back."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from tests.testkit.readiness import wait_warm
from tests.testkit.service import Server
from tests.testkit.timing import loaded_limit

from tests.testkit import hostile_files as hf
from costmodel import write_run
from tests.testkit.files import make_run

MAX_SECONDS = 1.0
MAX_GROWTH_MB = 200.0


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """A server whose warm-up has ended: the warm-up's own imports and model loads grow the
    server's memory, which the tests below measure per request. Nothing here plans: the
    planner's kernels are left to first use (``TERREX_WARM_UP=0``)."""
    server = Server(tmp_path_factory.mktemp("hostile-files") / "data", warm_up=False).start()
    wait_warm(server)
    yield server
    server.stop()


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("uploads")
    secret = hf.secret_file(d / "secret.txt")
    return {
        "secret": secret,
        "leak": hf.leak_h5(d / "leak.h5", secret),
        "link": hf.external_link_h5(d / "link.h5", hf.secret_h5(d / "target.h5")),
        "virtual": hf.virtual_h5(d / "virtual.h5", hf.secret_h5(d / "source.h5")),
        "fill": hf.fill_value_h5(d / "fill.h5", 20000),
        "bomb": hf.gzip_bomb_h5(d / "bomb.h5", 1024),
        "png": hf.grey_png(d / "big.png", 13000, 13000),
        "pcd": hf.two_point_pcd(d / "two.pcd"),
        "npy": hf.npy_header_only(d / "huge.npy", (10**11, 3)),
        "run": hf.external_run_h5(d / "leak-run.h5", write_run(d / "run.h5", make_run()), secret),
    }


def _memory_kib(pid: int, field: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"no {field} for process {pid}")


def measured(server: Server, send) -> tuple:
    """(response, seconds, peak RSS growth of the server in MB) of ``send(client)``."""
    pid = server.process.pid
    try:
        Path(f"/proc/{pid}/clear_refs").write_text("5")  # reset the server's peak to its current RSS
    except OSError:
        pass  # then the growth is measured from the RSS before to the all-time peak: an upper bound
    before = _memory_kib(pid, "VmRSS")
    with server.client() as client:
        started = time.perf_counter()
        response = send(client)
        seconds = time.perf_counter() - started
    return response, seconds, (_memory_kib(pid, "VmHWM") - before) / 1024


def assert_clean_refusal(response, seconds: float, growth_mb: float, *words: str) -> dict:
    assert 400 <= response.status_code < 500, (response.status_code, response.text[:500])
    assert response.headers["content-type"].startswith("application/problem+json"), response.headers
    problem = response.json()
    assert problem["status"] == response.status_code and all(w in problem["detail"] for w in words), problem
    assert seconds < loaded_limit(MAX_SECONDS) and growth_mb < MAX_GROWTH_MB, (seconds, growth_mb, problem)
    assert hf.SECRET not in response.content and hf.SECRET.decode() not in str(response.headers)
    print(f"\n{response.status_code} in {seconds * 1000:.0f} ms, server peak RSS +{growth_mb:.1f} MB: {problem['detail'][:100]}")
    return problem


def test_the_leak_is_refused_and_reads_back_nothing(server, files):
    body = files["leak"].read_bytes()
    response, seconds, growth = measured(server, lambda c: c.post(
        "/v1/maps", content=body, headers={"Content-Type": "application/x-hdf5"}))
    assert_clean_refusal(response, seconds, growth, "/map/elevation uses external storage", "self-contained")
    upload = {"file": ("leak.h5", body, "application/x-hdf5")}
    response, seconds, growth = measured(server, lambda c: c.post("/v1/maps", files=upload))
    assert_clean_refusal(response, seconds, growth, "leak.h5: /map/elevation uses external storage")
    with server.client() as client:
        listing = client.get("/v1/maps")
        assert listing.status_code == 200 and hf.SECRET not in listing.content
        assert listing.json()["maps"] == [], listing.json()  # nothing of it was stored


@pytest.mark.parametrize("name, words", [
    ("link", "/map/elevation is an external link"),
    ("virtual", "/map/elevation is a virtual dataset"),
    ("fill", "20000 x 20000 cells exceed the cell budget"),
    ("bomb", "decompression bomb"),
])
def test_hostile_map_files_are_refused(server, files, name, words):
    body = files[name].read_bytes()
    response, seconds, growth = measured(server, lambda c: c.post(
        "/v1/maps", content=body, headers={"Content-Type": "application/x-hdf5"}))
    assert_clean_refusal(response, seconds, growth, words)


@pytest.mark.parametrize("name, fields, words", [
    ("png", {"resolution": "0.1"}, "PNG of 13000 x 13000 pixels"),
    ("pcd", {"resolution": "0.0001001"}, "exceed the cell budget"),
    ("npy", {}, "exceed the input budget"),
])
def test_hostile_imports_are_refused(server, files, name, fields, words):
    upload = {"file": (files[name].name, files[name].read_bytes(), "application/octet-stream")}
    response, seconds, growth = measured(server, lambda c: c.post("/v1/maps", files=upload, data=fields))
    assert_clean_refusal(response, seconds, growth, words)


def test_a_run_file_with_external_storage_is_refused(server, files):
    upload = [("file", ("leak-run.h5", files["run"].read_bytes(), "application/x-hdf5"))]
    response, seconds, growth = measured(server, lambda c: c.post("/v1/datasets", files=upload))
    assert_clean_refusal(response, seconds, growth, "/trajectory/x uses external storage")
    with server.client() as client:
        assert hf.SECRET not in client.get("/v1/datasets").content


def test_a_card_of_absurd_widths_is_refused(server, model_dirs):
    card = json.loads((model_dirs["spot"] / "card.json").read_text())
    card["channels"] = [f"c{k}" for k in range(8000)]
    card["architecture"]["layers"].update(conv1=4096, conv2=4096, dense=4096)
    weights = ("model.safetensors", (model_dirs["spot"] / "model.safetensors").read_bytes(), "application/octet-stream")
    with server.client() as client:  # the first model upload imports torch in the server: not measured
        warm_up = client.post("/v1/models/wide/versions", files={"weights": weights, "card": ("card.json", b"{}")})
        assert warm_up.status_code == 422, warm_up.text
    upload = {"weights": weights, "card": ("card.json", json.dumps(card).encode(), "application/json")}
    response, seconds, growth = measured(server, lambda c: c.post("/v1/models/wide/versions", files=upload))
    assert_clean_refusal(response, seconds, growth, "conv1 must be an integer in 1..1024")
