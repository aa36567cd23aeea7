"""A service that stays up against a real ``terrex serve`` with small limits: slow clients
(slow-loris headers, trickled bodies) are cut off while a slow but moving upload completes;
a client that leaves mid-body is no error; event streams and queued jobs are capped (429 +
Retry-After); OMPL plans beyond the pool get 503 + Retry-After at once, and liveness stays
fast while 45 of them are in flight. Each refusal is an RFC 9457 body in under a second and
the server's memory stays put."""

from __future__ import annotations

import json
import select
import socket
import time

import httpx
import numpy as np
import pytest

from tests.testkit.readiness import wait_warm
from tests.testkit.service import Server, map_json, probe_liveness, raw_post, read_answer, upload_model, upload_runs
from tests.testkit.service import refused, rss_mb, wait_for_job_to
from tests.testkit.timing import loaded_limit
from tests.testkit.waiting import wait_until

TIMEOUT_S = 1.0   # header deadline and body window of the server under test
MIN_BYTES = 1024  # per body window
LIMITS = {"TERREX_HEADER_TIMEOUT_S": str(TIMEOUT_S), "TERREX_BODY_TIMEOUT_S": str(TIMEOUT_S),
          "TERREX_BODY_MIN_BYTES": str(MIN_BYTES), "TERREX_MAX_SSE_STREAMS": "3", "TERREX_MAX_QUEUED_JOBS": "2",
          "TERREX_MAX_JOB_DATASETS": "4", "TERREX_OMPL_PROCESSES": "2", "TERREX_OMPL_QUEUE": "4"}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """A server of the module's limits, warmed up (its compute workers' start ended: the
    liveness measured below is not the warm-up's)."""
    server = Server(tmp_path_factory.mktemp("availability") / "data", env=LIMITS, compute_workers=True).start()
    wait_warm(server)
    yield server
    server.stop()


def live_ms(server: Server) -> float:
    began = time.perf_counter()
    assert httpx.get(server.url("/v2/health/live"), timeout=loaded_limit(5)).status_code == 200
    return (time.perf_counter() - began) * 1000


def open_socket(server: Server, head: bytes) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", server.port))
    sock.sendall(head)
    sock.setblocking(False)
    return sock


