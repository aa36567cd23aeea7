"""``terrex serve``: the HTTP service (uvicorn) over a data folder."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "serve", help="run the HTTP service",
        description="Run the Terrex HTTP service. On a first start it trains demo models for scarab2 and "
                    "spot in the background (readiness at /v2/health/ready turns true when done). "
                    "Set TERREX_API_TOKEN to require 'Authorization: Bearer <token>' (or the session cookie "
                    "POST /v1/session gives for it) on every /v1 request. Limits, pools and timeouts: "
                    "TERREX_* variables, docs/api.md 'Configuration'.")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    parser.add_argument("--data-dir", type=Path, default=Path(".terrex"),
                        help="store folder: SQLite database and files (default ./.terrex)")
    parser.add_argument("--no-seed", action="store_true", help="do not train the demo models on a first start")
    parser.add_argument("--max-cells", type=int, default=None,
                        help="cell budget: the most map cells (rows x columns) any input may declare "
                             "(default: TERREX_MAX_CELLS or 4096 x 4096); outputs may hold 4x as many values")
    parser.add_argument("--log-level", default="info", choices=("critical", "error", "warning", "info", "debug"))
    parser.add_argument("--jobs", metavar="local|ray[:ADDRESS]",
                        help="where training and transfer jobs run: local worker processes (default), or Ray "
                             "tasks on a local instance (ray) or a cluster (ray:auto, ray:HOST:PORT, "
                             "ray:ray://HOST:PORT); default TERREX_JOBS or local (docs/scale-out.md)")
    parser.set_defaults(func=serve)


def example_request(base: str) -> str:
    """One request a new user can paste: a plan for spot across a flat 64 x 64 map (4.8 m)."""
    body = ('import json; print(json.dumps({"map": {"resolution": 0.075, "layers": {"elevation": [[0.0] * 64] * 64}}, '
            '"robot": "spot", "start": {"x": 0.6, "y": 0.6}, "goal": {"x": 4.2, "y": 3.0}}))')
    return f"curl -s -X POST {base}/v1/plans -H 'Content-Type: application/json' -d \"$(python3 -c '{body}')\""


def serve(args: argparse.Namespace) -> int:
    import logging
    import uvicorn

    from app.service import Settings, create_app
    from app.service.protocol import protocol_with_deadlines
    from app.service.routes.health import LIVE, LIVE_PATH

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    settings = Settings.from_env(data_dir=args.data_dir, seed=not args.no_seed, max_cells=args.max_cells,
                                 **({"jobs": args.jobs} if args.jobs else {}))
    ray_session = None
    if settings.jobs != "local":  # join (or start) Ray now: a bad address is one error line, not a failed start
        from app.ray_jobs import parse_jobs
        from costmodel.learn.ray_support import connect

        ray_session = connect(parse_jobs(settings.jobs))
        print(f"Training and transfer jobs run on Ray ({ray_session.address}, {ray_session.cpus} CPUs)", flush=True)
    app = create_app(settings)
    # A wildcard address is not one to connect to: show the loopback one.
    host = {"0.0.0.0": "127.0.0.1", "::": "[::1]"}.get(args.host, f"[{args.host}]" if ":" in args.host else args.host)
    base = f"http://{host}:{args.port}"
    print(f"Terrex serving on {base} (API docs: {base}/docs, data: {args.data_dir})", flush=True)
    if settings.seed:
        print(f"Demo models train in the background; ready when {base}/v2/health/ready says so.", flush=True)
    print(f"Try: {example_request(base)}", flush=True)
    live = (LIVE_PATH, LIVE, app.state.context.metrics.recorder("GET", LIVE_PATH, 200))
    protocol = protocol_with_deadlines(settings.header_timeout_s, settings.body_timeout_s, settings.body_min_bytes,
                                       live=live if settings.live_on_wire else None)
    try:
        uvicorn.run(app, host=args.host, port=args.port, log_level=args.log_level, timeout_graceful_shutdown=10,
                    http=protocol, ws="none", loop=settings.event_loop)  # no WebSocket routes: an Upgrade is a plain request
    finally:
        if ray_session is not None:
            ray_session.close()
    return 0
