"""The compiled best-first searches (Dijkstra, A*, bidirectional A*) on a flat grid.

Cells are flat indices ``row·W + col`` of the caller's costmap itself — no padded copy: a move
off the map is skipped by a bounds check, and every entry read goes through the unknown and
lethal rules (:func:`entry`), so a search costs what it expands and nothing per cell of the
map. ``cost`` is the costmap raveled (``stride`` 1) or an oriented costmap's direction table
(``stride`` 8: entry ``8·v + k`` is the cost of cell v for move k, :mod:`planner.grid`).

Moves (the order of :data:`planner.headings.MOVE_ROWS`): 4 axial, then 4 diagonal. A move
u→v in direction k weighs ``c_k[v]`` (cell_sum) or ``ℓ_k·(c_k[u] + c_k[v])/2``
(cost_distance); a path also pays its **start term** (cell_sum: the start cell, oriented in
the bin of the first move). The start is a virtual node ``s*`` whose moves carry that term; the
cell ``s`` itself is an ordinary node a path may come back through (only ever useful on an
oriented ``cell_sum`` costmap, where entering ``s`` may cost less than leaving it first in a
dear bin).

State (:class:`planner.buffers.SearchState`): per cell and *side* (a search direction; side 1
of a bidirectional search, at offset ``n``) one int64 *record* (:mod:`planner.search_rules`):
the label ``g`` with the mark in its lowest byte — 8 bytes, one cache line per neighbour read —
and ``blocks``, one byte per block of 2^:data:`~planner.search_rules.BLOCK_SHIFT` records: the
generation of the last search that wrote in it (a bidirectional search reads the other side's
record of a cell only where that side has written its block; a clear zeroes only flagged blocks).
A mark holds the search's generation (bits 5-7), a closed bit (4) and the move code (0-3) by
which the cell was labelled (``k``, or ``FROM_START + k`` for the virtual start's move k); a
record is valid only where the generation is the search's, so a state is reused across calls
without clearing it. Each side's open list has lazy deletion (an improved cell is entered
again; a popped cell already closed is skipped): a d-ary min-heap in ``hnode``/``hkey`` (side 1
from the middle), or, with a bucket width ``delta`` > 0, Dinitz buckets (:mod:`planner.buckets`:
``heads`` and a pool of slots in ``hnode`` shared by both sides), grown when full.

A *forward* search labels paths from the start (``g`` = cost so far, start term included); a
*backward* one labels paths to the goal over the reversed moves (``g`` = cost to go, no start
term): the goal's cost-to-go field (:mod:`planner.fields`) is a backward search run as far as
its starts need. Keys are ``g + wt·h(v, target) − wo·h(v, origin)`` with ``h`` = ``h_scale`` ×
the heuristic distance: Dijkstra (0, 0), A* (1, 0), bidirectional A* with the average potential
(½, ½) — for which the searches stop once ``top_forward + top_backward ≥ μ``, μ the best path met.

The kernel is resumable: it stops after ``budget`` expansions with status ``RUNNING`` and
continues when called again on the same state (the caller checks the clock in between). It is
one loop with the expansion written out in it, and no array is rebound in it (the open lists
grow between calls, :func:`drive`): numba counts references to an array variable with an
atomic increment and decrement wherever the loop's branches merge and wherever its own inlining
(``inline="always"``) binds an argument — a third of an open-map plan's kernel time (perf). The
queue helpers taking arrays are plain compiled functions, which LLVM inlines or calls without
those counts.
"""

from __future__ import annotations

from types import FunctionType as types_function

import numpy as np
from numba import njit

from planner.buckets import lowest, put, slots_grown, take
from planner.chains import cells_of, chain_to, met_path
from planner.field_walk import field_answer
from planner.heap import grown, pop, push
from planner.seeding import landmark_potential, potential, seed
from planner.search_rules import (BACKWARD, BOTH, CLOSED, EXHAUSTED, EXPANDED, FORWARD, FOUND, FULL, GEN_SHIFT,
                                  BLOCK_SHIFT, CHEBYSHEV, LABEL, LOW, OCTILE, RUNNING, SHARED_BEST, SHARED_STOP, SHARED_TOP, SIZE,
                                  SLOTS, STATUS, STOPPED, closed_at, entry, first_move, label_of, moves, prefetch,
                                  record, relaxed_load, relaxed_store, seen_in)

