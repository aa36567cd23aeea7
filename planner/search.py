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

Search state (:class:`planner.buffers.SearchState`) is lazy: an entry of ``g``/``step`` is
valid only where the upper half of ``pos`` is the search's generation ``gen``, so a state is
reused across calls without clearing it. A state holds one or two *sides* of ``n`` cells each
(side 1 at offset ``n``: a bidirectional search's backward half). The lower half of ``pos[v]``
is v's slot in its side's open list, or ``CLOSED_SLOT`` once expanded; ``step[v]`` the move by which v was labelled (``ORIGIN`` at the search's origin,
``FROM_START + k`` for a cell labelled by the virtual start's move k). Each open list is a
d-ary min-heap with decrease-key (at most one entry per cell).

A *forward* search labels paths from the start (``g`` = cost so far, start term included); a
*backward* one labels paths to the goal over the reversed moves (``g`` = cost to go, no start
term): the goal's cost-to-go field (:mod:`planner.fields`) is a backward search run to the end.
Keys are ``g + wt·h(v, target) − wo·h(v, origin)`` with ``h`` = ``h_scale`` × the heuristic
distance: Dijkstra (0, 0), A* (1, 0), bidirectional A* with the average potential (½, ½) —
for which the searches stop once ``top_forward + top_backward ≥ μ``, μ the best path met.

The kernel is resumable: it stops after ``budget`` expansions with status ``RUNNING`` and
continues when called again on the same state (the caller checks the clock in between). It is
one loop with the expansion written out in it: numba inlines helpers that take arrays only at a
reference count per call, which measured twice as slow.
"""

from __future__ import annotations

import numpy as np
from numba import njit

CLOSED_SLOT = 0xFFFFFFFF
ORIGIN = -1
FROM_START = 8

# info[side, ·] slots of a SearchState; the status is info[0, STATUS]
SIZE, EXPANDED, STATUS = 0, 1, 2
RUNNING, FOUND, EXHAUSTED, STOPPED = 0, 1, 2, 3

# search modes: from the start to the goal; from the goal over the reversed moves (a cost-to-go
# field, side 0); both at once (side 0 forward, side 1 backward)
FORWARD, BACKWARD, BOTH = 0, 1, 2

# A bidirectional search stops once its two next keys add up to the best path met, less this
# relative margin: the heuristic is shrunk by 1e-12 against rounding (planner.problem), so on a
# plateau of equal keys (open terrain) the keys' sum would stay a hair below μ for ever.
STOP_MARGIN = 1.0 - 4e-12

# heuristic distance kinds
MANHATTAN, CHEBYSHEV, OCTILE = 0, 1, 2

SQRT2 = np.sqrt(2.0)

# Children per heap node: the open list stays small (about the search front), so a wide heap
# has few levels and its children side by side in memory (bench: 4 measured best, see
# docs/performance.md).
ARITY = 8

@njit(cache=True, nogil=True)
def moves():
    """(row steps, column steps, lengths) of the 8 moves, as arrays local to a kernel (a global
    array read in a loop costs a reference count per read)."""
    return (np.array([-1, 1, 0, 0, -1, -1, 1, 1]), np.array([0, 0, -1, 1, -1, 1, -1, 1]),
            np.array([1.0, 1.0, 1.0, 1.0, SQRT2, SQRT2, SQRT2, SQRT2]))


@njit(cache=True, nogil=True, inline="always")
def entry(value, unknown, lethal):
    """A costmap entry after the unknown and lethal rules (inf: blocked). Selects, not
    branches: unknown and lethal cells can lie anywhere."""
    x = np.float64(value)
    x = unknown if np.isnan(x) else x
    return np.inf if x >= lethal else x


@njit(cache=True, nogil=True, inline="always")
def distance(dr, dc, kind):
    """Heuristic distance of a cell ``dr`` rows and ``dc`` columns (both >= 0) away."""
    if kind == MANHATTAN:
        return np.float64(dr + dc)
    lo = min(dr, dc)
    hi = max(dr, dc)
    if kind == CHEBYSHEV:
        return np.float64(hi)
    return hi + (SQRT2 - 1.0) * lo


@njit(cache=True, nogil=True, inline="always")
def _potential(row, col, tr, tc, orow, ocol, kind, h_scale, wt, wo):
    key = 0.0
    if wt != 0.0:
        key += wt * h_scale * distance(abs(row - tr), abs(col - tc), kind)
    if wo != 0.0:
        key -= wo * h_scale * distance(abs(row - orow), abs(col - ocol), kind)
    return key


# --- the open lists (side ``base``: offset 0 or n) -----------------------------------------------
# ``pos[v]`` = ``tag | slot`` with ``tag = gen << 32``: v is labelled in this search iff its
# upper half is ``gen``; the lower half is its heap slot, or CLOSED_SLOT once expanded.

@njit(cache=True, nogil=True, inline="always")
def _sift_up(hnode, hkey, pos, base, tag, slot, node, key):
    """Place ``node`` with ``key`` at ``slot`` or above (insert, or decrease-key)."""
    while slot > 0:
        parent = (slot - 1) // ARITY
        parent_key = hkey[base + parent]
        if parent_key <= key:
            break
        moved = hnode[base + parent]
        hnode[base + slot] = moved
        hkey[base + slot] = parent_key
        pos[base + moved] = tag | slot
        slot = parent
    hnode[base + slot] = node
    hkey[base + slot] = key
    pos[base + node] = tag | slot


@njit(cache=True, nogil=True, inline="always")
def _pop(hnode, hkey, pos, base, tag, size):
    """Remove the minimum, mark it closed; returns it and the new size."""
    top = hnode[base]
    pos[base + top] = tag | CLOSED_SLOT
    size -= 1
    if size > 0:
        node = hnode[base + size]
        key = hkey[base + size]
        slot = 0
        while True:
            first = ARITY * slot + 1
            if first >= size:
                break
            best = first
            best_key = hkey[base + first]
            for child in range(first + 1, min(first + ARITY, size)):
                child_key = hkey[base + child]
                if child_key < best_key:
                    best_key = child_key
                    best = child
            if key <= best_key:
                break
            moved = hnode[base + best]
            hnode[base + slot] = moved
            hkey[base + slot] = best_key
            pos[base + moved] = tag | slot
            slot = best
        hnode[base + slot] = node
        hkey[base + slot] = key
        pos[base + node] = tag | slot
    return top, size


@njit(cache=True, nogil=True)
def labelled(pos, at, gen):
    """Whether entry ``at`` of a state carries a label of search ``gen``."""
    return (pos[at] >> 32) == gen


@njit(cache=True, nogil=True)
def first_move(cost, stride, width, corner_cutting, unknown, lethal, move_dr, move_dc, start, k):
    """What the virtual start's move k costs (oriented cell_sum): ``c_k[s] + c_k[v]``, v the cell
    it enters (in the map: the caller checks), or inf when the move is blocked."""
    sr = start // width
    sc = start - sr * width
    if k >= 4 and not corner_cutting:
        if (np.isinf(entry(cost[((sr + move_dr[k]) * width + sc) * stride + k], unknown, lethal))
                or np.isinf(entry(cost[(sr * width + sc + move_dc[k]) * stride + k], unknown, lethal))):
            return np.inf
    v = (sr + move_dr[k]) * width + sc + move_dc[k]
    return (entry(cost[start * stride + (k & (stride - 1))], unknown, lethal)
            + entry(cost[v * stride + (k & (stride - 1))], unknown, lethal))


# --- seeding and searching ---------------------------------------------------------------------

@njit(cache=True, nogil=True)
def seed(rules, forward, base, start, goal, start_term, virtual_start, gen, state, kind, h_scale,
         wt, wo):
    """Open one side: forward at the start (labelled ``start_term``; with a virtual start —
    oriented cell_sum — every first move k instead, the cell v it enters labelled
    ``c_k[s] + c_k[v]`` with step ``FROM_START + k``, s itself unlabelled), or backward at the
    goal (cost to go 0). ``base`` is the side's offset; keys as in the module docstring."""
    cost, stride, height, width, n_moves, corner_cutting, _, unknown, lethal = rules
    g, pos, step, hnode, hkey, info = state
    move_dr, move_dc, _ = moves()
    tag = np.int64(gen) << 32
    side = 0 if base == 0 else 1
    sr = start // width
    sc = start - sr * width
    tr = goal // width
    tc = goal - tr * width
    if not forward or not virtual_start:
        origin, label = (start, start_term) if forward else (goal, 0.0)
        orow, ocol = (sr, sc) if forward else (tr, tc)
        key = label + _potential(orow, ocol, tr if forward else sr, tc if forward else sc,
                                 orow, ocol, kind, h_scale, wt, wo)
        g[base + origin] = label
        step[base + origin] = ORIGIN
        _sift_up(hnode, hkey, pos, base, tag, 0, origin, key)
        info[side, SIZE] = 1
        return
    size = 0
    for k in range(n_moves):
        nr = sr + move_dr[k]
        nc = sc + move_dc[k]
        if nr < 0 or nr >= height or nc < 0 or nc >= width:
            continue
        v = nr * width + nc
        new_g = first_move(cost, stride, width, corner_cutting, unknown, lethal, move_dr, move_dc, start, k)
        if not new_g < np.inf or ((pos[base + v] >> 32) == gen and not new_g < g[base + v]):
            continue
        g[base + v] = new_g
        step[base + v] = FROM_START + k
        key = new_g + _potential(nr, nc, tr, tc, sr, sc, kind, h_scale, wt, wo)
        if (pos[base + v] >> 32) == gen:
            _sift_up(hnode, hkey, pos, base, tag, pos[base + v] & CLOSED_SLOT, v, key)
        else:
            _sift_up(hnode, hkey, pos, base, tag, size, v, key)
            size += 1
    info[side, SIZE] = size


@njit(cache=True, nogil=True)
def search(rules, mode, start, goal, virtual_start, gen, state, kind, h_scale, wt, wo, slack, best, budget):
    """Expand up to ``budget`` cells (status in ``info[0, STATUS]``).

    ``FORWARD``: side 0 from the start, FOUND when the goal is expanded. ``BACKWARD``: side 0
    from the goal; ``start`` is a watched start (-1: none, run to EXHAUSTED), STOPPED once its
    answer is final — the start expanded or, with a virtual start, the next key (a cost to go)
    reaching ``best[0]``. ``BOTH``: side 0 forward, side 1 backward, the side with the lower
    next key expanded, FOUND once ``top_0 + top_1 ≥ μ`` or a side runs dry with a path met
    (EXHAUSTED without one). ``best`` [3] = (μ, cell, kind) records the best path met: kind 0,
    through ``cell`` (forward chain to it, backward chain from it); kind 1, the virtual
    start's move into ``cell`` then its backward chain. Keys: ``g + wt·h(target) − wo·h(origin)``
    forward, the same with start and goal swapped backward."""
    cost, stride, height, width, n_moves, corner_cutting, geometric, unknown, lethal = rules
    g, pos, step, hnode, hkey, info = state
    move_dr, move_dc, move_length = moves()
    offset = move_dr * width + move_dc
    tag = np.int64(gen) << 32
    n = height * width
    sr = start // width
    sc = start - sr * width
    tr = goal // width
    tc = goal - tr * width
    size_0 = info[0, SIZE]
    size_1 = info[1, SIZE] if mode == BOTH else 0
    if mode == BOTH and info[0, EXPANDED] + info[1, EXPANDED] == 0 and (pos[goal] >> 32) == gen:
        if g[goal] < best[0]:  # a virtual start's first move reached the goal
            best[0] = g[goal]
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
                        and pos[v] == (tag | CLOSED_SLOT)):
                    through = first_move(cost, stride, width, corner_cutting, unknown, lethal, move_dr,
                                         move_dc, start, k) + g[v]
                    if through < best[0]:
                        best[0] = through
                        best[1] = v
                        best[2] = 1
        elif pos[start] == (tag | CLOSED_SLOT):
            done = budget
            status = STOPPED
    while done < budget:
        side = 0
        if mode == BOTH:
            if size_0 == 0 or size_1 == 0:
                status = FOUND if best[0] < np.inf else EXHAUSTED
                break
            if hkey[0] + hkey[n] >= best[0] * STOP_MARGIN:
                status = FOUND
                break
            # stay on a side until its next key leads the other's by ``slack``: the two sides
            # then run in long stretches (each side's own branches predictable), not alternating
            if side_now == 0 and hkey[0] > hkey[n] + slack:
                side_now = 1
            elif side_now == 1 and hkey[n] > hkey[0] + slack:
                side_now = 0
            side = side_now
        elif size_0 == 0:
            status = EXHAUSTED
            break
        elif watch_virtual and hkey[0] >= best[0]:
            status = STOPPED
            break
        base = side * n
        forward = mode == FORWARD or (mode == BOTH and side == 0)
        size = size_0 if side == 0 else size_1
        u, size = _pop(hnode, hkey, pos, base, tag, size)
        info[side, EXPANDED] += 1
        done += 1
        if mode == FORWARD and u == goal:
            size_0 = size
            status = FOUND
            break
        ur = u // width
        uc = u - ur * width
        interior = 0 < ur < height - 1 and 0 < uc < width - 1  # no move leaves the map
        gu = g[base + u]
        sign = 1 if forward else -1
        aim_r, aim_c, from_r, from_c = (tr, tc, sr, sc) if forward else (sr, sc, tr, tc)
        for k in range(n_moves):
            nr = ur + sign * move_dr[k]
            nc = uc + sign * move_dc[k]
            if not interior and (nr < 0 or nr >= height or nc < 0 or nc >= width):
                continue
            v = u + sign * offset[k]
            at = base + v
            meta = pos[at]
            seen = (meta >> 32) == gen
            # expanded: it holds its optimum (rounding-level offers under A* too); but a move
            # into u from the start still makes the virtual start's candidate
            closed = seen and (meta & CLOSED_SLOT) == CLOSED_SLOT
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
            new_g = gu + w
            if into_from_start:
                through = entry(cost[start * stride + (k & (stride - 1))], unknown, lethal) + new_g
                if through < best[0]:  # the virtual start's move k into u, start term included
                    best[0] = through
                    best[1] = u
                    best[2] = 1
            if closed or (seen and not new_g < g[at]):
                continue
            g[at] = new_g
            step[at] = k
            key = new_g + _potential(nr, nc, aim_r, aim_c, from_r, from_c, kind, h_scale, wt, wo)
            if seen:
                _sift_up(hnode, hkey, pos, base, tag, meta & CLOSED_SLOT, v, key)
            else:
                _sift_up(hnode, hkey, pos, base, tag, size, v, key)
                size += 1
            if mode == BOTH and (pos[n - base + v] >> 32) == gen:
                through = new_g + g[n - base + v]
                if through < best[0]:
                    best[0] = through
                    best[1] = v
                    best[2] = 0
        if side == 0:
            size_0 = size
        else:
            size_1 = size
        if mode == BACKWARD and not virtual_start and u == start:
            status = STOPPED
            break
    info[0, SIZE] = size_0
    if mode == BOTH:
        info[1, SIZE] = size_1
    info[0, STATUS] = status


@njit(cache=True, nogil=True)
def drive(cost, stride, height, width, n_moves, corner_cutting, geometric, unknown, lethal,
          mode, start, goal, virtual_start, start_term, first, gen, g, pos, step, hnode, hkey, info,
          kind, h_scale, wt, wo, slack, best, budget):
    """A plan's one call per chunk of ``budget`` expansions (arguments one by one: numba types
    arrays passed alone fastest). ``first``: open the sides first (:func:`seed`). Runs
    :func:`search`; once FOUND, ``best[0]`` is the path's cost and the path is returned as
    ``[K, 2]`` (row, col) cells (forward and bidirectional modes; else, and while not found,
    ``[0, 2]``)."""
    rules = (cost, stride, height, width, n_moves, corner_cutting, geometric, unknown, lethal)
    state = (g, pos, step, hnode, hkey, info)
    n = height * width
    if first:
        if mode != BACKWARD:
            seed(rules, True, 0, start, goal, start_term, virtual_start, gen, state, kind, h_scale, wt, wo)
        if mode != FORWARD:
            seed(rules, False, n if mode == BOTH else 0, start, goal, start_term, virtual_start, gen,
                 state, kind, h_scale, wt, wo)
    search(rules, mode, start, goal, virtual_start, gen, state, kind, h_scale, wt, wo, slack, best, budget)
    if mode == BACKWARD:
        return _field_answer(g, pos, step, info, np.int64(gen) << 32, width, start, start_term,
                             virtual_start, best)
    if info[0, STATUS] != FOUND:
        return cells_of(np.empty(0, dtype=np.int64), width)
    if mode == FORWARD:
        best[0] = g[goal]
        return cells_of(chain_to(step, width, goal, start), width)
    cell = np.int64(best[1])
    if best[2] == 1:  # the virtual start's first move into cell, then the backward chain
        before = np.array([start])
    else:
        before = chain_to(step, width, cell, start)[:-1]
    after = chain_from(step[n:], width, cell)
    path = np.empty(before.size + after.size, dtype=np.int64)
    path[:before.size] = before
    path[before.size:] = after
    return cells_of(path, width)


@njit(cache=True, nogil=True)
def walk(cost, stride, height, width, n_moves, corner_cutting, unknown, lethal, costs, steps, start,
         start_term, virtual_start, best):
    """The path from ``start`` down a complete cost-to-go field (``costs`` to go, inf where
    unreachable, and ``steps``: each cell's first move); ``best[0]`` its cost (inf: no path).
    With a virtual start, the best first move k (``c_k[s] + c_k[v]`` + v's cost to go)."""
    move_dr, move_dc, _ = moves()
    if not virtual_start:
        if not costs[start] < np.inf:
            return cells_of(np.empty(0, dtype=np.int64), width)
        best[0] = start_term + costs[start]
        return cells_of(chain_from(steps, width, start), width)
    sr = start // width
    sc = start - sr * width
    for k in range(n_moves):
        if not (0 <= sr + move_dr[k] < height and 0 <= sc + move_dc[k] < width):
            continue
        v = start + move_dr[k] * width + move_dc[k]
        through = first_move(cost, stride, width, corner_cutting, unknown, lethal, move_dr, move_dc, start, k) + costs[v]
        if through < best[0]:
            best[0] = through
            best[1] = v
    if not best[0] < np.inf:
        return cells_of(np.empty(0, dtype=np.int64), width)
    after = chain_from(steps, width, np.int64(best[1]))
    path = np.empty(after.size + 1, dtype=np.int64)
    path[0] = start
    path[1:] = after
    return cells_of(path, width)


@njit(cache=True, nogil=True)
def _field_answer(g, pos, step, info, tag, width, start, start_term, virtual_start, best):
    """A watched start's answer from a backward search (a cost-to-go field) that has STOPPED or
    run dry: FOUND with ``best[0]`` its cost and the path returned, or EXHAUSTED (no path); a
    field still RUNNING (out of budget) answers nothing yet."""
    status = info[0, STATUS]
    empty = cells_of(np.empty(0, dtype=np.int64), width)
    if status == RUNNING:
        return empty
    if virtual_start:
        if not best[0] < np.inf:
            info[0, STATUS] = EXHAUSTED
            return empty
        after = chain_from(step, width, np.int64(best[1]))
        path = np.empty(after.size + 1, dtype=np.int64)
        path[0] = start
        path[1:] = after
        info[0, STATUS] = FOUND
        return cells_of(path, width)
    if pos[start] != (tag | CLOSED_SLOT):
        info[0, STATUS] = EXHAUSTED
        return empty
    best[0] = start_term + g[start]
    info[0, STATUS] = FOUND
    return cells_of(chain_from(step, width, start), width)


@njit(cache=True, nogil=True)
def cells_of(flat, width):
    """``[K, 2]`` int64 (row, col) of flat cell indices."""
    out = np.empty((flat.size, 2), dtype=np.int64)
    for i in range(flat.size):
        out[i, 0] = flat[i] // width
        out[i, 1] = flat[i] - out[i, 0] * width
    return out


# --- paths ---------------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def chain_to(step, width, cell, start):
    """Flat cells from the origin of a forward search to ``cell``, following ``step`` back."""
    move_dr, move_dc, _ = moves()
    count = 1
    node = cell
    while True:
        k = step[node]
        if k == ORIGIN:
            break
        count += 1
        if k >= FROM_START:
            break
        node -= move_dr[k] * width + move_dc[k]
    out = np.empty(count, dtype=np.int64)
    node = cell
    for i in range(count - 1, -1, -1):
        out[i] = node
        if i:
            k = step[node]
            node = start if k >= FROM_START else node - (move_dr[k] * width + move_dc[k])
    return out


@njit(cache=True, nogil=True)
def chain_from(step, width, cell):
    """Flat cells from ``cell`` to the origin of a backward search (the goal), along ``step``
    (the side's own slice of a state's ``step``)."""
    move_dr, move_dc, _ = moves()
    count = 1
    node = cell
    while step[node] != ORIGIN:
        k = step[node]
        node += move_dr[k] * width + move_dc[k]
        count += 1
    out = np.empty(count, dtype=np.int64)
    node = cell
    for i in range(count):
        out[i] = node
        if i < count - 1:
            k = step[node]
            node += move_dr[k] * width + move_dc[k]
    return out
