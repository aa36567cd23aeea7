"""Planner speed and memory against the usual Python choices, measured side by side in one run.

    python bench/plan.py --json [--repeat 5] [--skip-4096] [--skip-ompl] [--figures DIR]

Prints ONE JSON line. Each timing is the median of ``--repeat`` runs of the whole call
(input checks and path included), ours and the baseline interleaved so machine load hits
both alike, and each call starting from caches overwritten with 64 MB (:func:`evict_caches`:
otherwise a call after a baseline that allocates much starts colder than one after ours); the
1024² cases also in CPU time (``cpu_seconds``, ``cpu_speedup_*``). Cases (corner to corner, 8-connected):

- ``random_1024``: 1024² costs uniform in [1, 10).
  vs ``skimage.graph.route_through_array`` (default ``geometric=True`` = MCP_Geometric)
  with our ``objective="cost_distance"``; vs pyastar2d (``allow_diagonal=True``), whose
  objective is the sum of the costs of the cells entered, a diagonal step costing its cell
  like an axial one — our ``cell_sum`` minus the start cell — with our ``cell_sum`` on the
  same float32 costs. ``variants``: our searches one by one on the same calls
  (``unidirectional_astar``, ``bidirectional_dijkstra``; ``astar`` is bidirectional A*), and
  ``astar`` / ``dijkstra`` through the same call with the open lists chosen from the costs
  (``*_auto_*``: Dinitz buckets where they suit, :meth:`planner.problem.GridProblem.queue`) and
  with heaps only (``*_heap_*``), interleaved: ``buckets_over_heap`` their time ratios.
- ``open_1024``: cost 1 with discs of cost 50 covering 1 % of the map, vs the same two.
- ``*_prepared``: our ``cell_sum`` plan on a grid prepared once (``planner.planning.prepared``
  then ``plan_prepared``: no per-call check of the costs) beside the same calls — not the
  like-for-like figure (pyastar2d checks and copies its map on every call), reported beside it.
- ``oriented_1024``: an oriented costmap [16, 1024, 1024] (float32, every bin uniform in
  [1, 10)) against an unoriented [1024, 1024] one of the same kind, both objectives, A*;
  ``oriented_over_unoriented_1024`` is the cost_distance ratio.
- ``fields``: cost-to-go fields (``planner.plan_to_goal``). ``cached_goal_ms``: a plan from
  a random start to a goal whose field is cached (after one plan from the far corner),
  median over ``--repeat`` × 4 starts, beside ``planner.plan`` for the same pairs;
  ``starts_100_over_one_plan``: 100 random starts to one goal in one call (no cache) over one
  ``planner.plan`` from the far corner, on the random and the open map.
- ``kept_grid_p99_ms`` / ``kept_grid_landmarks_p99_ms``: a kept 1024² random grid planned for
  40 random pairs without and with its landmarks (bench/plan_kept.py's ``random_1024``). No
  other figure here uses landmarks: each times one plan per call, as the baselines do.
- ``two_threads_over_one``: bidirectional A* with its two sides on two threads
  (:mod:`planner.two_threads`, forced) over the same search on one, interleaved, wall and CPU
  time (the process's, both threads), on the random map, both objectives.
- ``4096``: a 4096² float32 random costmap planned in a fresh process (twice, the faster
  reported, both listed), before the OMPL plans: wall and CPU seconds of the plan (the
  process's CPU: both threads of a two-thread plan), its minor page faults, the peak resident
  memory (whole process: Python, numba, the costmap) and the planner's part of it;
  ``plan_4096_one_thread`` the same search on one thread and ``plan_4096_heap`` on heaps only
  (one thread), their runs alternating with those.
- ``ompl``: a 512² smooth costmap, (10, 10) → (500, 500): per-plan seconds, cost against the
  grid optimum and motions measured per second, now (stop at the grid optimum, RRT* in
  length units) and as before (the planner runs its whole default 1 s, Python heuristic).
- ``ompl_oriented``: the same plans on ``[16, 512, 512]``, the smooth map × (1 + ½ cos(θ_k − 45°))
  (dearer uphill along +row+col, cheaper downhill: opposite headings differ), beside the
  unoriented map, interleaved; each against its own grid optimum.
- Compile cost: first call in a fresh process with an empty numba cache (compile) and with
  the cache this checkout already has (load).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import planner  # noqa: E402 - after the sys.path line above
from bench.plan_kept import random_case as kept_grid_case  # noqa: E402 - after the sys.path line above
from bench.plan_ompl import ompl_case, ompl_oriented_case  # noqa: E402 - after the sys.path line above
from planner.synthetic import open_costmap, random_costmap, smooth_costmap  # noqa: E402 - after the sys.path line above


# Bytes written before each timed call of side_by_side (twice the 32 MB L3 cache): every call
# starts from the same cold caches, whichever call ran before it (a plan on the open 1024² map
# measured 1.05 ms warm, 1.18 ms after pyastar2d and 1.39 ms after route_through_array, whose
# allocations evict its state: the call order decided the ratio).
EVICT_BYTES = 64 * 2**20
_evict_buffer = np.zeros(EVICT_BYTES // 8)


def evict_caches() -> None:
    """Overwrite :data:`EVICT_BYTES` of memory: what a timed call finds cached is the same for all."""
    _evict_buffer[:] += 1.0


def side_by_side(fns: dict, repeat: int, cpu: dict | None = None) -> tuple[dict, dict]:
    """Median seconds of each callable, interleaved round by round, each from cold caches
    (:func:`evict_caches`, untimed); plus each last result. With ``cpu`` (a dict): also the
    median CPU seconds of this process (``time.process_time``, which other processes' load
    inflates less than wall time; all its threads: both sides of a plan on two threads), put
    into it."""
    times: dict = {name: [] for name in fns}
    cpu_times: dict = {name: [] for name in fns}
    results = {}
    for _ in range(repeat):
        for name, fn in fns.items():
            evict_caches()
            began, cpu_began = time.perf_counter(), time.process_time()
            results[name] = fn()
            times[name].append(time.perf_counter() - began)
            cpu_times[name].append(time.process_time() - cpu_began)
    if cpu is not None:
        cpu.update({name: statistics.median(t) for name, t in cpu_times.items()})
    return {name: statistics.median(t) for name, t in times.items()}, results


def mode_plan(costmap: np.ndarray, goal: tuple[int, int], objective: str, mode: str, buckets: bool = True,
              threads: bool | None = None):
    """One of our searches (planner.methods.grid_search modes) on the same call as planner.plan;
    ``buckets`` False: on heaps only; ``threads``: grid_search's (None: where they pay)."""
    from planner.grid import prepare
    from planner.methods.grid_search import grid_search
    from planner.objectives import get_objective

    return lambda: grid_search(prepare(costmap), (0, 0), goal, get_objective(objective), 8, True, mode,
                               buckets=buckets, threads=threads)


