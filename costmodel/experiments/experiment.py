"""``run_experiment``: one protocol end to end — pools, scenarios, trainings, table, figures."""

from __future__ import annotations

import json
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from costmodel.experiments import figures
from costmodel.experiments.outcomes import Outcome, outcomes
from costmodel.experiments.training_plan import Case, plan_trainings, row_architectures
from costmodel.experiments.pools import DEFAULT_CACHE, PoolSpec, pioneer_files, pool_files
from costmodel.experiments.protocols import Protocol, get_protocol, preset_flag
from costmodel.experiments.runner import run_tasks
from costmodel.experiments.scenarios import draw_scenarios
from costmodel.experiments.tables import (HEADERS, beside_lines, column_stats, load_before, read_results, summary,
                                          write_table_md)
from costmodel.experiments.tasks import RESULT_FILE, model_dir


def pools_of(protocol: Protocol, cache: Path, pioneer_data: Path | None) -> dict[str, list[Path]]:
    """Run files of every pool the protocol draws from (imported, then simulated, when missing:
    a missing public data folder is reported before minutes of simulation). ``pioneer_data``:
    the chavez2018 folder, needed only by a protocol that draws from the public Pioneer runs."""
    found = {name: pioneer_files(pioneer_data, cache) for name, spec in protocol.pools.items()
             if not isinstance(spec, PoolSpec)}
    found.update({name: pool_files(spec, cache) for name, spec in protocol.pools.items() if isinstance(spec, PoolSpec)})
    return found


def figure_outcome(protocol: Protocol, found: list[Outcome]) -> Outcome | None:
    """The case the figures show: scenario 0 of the protocol's figure row (else the first
    case with a teacher)."""
    with_teacher = [o for o in found if o.selection is not None]
    chosen = [o for o in with_teacher if o.case.row.key == protocol.figure_row and o.case.scenario == 0]
    return (chosen or with_teacher or [None])[0]


def draw_figures(out: Path, protocol: Protocol, found: list[Outcome], cache: Path) -> list[Path]:
    """The protocol's PNGs in ``out``."""
    paths = []
    shown = figure_outcome(protocol, found)
    if shown is not None:
        paths.append(figures.learning_curves(out / f"{protocol.name}_learning_curves.png", shown, cache))
        paths.append(figures.predictions_along_run(out / f"{protocol.name}_prediction.png", shown, cache))
        paths.append(figures.costmaps(out / f"{protocol.name}_costmaps.png", shown, cache))
    if protocol.name == "efficiency":
        paths.append(figures.efficiency_curve(out / f"{protocol.name}_curve.png", found))
    return paths


def efficiency_lines(found: list[Outcome]) -> list[str]:
    """Transfer with k runs against direct with 2k and 3k runs (mean test RMSE over pairs and
    scenarios; issue 15 asks transfer(k) ≤ direct(2k))."""
    by_k: dict[int, list[Outcome]] = {}
    for o in found:
        by_k.setdefault(o.case.row.student_count, []).append(o)
    lines = ["## Transfer with k runs against direct with 2k and 3k runs", "",
             "| k | Auto(k) | T0(k) | T4(k) | T8(k) | Direct(k) | Mean(k) | Direct(2k) | Direct(3k) | best T(k) ≤ Direct(2k) "
             "| Auto(k) ≤ Direct(2k) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for k in sorted(by_k):
        stats = column_stats(by_k[k])
        if "auto" not in stats:
            continue
        more = {m: column_stats(by_k.get(m * k, [])).get("direct") for m in (2, 3)}
        best = min(stats[n][0] for n in ("t0", "t4", "t8"))
        cells = [str(k)] + [f"{stats[n][0]:.3f}" for n in ("auto", "t0", "t4", "t8", "direct", "mean")]
        cells += [f"{more[m][0]:.3f}" if more[m] else "— (not run)" for m in (2, 3)]
        cells += [("yes" if value <= more[2][0] else "no") if more[2] else "—" for value in (best, stats["auto"][0])]
        lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]


def adapter_lines(found: list[Outcome]) -> list[str]:
    """Table 3's question: does the name-aware adapter (n = 3) help T4 over n = 1?"""
    stats = {group: column_stats([o for o in found if o.case.row.group == group]) for group in ("n=1", "n=3")}
    if not all("t4" in s for s in stats.values()):
        return []
    lines = ["## The adapter: student with colour (n = 3) against elevation only (n = 1)", "",
             "| | " + " | ".join(HEADERS[n] for n in ("direct", "t0", "t4", "t8", "auto")) + " |",
             "|---|---|---|---|---|---|"]
    for group, s in stats.items():
        lines.append(f"| {group} | " + " | ".join(f"{s[n][0]:.3f} ({s[n][1]:.3f})"
                                                  for n in ("direct", "t0", "t4", "t8", "auto")) + " |")
    t4_1, t4_3 = stats["n=1"]["t4"][0], stats["n=3"]["t4"][0]
    lines += ["", f"T4(n=3) ≤ T4(n=1): {'yes' if t4_3 <= t4_1 else 'no'} ({t4_3:.3f} vs {t4_1:.3f}, "
                  f"ratio {t4_3 / t4_1:.3f})", ""]
    return lines


