"""The transfer protocols with a heading-aware architecture (``terrex experiment --architecture``):
which architecture each row's models are, that the thesis network stays the protocols' own (the
same trainings), the comparison beside another run, and a smoke protocol end to end."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli.main import main
from costmodel.core.errors import TerrexError
from costmodel.experiments.protocols import get_protocol
from costmodel.experiments.scenarios import draw_scenarios
from costmodel.experiments.training_plan import plan_trainings, row_architectures

CNN, FOURIER, RESIDUAL = "terrex-cnn-v1", "terrex-fourier-v1", "terrex-residual-v1"


def fake_pools(protocol, cache: Path) -> dict[str, list[Path]]:
    """File names of the pools (drawing and planning never open them)."""
    return {name: [cache / "pools" / name / f"run_{i:03d}.h5" for i in range(spec.runs)]
            for name, spec in protocol.pools.items() if not isinstance(spec, str)}


def rows(name: str) -> dict[str, object]:
    return {f"{row.label} {row.group}".strip(): row for row in get_protocol(name).rows}


def test_each_robots_default_per_row_keeping_the_teachers_kind_of_network():
    table1, table3, table4 = rows("table1"), rows("table3"), rows("table4")
    # scarab2's velocity and slope default to terrex-fourier-v1, its difference cost to the thesis network
    assert row_architectures("default", table1["c_v → c_s"]) == (FOURIER, FOURIER)
    assert row_architectures("default", table1["c_d → c_s"]) == (CNN, CNN)          # fourier from cnn: not built
    assert row_architectures("default", table1["c_s → c_d"]) == (FOURIER, FOURIER)
    # spot's angle defaults to terrex-residual-v1, whose network is a terrex-cnn-v1 one
    assert row_architectures("default", table3["Spot → c_d n=1"]) == (RESIDUAL, CNN)
    assert row_architectures("default", table3["Spot → c_v n=1"]) == (RESIDUAL, RESIDUAL)
    assert row_architectures("default", table4["c_d → Spot n=3"]) == (CNN, RESIDUAL)
    assert row_architectures("default", table4["c_v → Spot n=3"]) == (FOURIER, FOURIER)
    # one architecture named: every model is it; none: the thesis network
    assert row_architectures(RESIDUAL, table4["c_v → Spot n=1"]) == (RESIDUAL, RESIDUAL)
    assert row_architectures(None, table4["c_v → Spot n=1"]) == (None, None)


def test_the_plan_trains_each_model_with_its_architecture_and_the_thesis_network_is_unchanged(tmp_path):
    thesis = get_protocol("table4", preset="quick")
    scenarios = draw_scenarios(thesis, fake_pools(thesis, tmp_path))
    plain_tasks, _ = plan_trainings(thesis, scenarios, tmp_path)
    named_tasks, _ = plan_trainings(get_protocol("table4", preset="quick", architecture=CNN), scenarios, tmp_path)
    assert set(named_tasks) == set(plain_tasks)                  # the same trainings: the same cache
    assert all("architecture_id" not in task.spec["recipe"] for task in plain_tasks.values())
    tasks, cases = plan_trainings(get_protocol("table4", preset="quick", architecture="default"), scenarios, tmp_path)
    case = next(c for c in cases if c.scenario == 0 and c.row.label == "c_d → Spot" and c.row.group == "n=1")
    assert tasks[case.teacher].spec["recipe"]["architecture_id"] == CNN
    assert {tasks[key].spec["recipe"]["architecture_id"] for key in case.tasks.values()} == {RESIDUAL}
    assert case.recipe["architecture_id"] == RESIDUAL           # what auto's choice is remade with
    other = next(c for c in cases if c.scenario == 0 and c.row.label == "c_v → Spot" and c.row.group == "n=1")
    assert other.tasks["direct"] != case.tasks["direct"]         # a fourier direct model beside the residual one
    with pytest.raises(TerrexError, match="unknown architecture 'cnn'"):
        get_protocol("table4", architecture="cnn")


def test_cli_architecture_errors_are_one_line(tmp_path, capsys):
    assert main(["experiment", "generalization", "--quick", "--architecture", "default", "--out", str(tmp_path)]) == 1
    assert capsys.readouterr().err.strip() == ("terrex: error: --architecture applies to the transfer protocols, "
                                               "not generalization")
    bad = tmp_path / "results.json"
    bad.write_text("{}")
    assert main(["experiment", "table4", "--quick", "--beside", str(bad), "--cache", str(tmp_path / "cache"),
                 "--out", str(tmp_path / "out")]) == 1
    assert capsys.readouterr().err.startswith(f"terrex: error: {bad} is not the results.json of a protocol run")


@pytest.mark.slow  # a smoke protocol's first scenario, thesis network then heading-aware (two runs' imports and figures)
def test_smoke_protocol_with_each_robots_default_beside_the_thesis_network(tmp_path, capsys):
    common = ["experiment", "table4", "--smoke", "--scenarios", "1", "--json", "--workers", "1",
              "--cache", str(tmp_path / "cache")]
    assert main(common + ["--out", str(tmp_path / "thesis")]) == 0
    thesis = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert main(common + ["--architecture", "default", "--beside", str(tmp_path / "thesis" / "results.json"),
                          "--out", str(tmp_path / "heading")]) == 0
    heading = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert heading["cases"] == thesis["cases"] == 6 and heading["rmse"] != thesis["rmse"]
    table = (tmp_path / "heading" / "TABLE.md").read_text()
    assert "--architecture default --beside" in table
    assert "c_d → Spot n=1: terrex-cnn-v1 → terrex-residual-v1" in table
    assert "c_v → Spot n=1: terrex-fourier-v1 → terrex-fourier-v1" in table
    beside = table[table.index("## Beside another run"):]
    overall = next(line for line in beside.splitlines() if line.startswith("| **Overall**"))
    ratio = heading["rmse"]["direct"][0] / thesis["rmse"]["direct"][0]
    assert f"({ratio:.3f})" in overall.split("|")[3]
    assert "Target (issue 23" in beside and ("met" in beside or "missed" in beside)