def compare(costmap: np.ndarray, repeat: int) -> dict:
    from skimage.graph import route_through_array
    import pyastar2d
    from planner.planning import plan_prepared, prepared

    goal = (costmap.shape[0] - 1, costmap.shape[1] - 1)
    as32 = costmap.astype(np.float32)
    # a grid prepared once (costs checked), as a caller planning many times on one costmap keeps
    # it: not the work pyastar2d does (its minimum and a copy of the map every call), so timed
    # beside the like-for-like call, never instead of it
    grid32 = prepared(as32, landmarks=False)  # the search alone: no landmarks (bench/plan_kept.py times those)
    cell_sum_options = planner.PlanOptions(objective="cell_sum")
    fns = {
        "ours_cost_distance": lambda: planner.plan(costmap, (0, 0), goal, objective="cost_distance"),
        "ours_cost_distance_dijkstra": lambda: planner.plan(costmap, (0, 0), goal,
                                                            objective="cost_distance", method="dijkstra"),
        "rta": lambda: route_through_array(costmap, (0, 0), goal, fully_connected=True, geometric=True),
        "ours_cell_sum_f32": lambda: planner.plan(as32, (0, 0), goal, objective="cell_sum"),
        "pyastar2d": lambda: pyastar2d.astar_path(as32, (0, 0), goal, allow_diagonal=True),
        "ours_cell_sum_f32_prepared": lambda: plan_prepared(grid32, (0, 0), goal, cell_sum_options),
        "unidirectional_astar_cell_sum_f32": mode_plan(as32, goal, "cell_sum", "unidirectional_astar"),
        "bidirectional_dijkstra_cell_sum_f32": mode_plan(as32, goal, "cell_sum", "bidirectional_dijkstra"),
    }
    queues = {f"{mode}_{queue}_{objective}": mode_plan(as32 if objective == "cell_sum" else costmap, goal,
                                                       objective, mode, queue == "auto")
              for mode in ("astar", "dijkstra") for objective in ("cell_sum", "cost_distance")
              for queue in ("auto", "heap")}
    # bidirectional A* with its sides on two threads and on one (planner.two_threads), both forced
    threads = {f"astar_{count}_{objective}": mode_plan(as32 if objective == "cell_sum" else costmap, goal,
                                                       objective, "astar", threads=count == "two_threads")
               for objective in ("cell_sum", "cost_distance") for count in ("two_threads", "one_thread")}
    cpu: dict = {}
    seconds, results = side_by_side({**fns, **queues, **threads}, repeat, cpu)
    ours_cd = results["ours_cost_distance"]
    ours_cs = results["ours_cell_sum_f32"]
    rta_cost = float(results["rta"][1])
    py_path = np.asarray(results["pyastar2d"])
    py_cost = float(as32[py_path[:, 0], py_path[:, 1]].astype(np.float64).sum())
    return {
        "seconds": seconds,
        "cpu_seconds": cpu,
        "expanded_cost_distance": ours_cd.expanded,
        "expanded_cell_sum": ours_cs.expanded,
        "expanded_variants": {name: results[name].expanded for name in fns if name.endswith("_cell_sum_f32")
                              and not name.startswith("ours")},
        "cost_ours_cost_distance": ours_cd.cost,
        "cost_rta": rta_cost,
        "cost_ours_cell_sum": ours_cs.cost,
        "cost_pyastar2d_plus_start": py_cost,
        # both sum in float64 but in different orders (a bidirectional search adds its halves)
        "same_optimum_rta": abs(ours_cd.cost - rta_cost) <= 1e-9 * rta_cost,
        # pyastar2d sums in float32, so its path can only be as good as ours, never better
        "ours_le_pyastar2d": ours_cs.cost <= py_cost * (1 + 1e-12),
        "variants_same_optimum": all(abs(results[name].cost - ours_cs.cost) <= 1e-9 * ours_cs.cost
                                     for name in fns if name.endswith("_cell_sum_f32")),
        "buckets_over_heap": {name.replace("_auto", ""): seconds[name] / seconds[name.replace("auto", "heap")]
                              for name in queues if "_auto_" in name},
        "buckets_over_heap_cpu": {name.replace("_auto", ""): cpu[name] / cpu[name.replace("auto", "heap")]
                                  for name in queues if "_auto_" in name},
        "expanded_queues": {name: results[name].expanded for name in queues},
        "two_threads_over_one": {name.replace("_two_threads", ""): seconds[name] / seconds[name.replace("two_threads", "one_thread")]
                                 for name in threads if "_two_" in name},
        "two_threads_over_one_cpu": {name.replace("_two_threads", ""): cpu[name] / cpu[name.replace("two_threads", "one_thread")]
                                     for name in threads if "_two_" in name},
        "threads_same_optimum": all(abs(results[name].cost - results[name.replace("two_threads", "one_thread")].cost)
                                    <= 1e-9 * results[name].cost for name in threads if "_two_" in name),
        "queues_same_optimum": all(
            abs(results[name].cost - results[name.replace("auto", "heap")].cost)
            <= 1e-9 * results[name.replace("auto", "heap")].cost for name in queues if "_auto_" in name),
    }