# A bidirectional search stops once its two next keys add up to the best path met, less this
# relative margin: the heuristic is shrunk by 1e-12 against rounding (planner.problem), so on a
# plateau of equal keys (open terrain) the keys' sum would stay a hair below μ for ever.
STOP_MARGIN = 1.0 - 4e-12

def _search(rules, mode, start, goal, virtual_start, gen, rec, blocks, hnode, hkey, heads, info, kind, h_scale, wt, wo,
            slack, best, budget, delta, marks, aims, only, shared):
    """Expand up to ``budget`` cells (status in ``info[0, STATUS]``; ``FULL`` before an expansion
    whose entries might not fit in the open lists' arrays, which :func:`drive` then grows).

    ``FORWARD``: side 0 from the start, FOUND when the goal is expanded. ``BACKWARD``: side 0
    from the goal; ``start`` is a watched start (-1: none, run to EXHAUSTED), STOPPED once its
    answer is final — the start expanded or, with a virtual start, the next key (a cost to go)
    reaching ``best[0]``. ``BOTH``: side 0 forward, side 1 backward, FOUND once ``top_0 + top_1
    ≥ μ`` or a side runs dry with a path met (EXHAUSTED without one); a side is expanded until
    its next key leads the other's by ``slack``. ``best`` [3] = (μ, cell, kind) records the
    best path met: kind 0, through ``cell`` (forward chain to it, backward chain from it); kind
    1, the virtual start's move into ``cell``, then its backward chain. Keys: ``g + wt·h(target)
    − wo·h(origin)`` forward, start and goal swapped backward. The open lists are heaps, or with
    ``delta`` > 0 buckets of that width (every reduced move cost at least ``delta``): the stop
    rules then read a side's lowest bucket's lower bound instead of its next key. ``marks`` and
    ``aims`` (non-empty: an unoriented map's landmarks, heaps only) make each side's heuristic
    the larger of the distance's and the landmarks' (:func:`planner.seeding.landmark_potential`).

    ``only`` 0 or 1 (``BOTH`` on buckets, no virtual start): this thread runs that side alone, its
    own pool in ``hnode`` and ``info``, while another thread runs the other side
    (:mod:`planner.two_threads`): each publishes its lowest bucket's bound and its best path met in
    ``shared``, reads the other's (relaxed atomics), and stops — setting the stop flag — once the
    two bounds add up to the lower of the two bests (FOUND) or its own side runs dry (EXHAUSTED),
    or when it finds the flag set (STOPPED); the caller then takes the best path met from the
    labels (:func:`planner.two_threads.meeting`). ``only`` -1: both sides in this loop."""
    cost, stride, height, width, n_moves, corner_cutting, geometric, unknown, lethal = rules
    if PLAIN:  # constants of this compiled variant (:func:`plain`): LLVM drops every branch they decide
        stride, n_moves, corner_cutting, virtual_start, unknown, lethal = 1, 8, True, False, np.inf, np.inf
        mode, only, wt, wo, geometric, kind = BOTH, -1, 0.5, 0.5, PLAIN_GEOMETRIC, PLAIN_KIND
    marked = MARKED  # a constant of each variant: the others' landmark branch is dropped
    move_dr, move_dc, move_length = moves()
    offset = move_dr * width + move_dc
    tag = gen << GEN_SHIFT
    n = height * width
    half = hnode.size // 2
    sr = start // width
    sc = start - sr * width
    tr = goal // width
    tc = goal - tr * width
    size_0 = info[0, SIZE]
    size_1 = info[1, SIZE]
    buckets = delta > 0.0
    inv_delta = 1.0 / delta if buckets else 0.0
    ring = heads.size // 2
    mask = ring - 1
    low_0 = info[0, LOW]
    low_1 = info[1, LOW]
    free = info[0, SLOTS]
    used = info[1, SLOTS]
    if mode == BOTH and info[0, EXPANDED] + info[1, EXPANDED] == 0 and seen_in(rec[goal], gen):
        if label_of(rec[goal]) < best[0]:  # a virtual start's first move reached the goal
            best[0] = label_of(rec[goal])
            best[1] = goal
            best[2] = 0
    watch_virtual = mode == BACKWARD and virtual_start and start >= 0
    side_now = 0
    status = RUNNING
    done = 0
    if mode == BACKWARD and start >= 0:  # a watched start may be answered already
        if watch_virtual:
            for k in range(n_moves):
                v = start + offset[k]
                if (0 <= sr + move_dr[k] < height and 0 <= sc + move_dc[k] < width
                        and closed_at(rec, v, gen)):
                    through = first_move(cost, stride, width, corner_cutting, unknown, lethal, move_dr,
                                         move_dc, start, k) + label_of(rec[v])
                    if through < best[0]:
                        best[0] = through
                        best[1] = v
                        best[2] = 1
        elif closed_at(rec, start, gen):
            done = budget
            status = STOPPED
    expanded_0 = info[0, EXPANDED]
    expanded_1 = info[1, EXPANDED]
    while done < budget:
        side = 0
        if only >= 0:  # this thread's side; the other thread's bound and best read as they are written
            side = only
            own = size_0 if side == 0 else size_1
            top = np.inf  # a side run dry publishes +inf
            if own > 0:
                top = lowest(heads, side * ring, mask, low_0 if side == 0 else low_1) * delta
            relaxed_store(shared, SHARED_TOP + side, top)
            if relaxed_load(shared, SHARED_STOP) != 0.0:
                status = STOPPED
                break
            met = min(best[0], relaxed_load(shared, SHARED_BEST + 1 - side))
            if own == 0 or top + relaxed_load(shared, SHARED_TOP + 1 - side) >= met * STOP_MARGIN:
                status = FOUND if own > 0 else EXHAUSTED
                relaxed_store(shared, SHARED_STOP, 1.0)
                break
        elif mode == BOTH:
            if size_0 == 0 or size_1 == 0:
                status = FOUND if best[0] < np.inf else EXHAUSTED
                break
            if buckets:
                low_0 = lowest(heads, 0, mask, low_0)
                low_1 = lowest(heads, ring, mask, low_1)
                top_0 = low_0 * delta
                top_1 = low_1 * delta
            else:
                top_0 = hkey[0]
                top_1 = hkey[half]
            if top_0 + top_1 >= best[0] * STOP_MARGIN:
                status = FOUND
                break
            # stay on a side until its next key leads the other's by ``slack``: the two sides
            # then run in long stretches (each side's own branches predictable), not alternating
            if side_now == 0 and top_0 > top_1 + slack:
                side_now = 1
            elif side_now == 1 and top_1 > top_0 + slack:
                side_now = 0
            side = side_now
        elif size_0 == 0:
            status = EXHAUSTED
            break
        elif watch_virtual:
            if buckets:
                low_0 = lowest(heads, 0, mask, low_0)
            if (low_0 * delta if buckets else hkey[0]) >= best[0]:
                status = STOPPED
                break
        base = side * n
        heap = side * half
        forward = mode == FORWARD or (mode == BOTH and side == 0)
        size = size_0 if side == 0 else size_1
        # room for this expansion's entries, else back to drive, which grows the arrays: an
        # array rebound in this loop would cost a reference count increment and decrement (an
        # atomic each) at every merge of the loop's branches (33 % of an open-map plan, perf)
        if (2 * (used + n_moves) > hnode.size) if buckets else (size + n_moves > half):
            status = FULL
            break
        if buckets:  # any entry of the lowest bucket: it is final
            low = lowest(heads, side * ring, mask, low_0 if side == 0 else low_1)
            if side == 0:
                low_0 = low
            else:
                low_1 = low
            u, free = take(hnode, heads, side * ring + (low & mask), free)
            size -= 1
            # the bucket's entry after next is expanded two expansions from now (a bucket is
            # final and taken in order): start loading the rows of its neighbours, which on a
            # map larger than the caches come from memory (2048²: 5-11 % less time)
            following = heads[side * ring + (low & mask)]
            if following >= 0:
                following = hnode[2 * following + 1]
            if following >= 0:
                w = np.int64(hnode[2 * following])
                if width <= w < n - width:
                    for row in range(w - width, w + 2 * width, width):
                        prefetch(rec, base + row)
                        prefetch(cost, row * stride)
        else:
            low = 0
            u, size = pop(hnode, hkey, heap, size)
        if closed_at(rec, base + u, gen):  # an entry left by an improvement (lazy deletion)
            if side == 0:
                size_0 = size
            else:
                size_1 = size
            continue
        if only >= 0:
            relaxed_store(rec, base + u, rec[base + u] | CLOSED)
        else:
            rec[base + u] |= CLOSED
        if side == 0:
            expanded_0 += 1
        else:
            expanded_1 += 1
        done += 1
        if mode == FORWARD and u == goal:
            size_0 = size
            status = FOUND
            break
        ur = u // width
        uc = u - ur * width
        interior = 0 < ur < height - 1 and 0 < uc < width - 1  # no move leaves the map
        gu = label_of(rec[base + u])
        sign = 1 if forward else -1
        aim_r, aim_c, from_r, from_c = (tr, tc, sr, sc) if forward else (sr, sc, tr, tc)
        # the record and cost lines two rows on towards this side's aim, where the next
        # expansions' neighbours lie: on a thin front (open terrain) each expansion reaches new
        # rows, and their loads from memory, not the work, set its time
        ahead = u + (2 * width if aim_r > ur else -2 * width)
        if 0 <= ahead < n:
            prefetch(rec, base + ahead)
            prefetch(cost, ahead * stride)
        for k in range(n_moves):
            nr = ur + sign * move_dr[k]
            nc = uc + sign * move_dc[k]
            if not interior and (nr < 0 or nr >= height or nc < 0 or nc >= width):
                continue
            v = u + sign * offset[k]
            at = base + v
            m = rec[at]
            seen = seen_in(m, gen)
            # expanded: it holds its optimum (rounding-level offers under A* too); but a move
            # into u from the start still makes the virtual start's candidate
            closed = seen and (m & CLOSED) != 0
            into_from_start = virtual_start and not forward and v == start
            if closed and not into_from_start:
                continue
            a = u if forward else v  # the move runs a → b
            b = v if forward else u
            w = entry(cost[b * stride + (k & (stride - 1))], unknown, lethal)
            if geometric:
                w = move_length[k] * 0.5 * (entry(cost[a * stride + (k & (stride - 1))], unknown, lethal) + w)
            if not w < np.inf:
                continue
            if k >= 4 and not corner_cutting:
                ar = ur if forward else nr
                ac = uc if forward else nc
                if (np.isinf(entry(cost[((ar + move_dr[k]) * width + ac) * stride + (k & (stride - 1))],
                                   unknown, lethal))
                        or np.isinf(entry(cost[(ar * width + ac + move_dc[k]) * stride + (k & (stride - 1))],
                                          unknown, lethal))):
                    continue
            bits = record(gu + w, 0)
            new_g = label_of(bits)
            if into_from_start:
                through = entry(cost[start * stride + (k & (stride - 1))], unknown, lethal) + new_g
                if through < best[0]:  # the virtual start's move k into u, start term included
                    best[0] = through
                    best[1] = u
                    best[2] = 1
            if closed or (seen and not bits < (m & LABEL)):  # labels >= 0 order like their bits
                continue
            if only >= 0:  # the other thread may be reading them (atomic stores: plain moves, fewer optimisations)
                relaxed_store(rec, at, bits | tag | k)
                relaxed_store(blocks, at >> BLOCK_SHIFT, gen)
            else:
                rec[at] = bits | tag | k
                blocks[at >> BLOCK_SHIFT] = gen
            if marked:
                half_v = 0.0 if geometric else 0.5 * entry(cost[v], unknown, lethal)
                key = new_g + landmark_potential(marks, aims, 0 if forward else 1, v, half_v, nr, nc, aim_r, aim_c,
                                                 from_r, from_c, kind, h_scale, wt, wo)
            else:
                key = new_g + potential(nr, nc, aim_r, aim_c, from_r, from_c, kind, h_scale, wt, wo)
            if buckets:
                index = max(np.int64(key * inv_delta), low)  # never below: rounding only
                free, used = put(hnode, heads, side * ring + (index & mask), free, used, v)
                size += 1
            else:
                size = push(hnode, hkey, heap, size, v, key)
            # the other side's record only where it has written its block: reading a page no
            # search wrote maps it (the zero page), and counts in the resident memory
            if mode == BOTH and relaxed_load(blocks, (n - base + v) >> BLOCK_SHIFT) == gen:
                other = relaxed_load(rec, n - base + v)
                through = new_g + label_of(other)
                if seen_in(other, gen) and through < best[0]:
                    best[0] = through
                    best[1] = v
                    best[2] = 0
                    if only >= 0:
                        relaxed_store(shared, SHARED_BEST + side, through)
        if side == 0:
            size_0 = size
        else:
            size_1 = size
        if mode == BACKWARD and not virtual_start and u == start:
            status = STOPPED
            break
    info[0, SIZE] = size_0
    info[1, SIZE] = size_1
    info[0, EXPANDED] = expanded_0
    info[1, EXPANDED] = expanded_1
    info[0, STATUS] = status
    info[0, LOW] = low_0
    info[1, LOW] = low_1
    info[0, SLOTS] = free
    info[1, SLOTS] = used


