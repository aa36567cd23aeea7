"""Random mixed grid plans back to back in one process, every answer checked against an
independent reference: the planner's compiled kernels under stress where pooled search states
are reused across map sizes, modes and queues (the way a heap corruption was once found).

Each case draws a map (1 cell, 1 row or column, small, medium; float32 or float64; oriented
``[K, H, W]`` with K = 1, 2, 4, 5, 8, 12 or 16; NaN, inf and lethal entries, ``unknown_cost``),
an objective, 4/8 moves, corner cutting on or off, then one of: a grid search (Dijkstra,
one-directional A*, bidirectional A* or Dijkstra; buckets or heaps; two threads forced on,
off, or left to the gate), ``planner.plan``, or several starts to one goal through a
``FieldCache`` (computed, then cached walks). Some cases run with a time limit that stops the
search midway (the clock is then read every few expansions: ``BUDGET_CHUNK`` lowered), and the
next case reuses the pooled state. The reference is ``scipy.sparse.csgraph.dijkstra`` on the
explicit graph of the moves (its own reading of the heading bins, the unknown/lethal rules and
corner cutting), from the goal over the reversed edges, the start's term added on its first
move; every path found is re-costed on that graph and every step checked legal.

``python bench/kernel_fuzz.py [--cases N] [--seed S] [--threads T] [--max-side M]`` (run it with
``NUMBA_BOUNDSCHECK=1 NUMBA_CACHE_DIR=/tmp/...`` to turn an out-of-bounds access into an
IndexError: the flag is not part of numba's cache key); prints one JSON line.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))
HEADINGS = (1, 2, 4, 5, 8, 12, 16)
REL = 1e-9
CASE_KEYS = itertools.count()


@dataclass
class Case:
    """One drawn problem: the raw costmap and the options every entry point takes."""

    costmap: np.ndarray
    objective: str
    connectivity: int
    corner_cutting: bool
    unknown_cost: float | None
    lethal: float | None
    goal: tuple[int, int]
    starts: list[tuple[int, int]]

    @property
    def shape(self) -> tuple[int, int]:
        return self.costmap.shape[-2], self.costmap.shape[-1]


def draw_shape(rng: np.random.Generator, max_side: int) -> tuple[int, int]:
    """1 cell, one row or column, small, medium, or (rarely) up to ``max_side``."""
    kind = rng.integers(0, 6)
    if kind == 0:
        return 1, int(rng.integers(1, 3))
    if kind == 1:
        return (1, int(rng.integers(2, 60))) if rng.random() < 0.5 else (int(rng.integers(2, 60)), 1)
    if kind in (2, 3):
        return int(rng.integers(2, 12)), int(rng.integers(2, 12))
    if kind == 4:
        return int(rng.integers(12, 70)), int(rng.integers(12, 70))
    side = max(3, max_side)
    return int(rng.integers(side // 3, side + 1)), int(rng.integers(side // 3, side + 1))


def draw_case(rng: np.random.Generator, max_side: int) -> Case:
    height, width = draw_shape(rng, max_side)
    oriented = rng.random() < 0.35
    layers = int(rng.choice(HEADINGS)) if oriented else 1
    spread = rng.integers(0, 4)
    low, high = [(1.0, 10.0), (1.0, 1.3), (1.0, 3000.0), (0.5, 0.5000001)][spread]
    costs = rng.uniform(low, high, size=(layers, height, width))
    if rng.random() < 0.3:  # open terrain: mostly the cheapest cost
        costs[rng.random(costs.shape) < 0.9] = low
    blocked = rng.choice([0.0, 0.05, 0.2, 0.4])
    costs[rng.random(costs.shape) < blocked] = np.nan
    costs[rng.random(costs.shape) < blocked / 4] = np.inf
    unknown_cost = float(rng.uniform(low, 2 * high)) if rng.random() < 0.3 else None
    lethal = float(rng.uniform(low, high) * 1.5) if rng.random() < 0.25 else None
    goal = (int(rng.integers(height)), int(rng.integers(width)))
    starts = [(int(rng.integers(height)), int(rng.integers(width))) for _ in range(int(rng.integers(1, 4)))]
    if rng.random() < 0.1:
        starts[0] = goal
    for cell in (goal, *starts):  # passable in at least one bin (a planner error otherwise)
        costs[int(rng.integers(layers)), cell[0], cell[1]] = low
    costmap = costs if oriented else costs[0]
    if rng.random() < 0.5:
        costmap = costmap.astype(np.float32)
    return Case(np.ascontiguousarray(costmap), str(rng.choice(["cell_sum", "cost_distance"])),
                int(rng.choice([4, 8])), bool(rng.random() < 0.6), unknown_cost, lethal, goal, starts)


def move_tables(case: Case) -> np.ndarray:
    """``[8, H, W]`` float64: what each move (:data:`MOVES`) reads of each cell — the layer of the
    bin nearest its heading, the mean of two bins at a tie — after the unknown and lethal rules
    (inf: blocked)."""
    source = case.costmap.astype(np.float64)
    layers = ruled(case, source if source.ndim == 3 else source[None])
    count = layers.shape[0]
    tables = []
    for dr, dc in MOVES:
        position = (math.atan2(dr, dc) % (2 * math.pi)) * count / (2 * math.pi)
        low = math.floor(position)
        if abs(position - low - 0.5) < 1e-9:
            tables.append(0.5 * (layers[low % count] + layers[(low + 1) % count]))
        else:
            tables.append(layers[round(position) % count])
    return np.stack(tables)


def step_weight(case: Case, tables: np.ndarray, k: int, a: tuple[int, int], b: tuple[int, int]) -> float:
    """The weight of move ``k`` from cell ``a`` to ``b`` (inf: not allowed), start term excluded."""
    dr, dc = MOVES[k]
    if k >= 4 and not case.corner_cutting and not (np.isfinite(tables[k][a[0] + dr, a[1]])
                                                   and np.isfinite(tables[k][a[0], a[1] + dc])):
        return math.inf
    if case.objective == "cell_sum":
        return float(tables[k][b])
    return float(math.hypot(dr, dc) * 0.5 * (tables[k][a] + tables[k][b]))


def reference(case: Case) -> dict[tuple[int, int], float]:
    """Each start's optimal cost to the goal (inf: none), by Dijkstra on the explicit graph."""
    tables = move_tables(case)
    height, width = case.shape
    n = height * width
    rows, cols, weights = [], [], []
    cell = np.arange(n).reshape(height, width)
    for k, (dr, dc) in enumerate(MOVES[:case.connectivity]):
        r0, r1 = max(0, -dr), height - max(0, dr)
        c0, c1 = max(0, -dc), width - max(0, dc)
        if r1 <= r0 or c1 <= c0:
            continue
        table = tables[k]
        u = table[r0:r1, c0:c1]
        v = table[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
        w = v.copy() if case.objective == "cell_sum" else math.hypot(dr, dc) * 0.5 * (u + v)
        if k >= 4 and not case.corner_cutting:
            w = np.where(np.isfinite(table[r0 + dr:r1 + dr, c0:c1]) & np.isfinite(table[r0:r1, c0 + dc:c1 + dc]),
                         w, np.inf)
        ok = np.isfinite(w)
        rows.append(cell[r0:r1, c0:c1][ok])
        cols.append(cell[r0 + dr:r1 + dr, c0 + dc:c1 + dc][ok])
        weights.append(w[ok])
    graph = csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)) \
        if rows else csr_matrix((n, n))
    to_goal = dijkstra(graph.T.tocsr(), directed=True, indices=case.goal[0] * width + case.goal[1])
    out = {}
    for start in case.starts:
        if start == case.goal:
            standing = move_layers_at(case, start) if case.costmap.ndim == 3 else tables[0, start[0], start[1]]
            out[start] = 0.0 if case.objective == "cost_distance" else float(np.min(standing))
            continue
        best = math.inf
        for k, (dr, dc) in enumerate(MOVES[:case.connectivity]):
            v = (start[0] + dr, start[1] + dc)
            if not (0 <= v[0] < height and 0 <= v[1] < width):
                continue
            w = step_weight(case, tables, k, start, v)
            if case.objective == "cell_sum":
                w += tables[k][start]
            best = min(best, w + to_goal[v[0] * width + v[1]])
        out[start] = best
    return out