def run_experiment(name: str, out: str | os.PathLike, *, preset: str = "full", workers: int = 2,
                   cache: str | os.PathLike | None = None, pioneer_data: str | os.PathLike | None = None,
                   show_progress: bool | None = None, executor=None, scenarios: int | None = None,
                   architecture: str | None = None, beside: str | os.PathLike | None = None) -> dict:
    """Run protocol ``name`` (``table1`` .. ``table4``, ``pioneer``, ``efficiency``) and write
    ``out/TABLE.md``, ``out/results.json`` and the figures at the sizes of ``preset`` (``full``,
    ``quick``, ``smoke``: :data:`costmodel.experiments.protocols.PRESETS`); returns the summary that
    ``terrex experiment --json`` prints (see :func:`costmodel.experiments.tables.summary`). A case
    one of whose trainings has no usable sample in its fit runs is skipped, not fatal: TABLE.md's
    "Skipped" section and results.json's ``skipped`` say which and why (a further auto fold
    skipped: the case's ``skipped_folds``).
    ``cache``: where pools and trained models are kept (default ``~/.cache/terrex/experiments``).
    ``pioneer_data``: the chavez2018 folder (``runs/``, ``heightmaps/``), for the protocols that
    use the public Pioneer runs.
    ``executor``: where the trainings run instead of ``workers`` processes (a
    :class:`costmodel.experiments.ray_executor.RayExecutor`). ``scenarios``: run only the
    first that many of the protocol's scenarios (a reduced preset, which TABLE.md says).
    ``architecture``: every model's (None: the thesis network; see
    :func:`costmodel.experiments.protocols.get_protocol`, per row
    :func:`costmodel.experiments.training_plan.row_architectures`). ``beside``: another run's
    ``results.json`` (the thesis network's) that TABLE.md compares this one with, per row and
    overall (:func:`costmodel.experiments.tables.beside_lines`)."""
    started = time.perf_counter()
    protocol = get_protocol(name, preset=preset, architecture=architecture)
    other = read_results(Path(beside)) if beside is not None else None
    reduction = None
    if scenarios is not None and scenarios != protocol.scenarios:
        if not 1 <= scenarios <= protocol.scenarios:
            from costmodel.core.errors import TerrexError

            raise TerrexError(f"--scenarios must be in 1..{protocol.scenarios} for {name}, got {scenarios}")
        reduction = (f"the first {scenarios} of the protocol's {protocol.scenarios} scenarios (same draws, sizes and "
                  f"epochs; fewer scenarios to fit the time available)")
        protocol = replace(protocol, scenarios=scenarios)
    reduced = f" --scenarios {scenarios}" if reduction else ""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cache = Path(cache) if cache is not None else DEFAULT_CACHE
    pools = pools_of(protocol, cache, Path(pioneer_data) if pioneer_data else None)
    scenarios = draw_scenarios(protocol, pools)
    tasks, cases = plan_trainings(protocol, scenarios, cache)
    cached = sum((model_dir(cache, key) / RESULT_FILE).is_file() for key in tasks)
    results = run_tasks(tasks, cache, workers=workers, desc=f"{name} trainings", show=show_progress,
                        executor=executor)
    found, skips = outcomes(cases, results, cache, protocol.recipe)
    paths = draw_figures(out, protocol, found, cache)
    seconds = time.perf_counter() - started
    extra = efficiency_lines(found) if name == "efficiency" else adapter_lines(found) if name == "table3" else []
    if other is not None:
        extra = beside_lines(found, other, str(beside)) + extra
    train_seconds = sum(results[key]["seconds"] for key in tasks)
    where = executor.description if executor is not None else f"--workers {workers}"
    named = f" --architecture {protocol.architecture}" if protocol.architecture else ""
    named += f" --beside {beside}" if beside is not None else ""
    run_info = {"command": f"terrex experiment {name}{preset_flag(preset)}{reduced}{named} {where} --out {out}",
                "architecture": architecture_line(protocol, cases),
                "wall time": f"{seconds:.0f} s", "trainings": f"{len(tasks)} ({cached} reused from the cache)",
                "training time summed over trainings": f"{train_seconds:.0f} s",
                "pools": ", ".join(f"{pool}: {len(paths_)} runs" for pool, paths_ in pools.items())}
    write_table_md(out / "TABLE.md", protocol, found, preset=preset, figures=paths, run_info=run_info, extra=extra,
                   before=load_before(out), reduction=reduction, skips=skips)
    result = summary(protocol, found, seconds=seconds, skips=skips)
    (out / "results.json").write_text(json.dumps(
        {"summary": result, "cases": [_case_record(o) for o in found], "skipped": [s.record() for s in skips],
         "run": run_info}, indent=1, default=_plain))
    return result


def architecture_line(protocol: Protocol, cases: list[Case]) -> str:
    """Which architecture the run's models are: the thesis network, or per row its teacher's and
    student's (``row_architectures``)."""
    if protocol.architecture is None:
        return "terrex-cnn-v1 (the thesis network) for every model"
    rows: dict[str, str] = {}
    for case in cases:
        teacher, student = row_architectures(protocol.architecture, case.row)
        rows.setdefault(f"{case.row.label} {case.row.group}".strip(),
                        f"{teacher} → {student}" if teacher else f"{student} (direct only)")
    return f"{protocol.architecture}: " + "; ".join(f"{row}: {kinds}" for row, kinds in rows.items())


def _case_record(o: Outcome) -> dict:
    record = {"scenario": o.case.scenario, "row": o.case.row.label, "group": o.case.row.group,
              "rmse": o.rmse, "mape": o.mape,
              "student_runs": [Path(p).name for p in o.case.student_runs],
              "test_runs": [Path(p).name for p in o.case.test_runs]}
    if o.selection is not None:
        record["auto"] = o.selection.record()
        record["skipped_folds"] = {str(k): why for k, why in o.selection.skipped_folds.items()}
    return record


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