def oriented_case(repeat: int) -> dict:
    """Oriented [16, 1024, 1024] against unoriented [1024, 1024] planning, interleaved."""
    rng = np.random.default_rng(16)
    flat = rng.uniform(1.0, 10.0, size=(1024, 1024)).astype(np.float32)
    oriented = rng.uniform(1.0, 10.0, size=(16, 1024, 1024)).astype(np.float32)
    goal = (1023, 1023)
    fns = {f"{kind}_{objective}": (lambda c=costs, o=objective: planner.plan(c, (0, 0), goal, objective=o))
           for kind, costs in (("unoriented", flat), ("oriented", oriented))
           for objective in ("cost_distance", "cell_sum")}
    seconds, results = side_by_side(fns, repeat)
    return {"seconds": seconds,
            "ratio_cost_distance": seconds["oriented_cost_distance"] / seconds["unoriented_cost_distance"],
            "ratio_cell_sum": seconds["oriented_cell_sum"] / seconds["unoriented_cell_sum"],
            "expanded_oriented_cost_distance": results["oriented_cost_distance"].expanded}


def fields_case(costmap: np.ndarray, repeat: int) -> dict:
    """A cached goal's second plans, and 100 starts in one call, each beside planner.plan."""
    from planner.fields import FieldCache, plan_to_goal

    goal = (costmap.shape[0] - 1, costmap.shape[1] - 1)
    rng = np.random.default_rng(25)
    starts = [(int(rng.integers(costmap.shape[0])), int(rng.integers(costmap.shape[1]))) for _ in range(100)]
    cache = FieldCache()
    began = time.perf_counter()
    first = plan_to_goal(costmap, [(0, 0)], goal, cache=cache, costmap_key="bench")[0]
    first_s = time.perf_counter() - began
    pairs = starts[:4 * repeat]
    cached, direct, same = [], [], True
    for start in pairs:
        began = time.perf_counter()
        walked = plan_to_goal(costmap, [start], goal, cache=cache, costmap_key="bench")[0]
        cached.append(time.perf_counter() - began)
        began = time.perf_counter()
        searched = planner.plan(costmap, start, goal)
        direct.append(time.perf_counter() - began)
        same &= walked.cost_to_go == "cached" and abs(walked.cost - searched.cost) <= 1e-9 * searched.cost
    seconds, results = side_by_side({
        "starts_100": lambda: plan_to_goal(costmap, starts, goal),
        "one_plan": lambda: planner.plan(costmap, (0, 0), goal),
    }, repeat)
    return {"cached_goal_ms": 1000 * statistics.median(cached), "plan_same_pairs_ms": 1000 * statistics.median(direct),
            "first_field_s": first_s, "first_field_expanded": first.expanded, "cached_same_optimum": same,
            "seconds": seconds, "starts_100_over_one_plan": seconds["starts_100"] / seconds["one_plan"],
            "expanded_100_starts": sum(p.expanded for p in results["starts_100"]),
            "expanded_one_plan": results["one_plan"].expanded}