def ruled(case: Case, values: np.ndarray) -> np.ndarray:
    """``values`` (float64 costs) after the unknown and lethal rules: NaN is ``unknown_cost``
    where one is given, else blocked (inf); at or above ``lethal`` blocked."""
    if case.unknown_cost is not None:
        values = np.where(np.isnan(values), case.unknown_cost, values)
    values = np.where(np.isnan(values), np.inf, values)
    if case.lethal is not None:
        values = np.where(values >= case.lethal, np.inf, values)
    return values


def move_layers_at(case: Case, cell: tuple[int, int]) -> np.ndarray:
    """An oriented cell's K bins after the unknown and lethal rules (a one-cell path's choices)."""
    return ruled(case, case.costmap[:, cell[0], cell[1]].astype(np.float64))


def path_problems(case: Case, start: tuple[int, int], cells: np.ndarray, cost: float) -> list[str]:
    """What is wrong with a found path (empty: nothing): its ends, each step legal, its cost
    re-summed on the reference graph equal to the cost reported."""
    tables = move_tables(case)
    cells = np.asarray(cells)
    if cells.ndim != 2 or cells.shape[1] != 2 or tuple(cells[0]) != start or tuple(cells[-1]) != case.goal:
        return [f"path ends {cells[:1].tolist()} … {cells[-1:].tolist()}, not {start} … {case.goal}"]
    if len(cells) == 1:
        return []
    total = 0.0
    for i in range(len(cells) - 1):
        a, b = (int(cells[i, 0]), int(cells[i, 1])), (int(cells[i + 1, 0]), int(cells[i + 1, 1]))
        step = (b[0] - a[0], b[1] - a[1])
        if step not in MOVES[:case.connectivity]:
            return [f"step {i} {a} → {b} is no {case.connectivity}-connected move"]
        k = MOVES.index(step)
        w = step_weight(case, tables, k, a, b)
        if i == 0 and case.objective == "cell_sum":
            w += tables[k][a]
        if not w < math.inf:
            return [f"step {i} {a} → {b} is blocked"]
        total += w
    if not math.isclose(total, cost, rel_tol=REL, abs_tol=1e-12):
        return [f"path re-costed {total!r}, reported {cost!r}"]
    return []