def _compiled(plain: bool, geometric: bool = False, kind: int = 0, marked: bool = False):
    """:func:`_search` compiled, as it is (``plain`` False) or for the plain bidirectional search
    of an objective (``geometric``, its 8-connected heuristic ``kind``): both sides on this
    thread, an unoriented costmap (stride 1), 8 moves, corner cutting, no unknown or lethal
    rule (a NaN entry then reads as blocked, ``not w < inf``), the average potential.
    Those as constants leave the loop with only the branches the costs decide: 0.84-0.89 × the
    general kernel's CPU time on a random 1024² plan (interleaved, load 19-25; no single constant
    alone measured a gain). The same source each time: one closure per variant, its constants
    frozen by numba (and cached by their values). ``marked``: the variant that reads landmarks
    (:mod:`planner.landmarks`); the others never do, their landmark branch dropped at compile time."""
    scope = dict(_search.__globals__, PLAIN=plain, PLAIN_GEOMETRIC=geometric, PLAIN_KIND=kind, MARKED=marked)
    function = types_function(_search.__code__, scope, "search", _search.__defaults__, _search.__closure__)
    function.__doc__ = _search.__doc__
    function.__qualname__ = f"search_{'plain' if plain else 'general'}_{int(geometric)}{kind}{'_marked' if marked else ''}"
    return njit(cache=True, nogil=True)(function)