CHILD_4096 = """
import sys, time, json
import numpy as np
sys.path.insert(0, {root!r})
import planner
from bench.timing import memory_mb  # VmHWM, not ru_maxrss: that keeps the bench process's peak across fork and exec
costmap = (1.0 + 9.0 * np.random.default_rng(0).random((4096, 4096), dtype=np.float32))
planner.plan(costmap[:8, :8], (0, 0), (7, 7))
import resource
before = memory_mb("VmRSS")
faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
cpu, began = time.process_time(), time.perf_counter()
if {variant!r} == "plan":
    path = planner.plan(costmap, (0, 0), (4095, 4095), objective="cost_distance")
else:
    from planner.grid import prepare
    from planner.methods.grid_search import grid_search
    from planner.objectives import get_objective
    path = grid_search(prepare(costmap), (0, 0), (4095, 4095), get_objective("cost_distance"), 8, True,
                       buckets={variant!r} != "heap", threads=False)
seconds, cpu_seconds = time.perf_counter() - began, time.process_time() - cpu
faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults
print(json.dumps({{"seconds": seconds, "cpu_seconds": cpu_seconds, "minor_faults": faults,
                  "found": path.found, "expanded": path.expanded,
                  "peak_rss_mb": memory_mb("VmHWM"),
                  "rss_before_mb": before, "rss_after_mb": memory_mb("VmRSS")}}))
"""

