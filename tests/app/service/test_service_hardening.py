"""Hostile and unlucky requests against a real ``terrex serve``: each gets a 4xx RFC 9457
problem (503 + Retry-After when the store is locked) in under a second, the server's memory
stays put, nothing refused is stored, nothing is left half-written; deleting a model version
takes its costmaps with it, and a robot's default model is not deleted by accident; a
costmap's PNG is drawn once. (Hostile *files*: test_service_hostile_files.py.)"""

from __future__ import annotations

import base64
import io
import json
import socket
import sqlite3

import httpx
import numpy as np
import pytest

from tests.testkit.readiness import wait_warm
from tests.testkit.service import Server, add_default_model, map_json, upload_model
from tests.testkit.service import refused, rss_mb

MAX_CELLS = 512 * 512  # a small cell budget: over-budget inputs are cheap to make
BUSY_TIMEOUT_S = 0.5



@pytest.fixture(scope="module")
def server(tmp_path_factory, model_dirs):
    server = Server(tmp_path_factory.mktemp("hardening") / "data",
                    env={"TERREX_MAX_CELLS": str(MAX_CELLS), "TERREX_DB_BUSY_TIMEOUT_S": str(BUSY_TIMEOUT_S)},
                    compute_workers=True).start()
    wait_warm(server)  # (the warm-up's imports and model loads grow the memory measured below)
    with server.client() as client:
        add_default_model(client, "spot", model_dirs["spot"])
    yield server
    server.stop()


def stored_files(server: Server, folder: str) -> set[str]:
    return {p.name for p in (server.data_dir / folder).rglob("*") if p.is_file()}


def base64_layer(values: np.ndarray, shape=None) -> dict:
    return {"dtype": "float32", "shape": list(shape or values.shape),
            "base64": base64.b64encode(values.astype("<f4").tobytes()).decode()}


def test_hostile_requests_get_a_4xx_fast_and_nothing_is_stored(server, client, model_dirs):
    flat = map_json(np.zeros((80, 80)))
    map_id = client.post("/v1/maps", json=flat).json()["id"]
    plan = {"map_id": map_id, "robot": "spot", "start": {"x": 2.0, "y": 2.0}, "goal": {"x": 4.0, "y": 4.0}}
    assert client.post("/v1/plans", json=plan).status_code == 200
    maps_before, files_before = len(client.get("/v1/maps").json()["maps"]), stored_files(server, "maps")
    rss_before = rss_mb(server)

    refused(client.post("/v1/plans", json={**plan, "start": {"x": 1e308, "y": 1.2}}), 422, "invalid-input")
    refused(client.post("/v1/plans", json={**plan, "goal": {"x": -1e308, "y": 1e308}}), 422, "invalid-input")
    # sizes over the cell budget, refused from what the body declares
    declared = {"resolution": 0.1, "layers": {"elevation": base64_layer(np.zeros(4), shape=(65536, 65536))}}
    assert "cell budget" in refused(client.post("/v1/maps", json=declared), 413, "over-budget")["detail"]
    # 500 rows of (the first row says) 600 cells: 300 000 > 512², refused before any row is read
    wide = {"resolution": 0.1, "layers": {"elevation": [[0.0] * 600] + [[0.0]] * 499}}
    assert "cell budget" in refused(client.post("/v1/maps", json=wide), 413, "over-budget")["detail"]
    refused(client.post("/v1/costmaps", json={"map": wide, "robot": "spot"}), 413, "over-budget")
    many = b'{"resolution": 0.1, "layers": {"elevation": [[' + b"0," * 200_000 + b"0]]}}"
    assert "JSON values" in refused(client.post("/v1/maps", content=many,
                                                headers={"content-type": "application/json"}), 413)["detail"]
    refused(client.post("/v1/plans", content=many, headers={"content-type": "application/json"}), 413)
    refused(client.post("/v1/plans", content=many, headers={"content-type": "text/plain"}), 415)
    # values and geometry a map must not hold
    for bad in ({**flat, "resolution": 1e308}, {**flat, "frame": "map\x00evil"},
                {**flat, "layers": {"elevation": [[0.0, 1e39], [0.0, 0.0]]}}):
        refused(client.post("/v1/maps", json=bad), 422)
        refused(client.post("/v1/costmaps", json={"map": bad, "robot": "spot"}), 422)
    infinite = b'{"resolution": 0.1, "layers": {"elevation": [[0.0, Infinity], [0.0, 0.0]]}}'
    refused(client.post("/v1/maps", content=infinite, headers={"content-type": "application/json"}), 422)
    refused(client.post("/v1/maps", json={"resolution": 0.1, "layers": {"elevation": "not rows"}}), 422)
    refused(client.post("/v1/maps", json={"resolution": 0.1, "layers": {"elevation": [[{"a": 1}]]}}), 422)
    deep = b"[" * 20_000 + b"]" * 20_000  # under the values bound, beyond the parser's depth
    refused(client.post("/v1/maps", content=deep, headers={"content-type": "application/json"}), 422)
    card = b"[" * 100_000 + b"]" * 100_000  # a card nested beyond any parser's depth
    weights = (model_dirs["spot"] / "model.safetensors").read_bytes()
    refused(client.post("/v1/models/evil/versions", files={"weights": ("w", weights), "card": ("c", card)}), 422)
    # headers and query values a client controls
    job = "0" * 32
    refused(client.get(f"/v1/jobs/{job}/events", headers={"Last-Event-ID": "\u00b2".encode("latin-1")}), 404, "not-found")
    refused(client.get(f"/v1/jobs/{job}/events?after={10**30}"), 422, "validation")
    refused(client.get("/v1/models/spot/versions/\u00b2"), 422, "validation")

    assert len(client.get("/v1/maps").json()["maps"]) == maps_before and stored_files(server, "maps") == files_before
    assert not stored_files(server, "tmp")
    assert rss_mb(server) - rss_before < 200


