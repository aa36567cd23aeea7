"""bench/stuck_paths.py: the chance-constrained plan of bench/paths.py refuses an infeasible
pair instead of crossing the likely-stuck cells, and its figures count refusals apart."""

from __future__ import annotations

import numpy as np
import pytest

from bench.stuck_paths import P_MAX, ConstrainedRecords, plan_constrained


def wall() -> tuple[np.ndarray, np.ndarray]:
    """Unit costs and a column (col 3) of P(stuck) 0.9 with one gap (row 4) of 0.1."""
    costs = np.ones((5, 7))
    p_stuck = np.full(costs.shape, 0.1)
    p_stuck[:4, 3] = 0.9
    return costs, p_stuck


def test_the_constrained_plan_goes_round_or_is_refused():
    costs, p_stuck = wall()
    cells = plan_constrained(costs, p_stuck, (0, 0), (0, 6), "cost_distance")
    assert cells is not None and all(p_stuck[r, c] <= P_MAX for r, c in cells) and (4, 3) in map(tuple, cells)
    p_stuck[4, 3] = 0.9                                             # the gap closed: infeasible
    assert plan_constrained(costs, p_stuck, (0, 0), (0, 6), "cost_distance") is None
    oriented = plan_constrained(np.broadcast_to(costs, (8, *costs.shape)), wall()[1], (0, 0), (0, 6), "cost_distance")
    np.testing.assert_array_equal(oriented, cells)               # a heading-free P on an oriented costmap
    # a map-frame cost model's [1, H, W] costmap under an oriented P (a robot-frame classifier's)
    single = plan_constrained(costs[None], np.broadcast_to(wall()[1], (8, *costs.shape)), (0, 0), (0, 6),
                              "cost_distance")
    np.testing.assert_array_equal(single, cells)


