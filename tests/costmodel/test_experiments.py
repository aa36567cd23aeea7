"""Experiments: scenario draws, the training plan, aggregation, and a quick protocol end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from tests.testkit.synthetic import synthetic_run

import costmodel
from app.cli.main import main
from costmodel.experiments.baseline import constant_baseline
from costmodel.experiments.outcomes import Outcome
from costmodel.experiments.training_plan import Case, plan_trainings
from costmodel.experiments.protocols import SMOKE, ModelSpec, get_protocol
from costmodel.experiments.scenarios import draw_scenarios, terrain_of_file
from costmodel.experiments.tables import excess, max_excess, mean_std, summary
from costmodel.learn.transfer import Selection

VARIANTS = {"direct", "t0", "t4", "t8", "auto"}
COLUMNS = VARIANTS | {"mean"}


def fake_pools(protocol, cache: Path) -> dict[str, list[Path]]:
    """File names of the pools (drawing and planning never open them)."""
    return {name: [cache / "pools" / name / f"run_{i:03d}.h5" for i in range(spec.runs)]
            for name, spec in protocol.pools.items()}


def test_scenarios_are_seeded_and_roles_of_one_pool_never_share_a_run(tmp_path):
    protocol = get_protocol("table1")
    pools = fake_pools(protocol, tmp_path)
    scenarios = draw_scenarios(protocol, pools)
    assert len(scenarios) == 5 and scenarios == draw_scenarios(protocol, pools)
    for scenario in scenarios:
        drawn = [path for role in ("test", "teacher", "student") for path in scenario.runs[role]]
        assert [len(scenario.runs[r]) for r in ("test", "teacher", "student")] == [5, 12, 5]
        assert len(set(drawn)) == len(drawn)
    assert scenarios[0].runs["test"] != scenarios[1].runs["test"]
    # Table 2 and the efficiency curve reuse Table 1's draws (efficiency adds student runs after them)
    again = draw_scenarios(get_protocol("efficiency"), pools)
    for first, second in zip(scenarios, again):
        assert all(first.runs[role] == second.runs[role] for role in ("test", "teacher", "student"))
        assert not set(second.runs["student_extra"]) & set(drawn_of(first))


def test_pioneer_test_runs_are_on_heightmaps_no_student_run_drove(tmp_path):
    protocol = get_protocol("pioneer")
    pools = {name: [tmp_path / name / f"run_{i:03d}.h5" for i in range(spec.runs)]
             for name, spec in protocol.pools.items() if name != "pioneer"}
    pools["pioneer"] = [tmp_path / f"{name}_training_{i}.h5" for name in
                        ("bars1", "bumps2", "slope_rocks1", "steps1", "holes1") for i in range(8)]
    for scenario in draw_scenarios(protocol, pools):
        students = {terrain_of_file(p) for p in scenario.runs["student"]}
        assert len(scenario.runs["test"]) == 10 and not students & {terrain_of_file(p) for p in scenario.runs["test"]}
    assert terrain_of_file(Path("slope_rocks1_training_3.h5")) == "slope_rocks1"


def drawn_of(scenario) -> list[Path]:
    return [path for paths in scenario.runs.values() for path in paths]


def test_plan_shares_teachers_and_direct_models_between_rows(tmp_path):
    protocol = get_protocol("table1")
    scenarios = draw_scenarios(protocol, fake_pools(protocol, tmp_path))
    tasks, cases = plan_trainings(protocol, scenarios, tmp_path)
    assert len(cases) == 30
    per_scenario = len(tasks) / 5
    # 3 teachers, 3 direct models (one per student cost), 6 pairs x 3 transfers, and the same
    # student models on auto's two further cross-fitting folds
    assert per_scenario == 3 + (3 + 6 * 3) * 3
    first = [case for case in cases if case.scenario == 0]
    by_label = {case.row.label: case for case in first}
    assert by_label["c_d → c_s"].tasks["direct"] == by_label["c_v → c_s"].tasks["direct"]
    assert by_label["c_d → c_s"].teacher == by_label["c_d → c_v"].teacher
    transfer_task = tasks[by_label["c_d → c_s"].tasks["t4"]]
    assert transfer_task.deps == (by_label["c_d → c_s"].teacher,) and transfer_task.spec["variant"] == "t4"
    assert set(by_label["c_d → c_s"].tasks) == {f"{fold}{name}" for fold in ("", "fold1:", "fold2:")
                                                for name in ("direct", "t0", "t4", "t8")}
    assert [tasks[by_label["c_d → c_s"].tasks[f"fold{k}:t4"]].spec["fold"] for k in (1, 2)] == [1, 2]
    assert transfer_task.spec["recipe"]["patience"] == 20 and transfer_task.spec["recipe"]["loss"] == "mse"
    # the epochs study keeps fixed epochs
    table2_tasks, _ = plan_trainings(get_protocol("table2"), scenarios, tmp_path)
    assert {task.spec["recipe"]["patience"] for task in table2_tasks.values()} == {None}
    # efficiency at k = 5 is Table 1's setting: the same trainings, reused from the cache
    eff_tasks, eff_cases = plan_trainings(get_protocol("efficiency"), draw_scenarios(get_protocol("efficiency"),
                                                                        fake_pools(protocol, tmp_path)), tmp_path)
    k5 = next(c for c in eff_cases if c.scenario == 0 and c.row.label == "c_v → c_s" and c.row.student_count == 5)
    assert k5.tasks == by_label["c_v → c_s"].tasks


def selection(choice: str) -> Selection:
    return Selection(choice=choice, best_transfer="t8", prob_better=0.5, confidence=0.95, scores={}, split="",
                     validation_groups=2, validation_blocks=1, min_blocks=8)


def test_aggregation_mean_std_and_the_excess_of_auto_over_direct():
    protocol = get_protocol("table2", preset="quick")
    rows = protocol.rows
    found = [Outcome(Case(0, rows[0], {}, [], [], "k", {}), rmse={"direct": 2.0, "t0": 1.0, "t4": 1.5, "t8": 3.0, "auto": 2.1},
                     mape={}, selection=selection("t8")),
             Outcome(Case(0, rows[1], {}, [], [], "k", {}), rmse={"direct": 4.0, "t0": 3.0, "t4": 2.0, "t8": 5.0, "auto": 4.0},
                     mape={}, selection=selection("direct"))]
    assert mean_std([1.0, 3.0]) == [2.0, 1.0]
    assert excess(found[0]) == pytest.approx(0.05) and max_excess(found) == pytest.approx(0.05)
    line = summary(protocol, found)
    assert line["rmse"]["direct"] == [3.0, 1.0] and line["negative_transfer"] == 1
    assert set(line["groups"]) == {row.group for row in rows}


def scored_costs(model, runs) -> list[tuple[int, int, int, float]]:
    """(run, row, col, cost) of every pose ``model`` can score, found through ``score_cells``."""
    found = []
    for index, run in enumerate(runs):
        rows, cols = run.pose_cells()
        scored = np.isfinite(model.score_cells(run.map, rows, cols))
        found += [(index, r, c, y) for r, c, y in zip(rows[scored], cols[scored], run.cost("velocity")[scored])]
    return found


def test_constant_baseline_is_the_training_mean_scored_on_the_models_poses():
    student, test = [synthetic_run(1), synthetic_run(2)], [synthetic_run(3), synthetic_run(4)]
    spec = ModelSpec("scarab2", "velocity", ("elevation",), 8)
    model = costmodel.train(student, robot="scarab2", cost="velocity", channels=["elevation"], epochs=1, seed=0,
                            architecture_id="terrex-cnn-v1")   # a protocol's network (the spec's window 8)
    measured = np.array([y for *_, y in scored_costs(model, test)])
    per_pose = constant_baseline(student, test, spec, {"average_cells": False})
    level = np.mean([y for *_, y in scored_costs(model, student)])
    assert per_pose["n"] == costmodel.evaluate(model, test)["n"] == measured.size
    assert per_pose["level"] == pytest.approx(level, rel=1e-6)
    assert per_pose["rmse"] == pytest.approx(np.sqrt(np.mean((measured - level) ** 2)), rel=1e-6)
    assert per_pose["mape"] == pytest.approx(100 * np.mean(np.abs(measured - level) / measured), rel=1e-5)
    # with average_cells, a cell a run visited many times counts once, with its mean cost
    cells: dict[tuple, list[float]] = {}
    for run, r, c, y in scored_costs(model, student):
        cells.setdefault((run, r, c), []).append(y)
    by_cell = constant_baseline(student, test, spec, {"average_cells": True})
    assert by_cell["level"] == pytest.approx(np.mean([np.mean(v) for v in cells.values()]), rel=1e-6)
    assert by_cell["level"] != pytest.approx(level, rel=1e-4) and by_cell["n"] == per_pose["n"]
    # no constant beats the test runs' own mean: the baseline is at least their standard deviation
    assert per_pose["rmse"] >= measured.std() - 1e-9


def test_smoke_protocol_end_to_end_with_a_progress_bar_and_the_cache(tmp_path, capsys):
    # the smoke preset: every step of a protocol (pools, draws, teachers, transfers, auto's folds,
    # the table, figures, the cache, a reduced run) at the least training (costmodel.experiments.protocols)
    out, cache = tmp_path / "out", tmp_path / "cache"
    args = ["experiment", "table2", "--smoke", "--json", "--workers", "2", "--cache", str(cache), "--out", str(out)]
    assert main(args) == 0
    captured = capsys.readouterr()
    line = json.loads(captured.out.strip().splitlines()[-1])
    assert line["table"] == "table2" and line["scenarios"] == SMOKE.scenarios >= 2
    assert set(line["rmse"]) == COLUMNS and all(len(v) == 2 for v in line["rmse"].values())
    assert isinstance(line["auto_max_excess_over_direct"], float)
    assert "trainings" in captured.err                      # the tqdm bar
    table = (out / "TABLE.md").read_text()
    assert table.splitlines()[0].endswith("(smoke)") and "--smoke" in table
    assert "Direct thesis" in table and "3.76 (1.55)" in table and "c_v → c_s" in table
    for name in ("learning_curves", "prediction", "costmaps"):
        png = out / f"table2_{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    cases = json.loads((out / "results.json").read_text())["cases"]
    assert len(cases) == line["cases"] == 2 * SMOKE.scenarios
    assert all(case["auto"]["choice"] in VARIANTS - {"auto"} for case in cases)
    assert all(case["rmse"]["mean"] > 0 for case in cases) and "| Mean |" in table
    assert len(list((cache / "pools").glob("*/*.h5"))) == SMOKE.scarab_pool.runs
    # a second run trains nothing: every model comes from the cache, with the same results
    assert main(args) == 0
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert again["rmse"] == line["rmse"] and again["seconds"] < line["seconds"]
    assert "reused from the cache" in (out / "TABLE.md").read_text()
    # a reduced preset (the first scenario only, from the cache) says so, beside the previous figures
    reduced = tmp_path / "reduced"
    reduced.mkdir()
    longer = get_protocol("table2", preset="smoke").rows[-1]           # the row of more epochs
    (reduced / "before.json").write_text(json.dumps({"rows": {f"{longer.label}|{longer.group}": {
        "direct": 1.5, "best_transfer": 0.5, "auto": 1.0, "mean": 2.0}}}))
    assert main(args[:-1] + [str(reduced), "--scenarios", "1"]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["scenarios"] == 1 and line["cases"] == 2
    table = (reduced / "TABLE.md").read_text()
    assert "Reduced preset, not the full protocol:" in table and f"the first 1 of the protocol's {SMOKE.scenarios}" in table
    assert "--scenarios 1" in table and "D 1.50 · T 0.500 · A 1.00 · M 2.00" in table
    assert main(args + ["--scenarios", "9"]) == 1
    assert f"--scenarios must be in 1..{SMOKE.scenarios}" in capsys.readouterr().err


def test_experiment_errors_are_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["experiment", "table9", "--out", str(tmp_path)])
    capsys.readouterr()
    assert main(["experiment", "table1", "--quick", "--workers", "0", "--out", str(tmp_path)]) == 1
    assert capsys.readouterr().err.startswith("terrex: error: --workers must be at least 1")
    assert main(["experiment", "pioneer", "--quick", "--pioneer-data", str(tmp_path / "none"),
                 "--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "out")]) == 1
    assert "chavez2018" in capsys.readouterr().err
    # --data-dir: the public data sets' folder, its chavez2018/ the Pioneer runs
    assert main(["experiment", "pioneer", "--quick", "--data-dir", str(tmp_path / "elsewhere"),
                 "--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "out")]) == 1
    assert str(tmp_path / "elsewhere" / "chavez2018") in capsys.readouterr().err


def test_experiments_core_takes_the_pioneer_folder(tmp_path):
    """The core reads no data folder of its own: a Pioneer protocol without one says what to pass."""
    from costmodel.core.errors import TerrexError
    from costmodel.experiments.experiment import pools_of

    with pytest.raises(TerrexError, match="--pioneer-data or --data-dir"):
        pools_of(get_protocol("pioneer", preset="quick"), tmp_path, None)