CHILD_FIRST_CALL = """
import sys, time
t0 = time.perf_counter()
sys.path.insert(0, {root!r})
import numpy as np
import planner
t1 = time.perf_counter()
planner.plan(np.ones((8, 8)), (0, 0), (7, 7))
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def run_child(code: str, env: dict | None = None) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, **(env or {})})
    return out.stdout.strip().splitlines()[-1]


def first_call_seconds() -> dict:
    with tempfile.TemporaryDirectory() as cache:
        _, cold = run_child(CHILD_FIRST_CALL.format(root=str(ROOT)), {"NUMBA_CACHE_DIR": cache}).split()
    run_child(CHILD_FIRST_CALL.format(root=str(ROOT)))  # make sure the default cache is filled
    import_s, warm = run_child(CHILD_FIRST_CALL.format(root=str(ROOT))).split()
    return {"first_call_compile_s": float(cold), "first_call_cached_s": float(warm),
            "import_s": float(import_s)}


def draw_figures(folder: Path) -> list[str]:
    """A* on the open map; the grid optimum beside BIT* and RRT* on a smooth map."""
    from costmodel.render import paths_figure

    costmap = open_costmap(1024)
    astar = planner.plan(costmap, (0, 0), (1023, 1023), objective="cost_distance")
    open_png = folder / "plan_open_1024.png"
    paths_figure(costmap, [astar], open_png,
                 f"A*, cost_distance: {astar.expanded} of {costmap.size} cells expanded")
    costmap = smooth_costmap(256)
    paths = [planner.plan(costmap, (5, 5), (250, 250), objective="cost_distance", corner_cutting=False)]
    for method in ("ompl:bitstar", "ompl:rrtstar"):
        paths.append(planner.plan(costmap, (5, 5), (250, 250), objective="cost_distance",
                                  method=method, time_limit=5.0, seed=1))
    smooth_png = folder / "plan_smooth_256.png"
    paths_figure(costmap, paths, smooth_png, "8-connected optimum (no corner cutting) vs OMPL")
    return [str(open_png), str(smooth_png)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON line (the default)")
    parser.add_argument("--repeat", type=int, default=5, help="repetitions per timing (median)")
    parser.add_argument("--skip-4096", action="store_true", help="skip the 4096² memory run")
    parser.add_argument("--skip-ompl", action="store_true", help="skip the OMPL plans")
    parser.add_argument("--figures", metavar="DIR", help="also draw plan_*.png figures into DIR")
    args = parser.parse_args()

    planner.warm_up()  # compile / load outside the timings
    random_map, open_map = random_costmap(1024), open_costmap(1024)
    random_case = compare(random_map, args.repeat)
    open_case = compare(open_map, args.repeat)
    oriented = oriented_case(args.repeat)
    fields = {"random_1024": fields_case(random_map, args.repeat), "open_1024": fields_case(open_map, args.repeat)}
    rs, os_ = random_case["seconds"], open_case["seconds"]
    rc, oc = random_case["cpu_seconds"], open_case["cpu_seconds"]
    figures = {
        "speedup_vs_rta_random_1024": rs["rta"] / rs["ours_cost_distance"],
        "speedup_vs_pyastar2d_random_1024": rs["pyastar2d"] / rs["ours_cell_sum_f32"],
        "speedup_vs_rta_open_1024": os_["rta"] / os_["ours_cost_distance"],
        "speedup_vs_pyastar2d_open_1024": os_["pyastar2d"] / os_["ours_cell_sum_f32"],
        # the same ratios in CPU time (other processes' load inflates wall time unevenly)
        "cpu_speedup_vs_rta_random_1024": rc["rta"] / rc["ours_cost_distance"],
        "cpu_speedup_vs_pyastar2d_random_1024": rc["pyastar2d"] / rc["ours_cell_sum_f32"],
        "cpu_speedup_vs_pyastar2d_open_1024": oc["pyastar2d"] / oc["ours_cell_sum_f32"],
        # on a grid prepared once (no per-call costs check; pyastar2d still checks and copies)
        "cpu_speedup_vs_pyastar2d_open_1024_prepared": oc["pyastar2d"] / oc["ours_cell_sum_f32_prepared"],
        "cpu_speedup_vs_pyastar2d_random_1024_prepared": rc["pyastar2d"] / rc["ours_cell_sum_f32_prepared"],
        "speedup_vs_rta_random_1024_dijkstra": rs["rta"] / rs["ours_cost_distance_dijkstra"],
        "buckets_over_heap_random_1024": random_case["buckets_over_heap"],
        "buckets_over_heap_open_1024": open_case["buckets_over_heap"],
        "two_threads_over_one_random_1024": random_case["two_threads_over_one"],
        "two_threads_over_one_random_1024_cpu": random_case["two_threads_over_one_cpu"],
        "oriented_over_unoriented_1024": oriented["ratio_cost_distance"],
        "cached_goal_ms": fields["random_1024"]["cached_goal_ms"],
        "starts_100_over_one_plan": fields["random_1024"]["starts_100_over_one_plan"],
        # every figure above times one plan per call, as the baselines do: no landmarks (a grid
        # builds them only when kept and planned again); the kept-grid case beside them
        "landmarks": "none in the single-plan figures; kept_grid_*: bench/plan_kept.py's random_1024",
        "repeat": args.repeat,
        "load_average": os.getloadavg(),
        "random_1024": random_case,
        "open_1024": open_case,
        "oriented_1024": oriented,
        "fields": fields,
    }
    kept = kept_grid_case(40, len(os.sched_getaffinity(0)))
    figures.update({"kept_grid_p99_ms": kept["kept_grid_p99_ms"],
                    "kept_grid_landmarks_p99_ms": kept["kept_grid_landmarks_p99_ms"], "kept_grid": kept})
    if not args.skip_4096:
        # before the OMPL plans (docs/performance.md: a child run after them was slower, in wall
        # time); twice, and the CPU time of the plan beside its wall time, which other load inflates
        # planner.plan (two threads where they pay), one thread on buckets, one on heaps
        variants = {"plan": "plan_4096", "one_thread": "plan_4096_one_thread", "heap": "plan_4096_heap"}
        runs: dict = {variant: [] for variant in variants}
        for _ in range(2):
            for variant in variants:
                runs[variant].append(json.loads(run_child(CHILD_4096.format(root=str(ROOT), variant=variant))))
        for variant, key in variants.items():
            figures[key] = {**min(runs[variant], key=lambda run: run["seconds"]), "runs": runs[variant]}
        figures["buckets_over_heap_4096_cpu"] = (figures["plan_4096_one_thread"]["cpu_seconds"]
                                                 / figures["plan_4096_heap"]["cpu_seconds"])
        for unit in ("seconds", "cpu_seconds"):
            figures[f"plan_4096_over_one_thread_{unit}"] = (figures["plan_4096"][unit]
                                                             / figures["plan_4096_one_thread"][unit])
    if not args.skip_ompl:
        figures["ompl_512"] = ompl_case(max(3, args.repeat // 2))
        figures["ompl_oriented_512"] = ompl_oriented_case(max(3, args.repeat // 2))
    figures.update(first_call_seconds())
    if args.figures:
        figures["figures"] = draw_figures(Path(args.figures))
    figures["load_average_end"] = os.getloadavg()
    print(json.dumps(figures, separators=(",", ":")))


if __name__ == "__main__":
    main()