PLAIN = False  # read by _search: the general kernel's value (its variants get their own, _compiled)
PLAIN_GEOMETRIC, PLAIN_KIND, MARKED = False, 0, False
search = _compiled(False)
plain_cell_sum = _compiled(True, False, CHEBYSHEV)
plain_cost_distance = _compiled(True, True, OCTILE)
# landmark searches run forward (planner.methods.grid_search): the general kernel, reading them
marked_search = _compiled(False, marked=True)
# no landmarks: the kernels' ``marks`` and ``aims`` arguments of a search without them
NO_MARKS = np.empty(0, dtype=np.float32)
NO_AIMS = np.zeros((3, 1))


@njit(cache=True, nogil=True)
def plain(stride, n_moves, corner_cutting, geometric, unknown, lethal, mode, virtual_start, kind, wt, wo):
    """Whether a search may run on a plain variant (:func:`_compiled`) of the kernel."""
    return (mode == BOTH and stride == 1 and n_moves == 8 and corner_cutting and not virtual_start
            and unknown == np.inf and lethal == np.inf and wt == 0.5 and wo == 0.5
            and kind == (OCTILE if geometric else CHEBYSHEV))


@njit(cache=True, nogil=True)
def drive(cost, stride, height, width, n_moves, corner_cutting, geometric, unknown, lethal,
          mode, start, goal, virtual_start, start_term, first, gen, rec, blocks, hnode, hkey, heads, info,
          kind, h_scale, wt, wo, slack, best, budget, delta, marks, aims):
    """A plan's one call per chunk of ``budget`` expansions (arguments one by one: numba types
    arrays passed alone fastest; ``marks`` / ``aims``: landmarks, or :data:`NO_MARKS` / :data:`NO_AIMS`). ``first``: open the sides first (:func:`planner.seeding.seed`; with buckets,
    ``delta`` > 0, emptying ``heads`` and the pool). Runs
    :func:`search`; returns the path, ``[K, 2]`` (row, col) cells ([0, 2] while not found; the
    cost in ``best[0]``), and the open lists' arrays (grown if they filled up). A backward
    search with a watched start answers that start (:func:`planner.field_walk.field_answer`)."""
    rules = (cost, stride, height, width, n_moves, corner_cutting, geometric, unknown, lethal)
    if first:
        heads[:] = -1
        info[0, SLOTS] = -1
        info[1, SLOTS] = 0
        if mode != BACKWARD:
            seed(rules, True, 0, start, goal, start_term, virtual_start, gen, rec, blocks, hnode, hkey, heads, info,
                 kind, h_scale, wt, wo, delta, marks, aims)
        if mode != FORWARD:
            seed(rules, False, 1 if mode == BOTH else 0, start, goal, start_term, virtual_start, gen, rec, blocks,
                 hnode, hkey, heads, info, kind, h_scale, wt, wo, delta, marks, aims)
    spent = info[0, EXPANDED] + info[1, EXPANDED]
    simple = plain(stride, n_moves, corner_cutting, geometric, unknown, lethal, mode, virtual_start, kind, wt, wo)
    while True:
        left = budget - (info[0, EXPANDED] + info[1, EXPANDED] - spent)
        # both sides in this thread: no ``shared`` slots read (``best`` stands in)
        if marks.size > 0:
            marked_search(rules, mode, start, goal, virtual_start, gen, rec, blocks, hnode, hkey, heads, info, kind,
                          h_scale, wt, wo, slack, best, left, delta, marks, aims, -1, best)
        elif simple and geometric:
            plain_cost_distance(rules, mode, start, goal, virtual_start, gen, rec, blocks, hnode, hkey, heads, info,
                                kind, h_scale, wt, wo, slack, best, left, delta, marks, aims, -1, best)
        elif simple:
            plain_cell_sum(rules, mode, start, goal, virtual_start, gen, rec, blocks, hnode, hkey, heads, info,
                           kind, h_scale, wt, wo, slack, best, left, delta, marks, aims, -1, best)
        else:
            search(rules, mode, start, goal, virtual_start, gen, rec, blocks, hnode, hkey, heads, info, kind,
                   h_scale, wt, wo, slack, best, left, delta, marks, aims, -1, best)
        if info[0, STATUS] != FULL:
            break
        if delta > 0.0:
            hnode, hkey = slots_grown(hnode, hkey, info[1, SLOTS])
        else:
            hnode, hkey = grown(hnode, hkey, info[0, SIZE], info[1, SIZE])
    if mode == BACKWARD:
        return field_answer(rec, info, gen, width, start, goal, start_term, virtual_start, best), hnode, hkey
    if info[0, STATUS] != FOUND:
        return cells_of(np.empty(0, dtype=np.int64), width), hnode, hkey
    if mode == FORWARD:
        best[0] = label_of(rec[goal])
        return cells_of(chain_to(rec, width, goal, start, virtual_start), width), hnode, hkey
    path = met_path(rec, height * width, width, np.int64(best[1]), best[2] == 1, start, goal, virtual_start)
    return cells_of(path, width), hnode, hkey