def stuck_cell_paths() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unit truth on :func:`wall`'s grid, a stuck cell (1, 3) in every bin, a straight path along
    row 0 and one through the stuck cell."""
    truth = np.ones((8, *wall()[0].shape))
    stuck = np.zeros(truth.shape, dtype=bool)
    stuck[:, 1, 3] = True
    straight = np.array([[0, c] for c in range(7)])
    through = np.array([[0, 0], [1, 1], [1, 2], [1, 3], [1, 4], [1, 5], [0, 6]])
    return truth, stuck, straight, through


def test_refused_pairs_are_counted_apart():
    truth, stuck, straight, through = stuck_cell_paths()
    records = ConstrainedRecords()
    case = ("scarab2", "velocity")
    records.add(case, through, truth, stuck, straight, straight, "cost_distance")   # planned, stuck
    records.add(case, None, truth, stuck, through, straight, "cost_distance")       # refused, oracle stuck
    records.add(case, None, truth, stuck, straight, straight, "cost_distance")      # refused, oracle not
    figures = records.figures()
    assert figures["pairs"] == 3 and figures["refused"] == 2 and figures["refused_where_oracle_stuck"] == 1
    assert figures["refused_fraction"] == pytest.approx(2 / 3) and figures["stuck_fraction"] == 1.0
    assert figures["regret_median"] > 0 and figures["learned_regret_median_same_pairs"] == 0.0


def test_p_max_is_the_one_with_the_fewest_wrong_refusals_and_stuck_paths():
    from bench.p_max_choice import connected_without_stuck, pick
    from bench.stuck_paths import P_MAX_GRID

    stuck = np.zeros((8, 5, 7), dtype=bool)
    stuck[:, :4, 3] = True                                          # a wall with a gap at row 4
    assert connected_without_stuck(stuck, (0, 0), (0, 6))
    stuck[:, 4, 3] = True
    assert not connected_without_stuck(stuck, (0, 0), (0, 6))
    stuck[:, 4, 3] = False
    stuck[2, 4, 3] = True                 # stuck heading one way only (bin 2: along +y): still crossable along x
    assert connected_without_stuck(stuck, (0, 0), (0, 6))
    # low p_max: more wrong refusals; high: more stuck paths; the fewest failures of both wins
    counts = {p: {"wrong_refusals": max(0, 4 - 2 * k), "stuck": k} for k, p in enumerate(P_MAX_GRID)}
    assert pick(counts) == P_MAX_GRID[2]                            # 0 + 2 failures, against 4 + 0 and 3 + 1
    counts = {p: {"wrong_refusals": 0, "stuck": 2 if p < 0.9 else 1} for p in P_MAX_GRID}
    assert pick(counts) == 0.95                                     # ties: the largest, the least constraint


def test_the_priced_plan_pays_to_go_round_likely_stuck_cells():
    from bench.stuck_paths import failure_lambda

    costs, p_stuck = wall()
    straight = plan_constrained(costs, p_stuck, (0, 0), (0, 6), "cost_distance", p_max=None)
    assert (0, 3) in map(tuple, straight)                           # no price: straight through the wall
    assert failure_lambda(costs, 2.0) == 2.0                        # the factor times the costmap's median
    priced = plan_constrained(costs, p_stuck, (0, 0), (0, 6), "cost_distance", p_max=None,
                              failure_cost=failure_lambda(costs, 2.0))
    assert (4, 3) in map(tuple, priced)         # λ·0.9/0.1 = 18 per wall cell: the gap is cheaper
    assert not any(p_stuck[r, c] > 0.5 for r, c in priced)
    p_stuck[:, 3] = 1.0                                             # P = 1 everywhere on col 3: blocked
    assert plan_constrained(costs, p_stuck, (0, 0), (0, 6), "cost_distance", p_max=None, failure_cost=1.0) is None


def test_the_priced_entry_merges_under_its_own_name():
    from bench.stuck_paths import PRICED

    costs, _ = wall()
    truth = np.ones((8, *costs.shape))
    stuck = np.zeros(truth.shape, dtype=bool)
    straight = np.array([[0, c] for c in range(7)])
    case = ("scarab2", "difference")
    constrained, priced = ConstrainedRecords(), ConstrainedRecords({"scarab2": 3.0}, name=PRICED, option="failure_factor")
    for records in (constrained, priced):
        records.add(case, straight, truth, stuck, straight, straight, "cost_distance")
    result = {"stuck_fraction": {}, "regret_median": {}, "regret_p90": {},
              "cases": [{"robot": "scarab2", "cost": "difference", "stuck_fraction": {}, "regret_median": {},
                         "regret_p90": {}}]}
    constrained.merge_into(result)
    priced.merge_into(result)
    assert set(result["refused_fraction"]) == {"learned_pmax", PRICED} == set(result["cases"][0]["refused_fraction"])
    assert result[PRICED]["failure_factor"] == {"scarab2": 3.0}
    assert result["learned_pmax"]["p_max"] == {"scarab2": P_MAX}


def test_the_lambda_factor_is_the_fewest_stuck_within_the_regret_budget():
    from bench.lambda_choice import FACTOR_GRID, REGRET_BUDGET, pick, summarise

    outcomes = {f: {"regret": [0.0, 0.0, f / 1000], "stuck": [k < 3, False, False]} for k, f in enumerate(FACTOR_GRID)}
    outcomes[FACTOR_GRID[-1]] = {"regret": [0.05, 0.05, None], "stuck": [False, False, True]}   # over budget, one refused
    counts = summarise(outcomes)
    assert counts[FACTOR_GRID[-1]] == {"pairs": 3, "refused": 1, "stuck": 1, "regret_median": 0.05}
    assert counts[FACTOR_GRID[-1]]["regret_median"] > REGRET_BUDGET
    assert pick(counts) == FACTOR_GRID[3]                           # stuck 0 from factor 3 on; ties: the smallest
    assert pick({f: {"stuck": 0, "regret_median": None} for f in FACTOR_GRID}) == 0.0


def test_a_layer_of_more_heading_bins_is_read_on_the_costmap_s():
    costs, p_stuck = wall()
    sixteen = np.broadcast_to(p_stuck, (16, *costs.shape)).copy()
    sixteen[1::2] = 0.0                    # the odd bins, between the 8 bins' centres: never read
    cells = plan_constrained(np.broadcast_to(costs, (8, *costs.shape)), sixteen, (0, 0), (0, 6), "cost_distance")
    np.testing.assert_array_equal(cells, plan_constrained(costs, p_stuck, (0, 0), (0, 6), "cost_distance"))


def test_each_training_terrain_is_scored_by_a_classifier_that_never_saw_its_run(monkeypatch):
    import bench.p_max_choice as choice

    fitted: dict[str, list] = {}

    def fake_classifier(settings, robot, runs_of, cache, log, part=""):
        fitted[part] = runs_of()
        return part, None

    monkeypatch.setattr(choice, "cached_classifier", fake_classifier)
    runs, seeds = list(range(20)), [100 + i for i in range(20)]       # run i on terrain seed 100 + i
    scored = list(choice.cross_fitted_classifiers(None, "scarab2", runs, seeds))
    assert sorted(seed for _, seed in scored) == seeds                # every training terrain once
    assert len(fitted) == choice.FOLDS >= 4
    for part, seed in scored:
        assert seed - 100 not in fitted[part]                         # its own run left out
        assert len(fitted[part]) == len(runs) - len(runs) // choice.FOLDS   # the rest: most of the data


def test_records_of_two_terrains_extend_to_those_of_both():
    truth, stuck, straight, through = stuck_cell_paths()
    case = ("scarab2", "velocity")
    both, first, second = ConstrainedRecords(), ConstrainedRecords(), ConstrainedRecords()
    for records, cells, oracle in ((first, through, straight), (second, None, through)):
        records.add(case, cells, truth, stuck, oracle, straight, "cost_distance")
        both.add(case, cells, truth, stuck, oracle, straight, "cost_distance")
    first.extend(second)
    assert first.figures() == both.figures() and first.figures()["pairs"] == 2