def answer_problems(case: Case, start: tuple[int, int], path, expected: float, allow_timeout: bool) -> list[str]:
    """What is wrong with one answer against the reference optimum ``expected``."""
    if not path.found:
        if allow_timeout and path.message.startswith("time limit"):
            return []
        if expected < math.inf:
            return [f"not found ({path.message}), reference {expected!r}"]
        return []
    if not expected < math.inf:
        return [f"found cost {path.cost!r}, reference: no path"]
    if not math.isclose(path.cost, expected, rel_tol=REL, abs_tol=1e-12):
        return [f"cost {path.cost!r}, reference {expected!r}"]
    return path_problems(case, start, path.cells, path.cost)


def run_case(rng: np.random.Generator, case: Case, fields_cache) -> tuple[str, list[str]]:
    """One entry point on ``case``; (its label, what went wrong)."""
    from planner import PlanningError, plan, plan_to_goal
    from planner.grid import prepare
    from planner.methods.grid_search import ASTAR, BIDIRECTIONAL, BIDIRECTIONAL_DIJKSTRA, DIJKSTRA, grid_search
    from planner.objectives import get_objective

    expected = reference(case)
    timed = rng.random() < 0.25
    time_limit = float(rng.choice([1e-9, 1e-4, 30.0])) if timed else None
    options = dict(objective=case.objective, connectivity=case.connectivity, corner_cutting=case.corner_cutting,
                   unknown_cost=case.unknown_cost, lethal=case.lethal)
    entry = rng.integers(0, 4)
    problems: list[str] = []
    try:
        if entry <= 1:
            mode = str(rng.choice([BIDIRECTIONAL, BIDIRECTIONAL, ASTAR, DIJKSTRA, BIDIRECTIONAL_DIJKSTRA]))
            buckets = bool(rng.random() < 0.75)
            threads = [None, True, False][int(rng.integers(0, 3))]
            label = f"grid_search:{mode}:{'buckets' if buckets else 'heaps'}:threads={threads}"
            grid = prepare(case.costmap, unknown_cost=case.unknown_cost, lethal=case.lethal)
            for start in case.starts:
                path = grid_search(grid, start, case.goal, get_objective(case.objective), case.connectivity,
                                   case.corner_cutting, mode, time_limit, buckets, threads)
                problems += answer_problems(case, start, path, expected[start], timed)
        elif entry == 2:
            method = str(rng.choice(["astar", "dijkstra"]))
            label = f"plan:{method}"
            for start in case.starts:
                path = plan(case.costmap, start, case.goal, method=method, time_limit=time_limit, **options)
                problems += answer_problems(case, start, path, expected[start], timed)
        else:
            label = "plan_to_goal"
            key = next(CASE_KEYS)  # the costmap's key in the shared cache: one per case, never reused
            if timed:  # a field stopped midway, then the same field (cached) extended for the same starts
                for start, path in zip(case.starts, plan_to_goal(case.costmap, case.starts, case.goal,
                                                                 time_limit=time_limit, cache=fields_cache,
                                                                 costmap_key=key, **options)):
                    problems += answer_problems(case, start, path, expected[start], True)
            for round_ in range(2):  # computed (or cached after the timed round), then cached walks
                paths = plan_to_goal(case.costmap, case.starts, case.goal, cache=fields_cache, costmap_key=key,
                                     **options)
                for start, path in zip(case.starts, paths):
                    problems += answer_problems(case, start, path, expected[start], False)
                    if (round_ == 1 or timed) and start != case.goal and path.cost_to_go != "cached":
                        problems.append(f"a second plan to the goal came from a {path.cost_to_go} field")
    except PlanningError as error:
        label = f"error:{type(error).__name__}"
        problems.append(f"PlanningError on a valid case: {error}")
    return label, problems


