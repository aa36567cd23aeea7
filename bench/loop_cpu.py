"""The event loop's CPU per plan request, in process: what the app (middleware, routing, the
route, the answer's send) costs the loop thread, without the HTTP protocol or a client.

    python bench/loop_cpu.py --variant main:/work/main --variant branch:. --rounds 2

Each variant is ``NAME:REPO``: a child process of that checkout's ``.venv/bin/python`` (its
editable install: that checkout's app) builds the app over a copy of one data folder (the
bench/service.py model, map 3 and its costmap, set up once through a real service of this
checkout), runs its lifespan, waits for its warm-up to end and posts ``--plans`` plans by ``map_id`` + ``robot`` one at a time
as ASGI calls (no socket): the loop thread's CPU per call (``time.thread_time``; the loop is idle
while the work thread plans, so this is the app's own work on the loop), and the call's latency
minus the search (``stats.seconds``). ``--no-lifespan``: the app without its lifespan (its
warm-up waits for the worker processes, which a loaded machine can delay past the limit), the
garbage collector frozen as the warm-up would. Rounds alternate the variants' order. Prints ONE JSON
line: per variant, each round's medians and the medians of the rounds.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parent
WARM = 20  # plans before the measured ones (caches filled)
WARM_UP_LIMIT_S = 600.0


def plan_scope(body: bytes) -> dict:
    """The ASGI scope of ``POST /v1/plans`` with a JSON body of ``len(body)`` bytes."""
    return {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST", "scheme": "http",
            "path": "/v1/plans", "raw_path": b"/v1/plans", "query_string": b"", "root_path": "",
            "headers": [(b"host", b"bench"), (b"content-type", b"application/json"),
                        (b"content-length", str(len(body)).encode())],
            "client": ("127.0.0.1", 1), "server": ("127.0.0.1", 2), "state": {}}


async def call(app, body: bytes) -> list[dict]:
    """One ASGI call of the app with ``body``; the messages it sent."""
    delivered = False

    async def receive() -> dict:
        nonlocal delivered
        if not delivered:
            delivered = True
            return {"type": "http.request", "body": body, "more_body": False}
        await asyncio.Event().wait()  # (the client stays: no disconnect)
        return {"type": "http.disconnect"}

    sent: list[dict] = []

    async def send(message: dict) -> None:
        sent.append(message)

    await app(plan_scope(body), receive, send)
    return sent


async def child_run(data_dir: Path, map_id: str, pairs: list, plans: int, lifespan: bool) -> dict:
    """In the variant's process: the loop thread's CPU (µs) and the service's own time (ms) per
    plan; without ``lifespan``, on the app alone (see :func:`main`'s ``--no-lifespan``)."""
    from app.service.app import create_app
    from app.service.settings import Settings

    app = create_app(Settings.from_env(data_dir=data_dir, seed=False))
    if not lifespan:
        gc.freeze()  # (what the warm-up's last step does)
        return await planned(app, map_id, pairs, plans)
    async with app.router.lifespan_context(app):
        # the steady state a served plan meets: the warm-up (routes, planner, models, workers,
        # the garbage collector's freeze) has ended
        warming = app.state.context.warming
        if not await asyncio.to_thread(warming.done.wait, WARM_UP_LIMIT_S):
            raise SystemExit(f"the warm-up did not end within {WARM_UP_LIMIT_S} s")
        return await planned(app, map_id, pairs, plans)


async def planned(app, map_id: str, pairs: list, plans: int) -> dict:
    """:data:`WARM` plans, then ``plans`` measured ones, one at a time as ASGI calls."""
    cpu_us, own_ms = [], []
    for k, (start, goal) in enumerate(pairs[:WARM + plans]):
        body = json.dumps({"map_id": map_id, "robot": "scarab2", "start": start, "goal": goal}).encode()
        began, began_cpu = time.perf_counter(), time.thread_time()
        sent = await call(app, body)
        seconds, cpu = time.perf_counter() - began, time.thread_time() - began_cpu
        assert sent[0]["status"] == 200, sent
        if k >= WARM:
            cpu_us.append(cpu * 1e6)
            own_ms.append(1000 * (seconds - json.loads(sent[1]["body"])["stats"]["seconds"]))
    return {"loop_cpu_p50_us": round(statistics.median(cpu_us), 1),
            "service_own_p50_ms": round(statistics.median(own_ms), 3)}


def set_up(folder: Path) -> tuple[Path, dict]:
    """A data folder with bench/service.py's model, map 3 and its costmap (through a real
    service of this checkout); its ids."""
    sys.path.insert(0, str(BENCH))
    from live_server import Server
    from service_workload import train_model
    from service_ab import set_up as set_up_service

    data = folder / "data"
    server = Server(data).start()
    try:
        ids = set_up_service(server, train_model(folder / "model"))
    finally:
        server.stop()
    return data, ids


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--variant", action="append", help="NAME:REPO")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--plans", type=int, default=300)
    parser.add_argument("--no-lifespan", action="store_true",
                        help="the app without its lifespan (no warm-up, job runner or worker processes: on a "
                             "loaded machine the warm-up can outlast its limit); the garbage collector frozen "
                             "after the app is built, plans by map_id + robot on the stored costmap as before")
    parser.add_argument("--child", nargs=2, metavar=("DATA_DIR", "MAP_ID"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    sys.path.insert(0, str(BENCH))
    from service_workload import LOAD_PAIRS, queries

    pairs = queries(LOAD_PAIRS, seed=1)
    if args.child:
        print(json.dumps(asyncio.run(child_run(Path(args.child[0]), args.child[1], pairs, args.plans,
                                               not args.no_lifespan))))
        return 0
    print(json.dumps(variant_rounds(Path(__file__), args.variant, args.rounds,
                                    ["--plans", str(args.plans), *(["--no-lifespan"] if args.no_lifespan else [])])))
    return 0


def variant_rounds(script: Path, variant_texts: list[str], rounds: int, options: list[str]) -> dict:
    """``script --child DATA MAP_ID`` with ``options`` in each variant (``NAME:REPO``: that
    checkout's ``.venv/bin/python`` where it has one, in its folder) on a fresh copy of one
    data folder (:func:`set_up`), ``rounds`` times, the order reversed every other round: per
    variant, the JSON line each child printed and their medians."""
    variants = [(name, Path(repo or ".").resolve()) for name, _, repo in (text.partition(":") for text in variant_texts)]
    results: dict[str, list[dict]] = {name: [] for name, _ in variants}
    with tempfile.TemporaryDirectory() as temporary:
        data, ids = set_up(Path(temporary))
        for round_ in range(rounds):
            for name, repo in variants if round_ % 2 == 0 else reversed(variants):
                copy = Path(temporary) / f"data-{name}-{round_}"
                shutil.copytree(data, copy)
                python = repo / ".venv" / "bin" / "python"
                out = subprocess.run([str(python) if python.exists() else sys.executable, str(script.resolve()),
                                      *options, "--child", str(copy), ids["map"]], cwd=repo, capture_output=True,
                                     text=True)
                if out.returncode != 0:
                    raise SystemExit(f"variant {name}, round {round_}: exit {out.returncode}: {out.stderr[-2000:]}")
                results[name].append(json.loads(out.stdout.strip().splitlines()[-1]))
                shutil.rmtree(copy)
    return {name: {"rounds": runs, "median": {key: round(statistics.median(r[key] for r in runs), 3) for key in runs[0]}}
            for name, runs in results.items()}

if __name__ == "__main__":
    raise SystemExit(main())