def test_a_locked_store_answers_503_and_leaves_no_file(server, client):
    terrain = map_json(np.random.default_rng(5).random((30, 30)))
    files_before = stored_files(server, "maps")
    holder = sqlite3.connect(server.data_dir / "terrex.db", isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")  # as another process holding the write lock
    try:
        busy = client.post("/v1/maps", json=terrain)
        problem = refused(busy, 503, "store-busy")
        assert int(busy.headers["retry-after"]) >= 1 and "busy" in problem["detail"]
        assert busy.elapsed.total_seconds() < BUSY_TIMEOUT_S + 0.5
        refused(client.put("/v1/models/spot/aliases/x", json={"version": 1}), 503, "store-busy")
        assert client.get("/v1/maps").status_code == 200  # reads go on (WAL)
        assert client.get("/v2/health/ready").status_code == 200
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    assert stored_files(server, "maps") == files_before and not stored_files(server, "tmp")  # no orphan
    assert client.post("/v1/maps", json=terrain).status_code == 201


def test_deleting_a_version_takes_its_costmaps_and_defaults_need_force(server, client, model_dirs):
    map_id = client.post("/v1/maps", json=map_json(np.random.default_rng(6).random((40, 40)))).json()["id"]
    assert upload_model(client, "spot", model_dirs["spot"]).json()["version"] == 2
    old = client.post("/v1/costmaps", json={"map_id": map_id, "model": "spot@1"}).json()
    new = client.post("/v1/costmaps", json={"map_id": map_id, "model": "spot@2"}).json()
    assert client.get(f"/v1/costmaps/{old['id']}?format=png").status_code == 200  # cached in memory too
    # spot@1 is robot spot's default (spot@default): not without force
    for path in ("/v1/models/spot/versions/1", "/v1/models/spot/aliases/default", "/v1/models/spot"):
        assert "robot(s) spot" in refused(client.delete(path), 409, "conflict")["detail"]
    assert client.delete("/v1/models/spot/versions/2").status_code == 204  # nobody's default
    assert client.delete("/v1/models/spot/versions/1?force=true").status_code == 204
    for costmap in (old, new):
        for suffix in ("", "?format=npy", "?format=png", "?format=json"):
            refused(client.get(f"/v1/costmaps/{costmap['id']}{suffix}"), 404, "not-found")
        refused(client.post("/v1/plans", json={"costmap_id": costmap["id"], "start": {"x": 0.5, "y": 0.5},
                                                "goal": {"x": 1.0, "y": 1.0}}), 404)
    assert not {c["id"] for c in client.get("/v1/costmaps").json()["costmaps"]} & {old["id"], new["id"]}
    assert not stored_files(server, "costmaps") & {f"{old['id']}.npy", f"{new['id']}.npy"}
    assert upload_model(client, "spot", model_dirs["spot"]).json()["version"] == 3  # for later tests
    assert client.put("/v1/models/spot/aliases/default", json={"version": 3}).status_code == 200


def renders(client: httpx.Client) -> float:
    line = next(line for line in client.get("/metrics").text.splitlines() if line.startswith("terrex_png_renders_total"))
    return float(line.split()[-1])


def test_a_costmap_png_is_drawn_once(client):
    map_id = client.post("/v1/maps", json=map_json(np.random.default_rng(7).random((120, 90)))).json()["id"]
    costmap = client.post("/v1/costmaps", json={"map_id": map_id, "robot": "spot"}).json()
    before = renders(client)
    first = client.get(f"/v1/costmaps/{costmap['id']}?format=png")
    second = client.get(f"/v1/costmaps/{costmap['id']}?format=png")
    assert first.status_code == second.status_code == 200 and first.content == second.content
    assert first.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert renders(client) == before + 1
    assert second.elapsed < first.elapsed
    npy = np.load(io.BytesIO(client.get(f"/v1/costmaps/{costmap['id']}?format=npy").content))
    rows = client.get(f"/v1/costmaps/{costmap['id']}?format=json").json()
    assert rows["id"] == costmap["id"] and np.array_equal(np.array(rows["data"], dtype=float), npy, equal_nan=True)
    assert json.loads(client.get(f"/v1/costmaps/{costmap['id']}?format=occupancy_grid").text)["info"]["width"] == 90


def test_a_request_that_is_not_http_gets_a_problem(server):
    for raw in (b"GARBAGE\r\n\r\n", b"POST /v1/maps HTTP/1.1\r\nHost: x\r\nContent-Length: abc\r\n\r\n"):
        with socket.create_connection(("127.0.0.1", server.port)) as sock:
            sock.sendall(raw)
            sock.settimeout(5)
            answer = sock.recv(65536)
        head, _, body = answer.partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 400") and b"application/problem+json" in head, answer[:300]
        assert json.loads(body)["status"] == 400