def test_slow_clients_are_cut_off(server):
    rss_before = rss_mb(server)
    loris = [open_socket(server, b"POST /v1/maps HTTP/1.1\r\nHost: x\r\nX-A: ") for _ in range(300)]
    trickle = [open_socket(server, b"POST /v1/maps HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                                   b"Content-Length: 100000\r\n\r\n{") for _ in range(300)]
    idle = [socket.create_connection(("127.0.0.1", server.port)) for _ in range(20)]  # never send a byte
    opened = time.monotonic()
    closed: dict[socket.socket, float] = {}
    answers: dict[socket.socket, bytes] = {}
    live = []
    guard_s = loaded_limit(10 * TIMEOUT_S)  # a hang guard longer than the bound below at any load: both scaled
    while len(closed) < len(loris) + len(trickle) + len(idle) and time.monotonic() - opened < guard_s:
        for sock in loris + trickle:  # one byte per socket, every 0.2 s (5 bytes/s: "moving")
            if sock not in closed:
                try:
                    sock.send(b"a")
                except (BlockingIOError, BrokenPipeError, ConnectionResetError):
                    pass
        readable, _, _ = select.select([s for s in loris + trickle + idle if s not in closed], [], [], 0.2)
        for sock in readable:
            try:
                data = sock.recv(4096)
            except (BlockingIOError, ConnectionResetError):
                data = b""
            if data:
                answers[sock] = answers.get(sock, b"") + data
            else:
                closed[sock] = time.monotonic() - opened
        live.append(live_ms(server))
    for sock in loris + trickle + idle:
        sock.close()
    assert len(closed) == len(loris) + len(trickle) + len(idle), f"{len(closed)} closed"
    # (loaded CI: generous against a 1 s deadline; scaled by the load per core where other
    # processes keep the cores busy: the server gets its share of them)
    assert max(closed.values()) < loaded_limit(4 * TIMEOUT_S + 2)
    for sock in loris + trickle:  # a begun request gets its answer before the close
        assert answers[sock].startswith(b"HTTP/1.1 408"), answers.get(sock, b"")[:200]
        assert b"application/problem+json" in answers[sock] and b"urn:terrex:problem:timeout" in answers[sock]
    # The first probe queues behind the accept of 620 connections opened at once (0.4 s on an
    # idle 2-core machine, 2.1 s seen on loaded CI): it is bounded by its own timeout (5 s, scaled). The
    # claim is about the time the slow clients are held: every later probe.
    assert len(live) >= 2 and max(live[1:]) < loaded_limit(1000) and rss_mb(server) - rss_before < 200
    with server.client() as client:  # its timeout scaled by the load (httpx's own is 5 s)
        metrics = client.get("/metrics").text
    assert 'route="/v1/maps",status="408"' in metrics and 'status="500"' not in metrics


def test_a_slow_but_moving_upload_completes(server, tmp_path):
    from costmodel import TerrainMap, write_map

    terrain = TerrainMap({"elevation": np.random.default_rng(3).random((64, 64), dtype=np.float32)}, 0.075)
    body = write_map(tmp_path / "slow.h5", terrain).read_bytes()
    chunk, pause = 2 * MIN_BYTES, 0.5 * TIMEOUT_S  # 4 KB/s against a floor of 1 KB/s
    sock = socket.create_connection(("127.0.0.1", server.port))
    began = time.monotonic()
    try:
        sock.sendall(b"POST /v1/maps HTTP/1.1\r\nHost: x\r\nContent-Type: application/x-hdf5\r\n"
                     + f"Content-Length: {len(body)}\r\n\r\n".encode())
        for start in range(0, len(body), chunk):
            time.sleep(pause)
            sock.sendall(body[start:start + chunk])
        sock.settimeout(loaded_limit(30))
        answer = sock.recv(65536)
    finally:
        sock.close()
    assert time.monotonic() - began > 4 * TIMEOUT_S  # the upload outlasted several windows
    assert answer.startswith(b"HTTP/1.1 201"), answer[:300]


def posts_counted(metrics: str) -> float:
    """How many POST requests the server's metrics count as ended (any status)."""
    return sum(float(line.rsplit(" ", 1)[1]) for line in metrics.splitlines()
               if line.startswith('terrex_http_requests_total{method="POST"'))


def test_a_client_leaving_mid_body_is_not_an_error(server, model_dirs):
    card = (model_dirs["spot"] / "card.json").read_bytes()
    parts = (b"--b\r\nContent-Disposition: form-data; name=\"card\"; filename=\"c\"\r\n\r\n" + card
             + b"\r\n--b\r\nContent-Disposition: form-data; name=\"weights\"; filename=\"w\"\r\n\r\n" + b"\0" * 50_000)
    uploads = [("/v1/maps", b"application/json", b'{"resolution": 0.1, "layers": {"elevation": [[' + b"0, " * 20_000),
               ("/v1/maps", b"application/x-hdf5", b"\x89HDF\r\n\x1a\n" + b"\0" * 50_000),
               ("/v1/models/spot/versions", b"multipart/form-data; boundary=b", parts),
               ("/v1/datasets", b"application/x-hdf5", b"\x89HDF\r\n\x1a\n" + b"\0" * 50_000),
               ("/v1/plans", b"application/json", b'{"start": {"x": 1, "y": 1}, "goal": ')]
    with server.client() as client:
        before = posts_counted(client.get("/metrics").text)
    for path, kind, partial in uploads:
        for _ in range(3):
            sock = socket.create_connection(("127.0.0.1", server.port))
            sock.sendall(b"POST " + path.encode() + b" HTTP/1.1\r\nHost: x\r\nContent-Type: " + kind
                         + b"\r\nContent-Length: 10000000\r\n\r\n" + partial)
            time.sleep(0.05)
            sock.close()
    # every one of the 15 requests is counted once the server has seen its client go
    # polled over one client: a client of its own per poll cost ~47 ms of CPU (its TLS context)
    with server.client() as client:
        def all_counted() -> str | None:
            text = client.get("/metrics").text
            return text if posts_counted(text) >= before + 15 else None
        metrics = wait_until(all_counted, loaded_limit(30), "the server to count every request whose client left")
    assert 'status="500"' not in metrics
    assert 'route="/v1/models/{name}/versions",status="499"' in metrics
    log = server.log.read_text()
    assert "Traceback" not in log and "Exception in ASGI" not in log and "ERROR" not in log, log[-3000:]


def test_event_streams_and_queued_jobs_are_capped(server, sim_run_files):
    with server.client() as client:
        datasets = upload_runs(client, sim_run_files["spot"][:1])
        job = {"kind": "train", "robot": "spot", "datasets": datasets, "epochs": 500}
        refused(client.post("/v1/jobs", json={**job, "datasets": datasets + ["0" * 64, "1" * 64, "2" * 64, "3" * 64]}),
                422, "invalid-input")
        running = client.post("/v1/jobs", json=job).headers["location"]
        wait_for_job_to(client, running, lambda job: job["state"] == "running", "running")
        queued = [client.post("/v1/jobs", json=job) for _ in range(2)]
        assert [answer.status_code for answer in queued] == [202, 202]
        full = client.post("/v1/jobs", json=job)
        assert "queued" in refused(full, 429, "too-many")["detail"] and int(full.headers["retry-after"]) > 0
        stream_of = queued[0].headers["location"] + "/events"
        streams = [client.stream("GET", stream_of, headers={"Last-Event-ID": "\u00b2".encode("latin-1")})
                   for _ in range(3)]
        opened = [stream.__enter__() for stream in streams]
        try:
            assert all(response.status_code == 200 for response in opened)
            too_many = client.get(stream_of)
            refused(too_many, 429, "too-many")
            assert int(too_many.headers["retry-after"]) > 0
        finally:
            for stream in streams:
                stream.__exit__(None, None, None)
        for location in [answer.headers["location"] for answer in queued] + [running]:
            client.post(f"{location}/cancel")
        # the closed streams gave their places back (the server notices a closed stream on its next write)
        wait_until(lambda: client.get(stream_of).status_code == 200, loaded_limit(30), "a place for a new event stream")


@pytest.fixture(scope="module")
def costmap_id(server, model_dirs):
    with server.client() as client:
        assert upload_model(client, "spot", model_dirs["spot"]).status_code == 201
        map_id = client.post("/v1/maps", json=map_json(np.random.default_rng(4).random((160, 160)))).json()["id"]
        return client.post("/v1/costmaps", json={"map_id": map_id, "model": "spot@1"}).json()["id"]


def test_liveness_stays_fast_while_45_ompl_plans_are_in_flight(server, costmap_id):
    import multiprocessing

    plan = {"costmap_id": costmap_id, "start": {"x": 2.0, "y": 2.0}, "goal": {"x": 9.0, "y": 9.0},
            "method": "ompl:rrtstar", "time_limit": 2.0}
    for sock in [raw_post(server, "/v1/plans", {**plan, "time_limit": 0.2}) for _ in range(2)]:
        assert read_answer(sock, 60)[0] == 200  # the pool's 2 worker processes are up, as in a running service
        sock.close()
    rss_before = rss_mb(server)
    context = multiprocessing.get_context("spawn")
    out = context.Queue()
    prober = context.Process(target=probe_liveness, args=(server.port, 2.0, out))
    prober.start()
    idle = out.get(timeout=60)  # the same probe with nothing else to do: what this machine gives now
    prober.join()
    started = context.Event()
    prober = context.Process(target=probe_liveness, args=(server.port, 8.0, out, started))
    prober.start()
    assert started.wait(60), "the prober's first probe"  # it probes while the plans are in flight
    sockets = [raw_post(server, "/v1/plans", plan) for _ in range(45)]
    answers = [read_answer(sock, 60) for sock in sockets]
    for sock in sockets:
        sock.close()
    live = out.get(timeout=60)
    prober.join()
    codes = [status for status, _, _, _ in answers]
    # 2 processes + 4 waiting are admitted; a plan that ends while the 45 are still arriving (it
    # stops at the grid optimum, or the loaded machine is slow to read the 45) frees its place
    # for one more, so "at least 6" and most of the rest refused at once.
    assert len(codes) == 45 and set(codes) == {200, 503} and 6 <= codes.count(200) <= 12, codes
    for status, headers, body, seconds in answers:
        if status == 503:
            problem = json.loads(body)
            assert headers["content-type"].startswith("application/problem+json") and seconds < 1.0
            assert problem["type"] == "urn:terrex:problem:overloaded" and int(headers["retry-after"]) > 0
        else:
            assert json.loads(body)["stats"]["method"] == "ompl:rrtstar"
    # The target is a p99 under 50 ms (bench/service.py measures it); on a machine that other
    # jobs slow down, the probe's own idle p99 is allowed on top, twice.
    allowed = 50 + 2 * float(np.percentile(idle, 99))
    assert len(live) > 100 and float(np.percentile(live, 99)) < allowed, (allowed, sorted(live)[-10:])
    assert rss_mb(server) - rss_before < 200
