"""Where one plan's service time goes, part by part, in process, two or more checkouts in turn.

    python bench/service_parts.py --variant main:/work/main --variant branch:. --rounds 4

As bench/loop_cpu.py (its data folder, its ASGI calls, a child process of each variant's
``.venv/bin/python`` on its own copy of the data): ``--plans`` plans by ``map_id`` + ``robot``
one at a time after 20, each part of the work task timed by a wrapper around the function
that does it (``time.thread_time_ns`` and ``perf_counter_ns``; µs): the body's ``parse``, the
``query``, the store's ``lookups`` (``targets_of``), the arrays' ``load``, the search
(``plan_prepared``: the kernel and the planner's Python), the path in metres (``world_path``),
the answer's ``json`` and the whole ``work_task``; the loop thread's CPU per call; and,
right after each plan, ``planner.plan_world`` on the same pair (bench/service.py's
``planner_p50_ms`` baseline). Rounds alternate the variants' order. Prints ONE JSON line: per
variant, each round's medians (``*_cpu``, ``*_wall``), ``beyond_search_cpu`` (the work task less
the search, per plan) and ``over_baseline_wall`` (the call's wall time less the baseline's), and
the medians of the rounds. Run with ``TERREX_PLAN_THREADS=1`` (one thread per search, as the bench).
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import json
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

BENCH = Path(__file__).resolve().parent
WARM = 20
# (module, function, part): each wrapped where its caller looks it up
PARTS = (("app.service.routes.plans", "parse_json", "parse"), ("app.service.workflows.planning", "query_of", "query"),
         ("app.service.workflows.planning", "targets_of", "lookups"), ("app.service.workflows.planning", "load", "load"),
         ("planner.planning", "plan_prepared", "search"), ("planner.world", "world_path", "world_path"),
         ("app.service.plan_answers", "plan_json", "json"), ("app.service.routes.plans", "plan_or_prepare", "work_task"))


def timed(fn: Callable, part: str, spent: dict[str, int]) -> Callable:
    """``fn`` adding its CPU and wall ns to ``spent[part + "_cpu"]`` and ``[part + "_wall"]``."""
    def wrapper(*args, **kwargs):
        wall, cpu = time.perf_counter_ns(), time.thread_time_ns()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[part + "_cpu"] = spent.get(part + "_cpu", 0) + time.thread_time_ns() - cpu
            spent[part + "_wall"] = spent.get(part + "_wall", 0) + time.perf_counter_ns() - wall
    return wrapper


async def child_run(data_dir: Path, map_id: str, pairs: list, plans: int) -> dict:
    """In the variant's process: the medians (µs) of each part over ``plans`` plans."""
    import importlib

    from loop_cpu import call

    from app.service.app import create_app
    from app.service.settings import Settings
    from app.service.workflows.costmaps import costmap_grid
    from planner import plan_world

    spent: dict[str, int] = {}
    for module_name, name, part in PARTS:
        module = importlib.import_module(module_name)
        setattr(module, name, timed(getattr(module, name), part, spent))
    app = create_app(Settings.from_env(data_dir=data_dir, seed=False))
    gc.freeze()  # (what the service's warm-up ends with)
    rows = []
    baseline = None
    for k, (start, goal) in enumerate(pairs[:WARM + plans]):
        body = json.dumps({"map_id": map_id, "robot": "scarab2", "start": start, "goal": goal}).encode()
        spent.clear()
        wall, cpu = time.perf_counter_ns(), time.thread_time_ns()
        sent = await call(app, body)
        row = {**spent, "loop_cpu": time.thread_time_ns() - cpu, "call_wall": time.perf_counter_ns() - wall}
        answer = json.loads(sent[1]["body"])
        if baseline is None:
            record = app.state.context.store.get_costmap(answer["costmap_id"])
            baseline = (app.state.context.scorer.array(record), costmap_grid(app.state.context, record))
        wall, cpu = time.perf_counter_ns(), time.thread_time_ns()
        plan_world(*baseline, (start["x"], start["y"]), (goal["x"], goal["y"]))
        row.update(baseline_cpu=time.thread_time_ns() - cpu, baseline_wall=time.perf_counter_ns() - wall)
        row["beyond_search_cpu"] = row["work_task_cpu"] - row["search_cpu"]
        row["over_baseline_wall"] = row["call_wall"] - row["baseline_wall"]
        if k >= WARM:
            rows.append(row)
    return {key: round(statistics.median(row[key] for row in rows) / 1000, 1) for key in sorted(rows[0])}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--variant", action="append", help="NAME:REPO")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--plans", type=int, default=200)
    parser.add_argument("--child", nargs=2, metavar=("DATA_DIR", "MAP_ID"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    sys.path.insert(0, str(BENCH))
    from loop_cpu import variant_rounds
    from service_workload import LOAD_PAIRS, queries

    pairs = queries(LOAD_PAIRS, seed=1)
    if args.child:
        print(json.dumps(asyncio.run(child_run(Path(args.child[0]), args.child[1], pairs, args.plans))))
        return 0
    print(json.dumps(variant_rounds(Path(__file__), args.variant, args.rounds, ["--plans", str(args.plans)])))
    return 0

if __name__ == "__main__":
    raise SystemExit(main())