def describe(case: Case) -> str:
    return (f"shape {case.costmap.shape} {case.costmap.dtype} {case.objective} {case.connectivity}-connected "
            f"corner_cutting={case.corner_cutting} unknown_cost={case.unknown_cost} lethal={case.lethal} "
            f"goal {case.goal} starts {case.starts}")


def fuzz(cases: int, seed: int, threads: int = 1, max_side: int = 120, budget_chunk: int = 7) -> dict:
    """Run ``cases`` random cases (spread over ``threads`` Python threads planning at once, each
    its own seeded stream) with the kernels' time-limit chunk lowered to ``budget_chunk``
    expansions; returns counts by entry point and the failures (described)."""
    from planner import FieldCache, fields
    from planner.methods import grid_search

    saved = grid_search.BUDGET_CHUNK, fields.BUDGET_CHUNK
    grid_search.BUDGET_CHUNK = fields.BUDGET_CHUNK = budget_chunk
    cache = FieldCache(max_bytes=8 * 2**20)
    counts: dict[str, int] = {}
    failures: list[str] = []
    lock = threading.Lock()

    def worker(index: int) -> None:
        rng = np.random.default_rng([seed, index])
        for _ in range(cases // threads + (index < cases % threads)):
            case = draw_case(rng, max_side)
            label, problems = run_case(rng, case, cache)
            with lock:
                counts[label] = counts.get(label, 0) + 1
                failures.extend(f"{label}: {describe(case)}: {problem}" for problem in problems)

    began = time.perf_counter()
    try:
        if threads == 1:
            worker(0)
        else:
            with ThreadPoolExecutor(threads, thread_name_prefix="fuzz") as pool:
                for done in [pool.submit(worker, i) for i in range(threads)]:
                    done.result()
    finally:
        grid_search.BUDGET_CHUNK, fields.BUDGET_CHUNK = saved
    return {"cases": cases, "seed": seed, "threads": threads, "seconds": round(time.perf_counter() - began, 2),
            "counts": dict(sorted(counts.items())), "failures": failures}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--max-side", type=int, default=120)
    args = parser.parse_args()
    result = fuzz(args.cases, args.seed, args.threads, args.max_side)
    result["failures"] = result["failures"][:50]
    print(json.dumps(result))


if __name__ == "__main__":
    main()
