"""Aggregation of outcomes: mean (std) per row and overall, the JSON summary, TABLE.md.

Standard deviations are population ones (``numpy.std``, ddof 0) over the cases aggregated;
"Overall" pools every case of a group (rows × scenarios), as the thesis's overall lines do.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from costmodel.experiments.outcomes import Outcome, Skip
from costmodel.experiments.protocols import BASELINE, VARIANTS, Protocol
from costmodel.learn.transfer import TRANSFER_OPTIONS
from costmodel.learn.transfer.selection import RULE as AUTO_RULE

OVERALL = "Overall"
COLUMNS = (*VARIANTS, BASELINE)
HEADERS = {"direct": "Direct", "t0": "T0", "t4": "T4", "t8": "T8", "auto": "Auto", BASELINE: "Mean"}
NOT_IN_THESIS = ("auto", BASELINE)     # columns the thesis has no number for


def mean_std(values: list[float]) -> list[float]:
    """``[mean, std]`` (population std) of ``values``; ``[nan, nan]`` when empty."""
    if not values:
        return [float("nan"), float("nan")]
    array = np.asarray(values, dtype=np.float64)
    return [float(array.mean()), float(array.std())]


def column_stats(found: list[Outcome]) -> dict[str, list[float]]:
    """Column → ``[mean, std]`` of the test RMSE over ``found`` (columns present in all)."""
    names = [name for name in COLUMNS if found and all(name in o.rmse for o in found)]
    return {name: mean_std([o.rmse[name] for o in found]) for name in names}


def excess(outcome: Outcome) -> float | None:
    """Relative excess of auto's RMSE over direct's, ``auto / direct − 1`` (None without auto)."""
    if "auto" not in outcome.rmse:
        return None
    return outcome.rmse["auto"] / outcome.rmse["direct"] - 1.0


def max_excess(found: list[Outcome]) -> float | None:
    values = [value for o in found if (value := excess(o)) is not None]
    return max(values) if values else None


def gain_kept(found: list[Outcome], margin: float = 0.05) -> dict | None:
    """Over the cases where the best transfer of the case beats direct by more than ``margin``
    (relative test RMSE): how many, the mean RMSE gain over direct of that best transfer and of
    auto, and auto's share of it (issue 15 asks ≥ 0.5). None without such a case."""
    gains = []
    for o in found:
        if o.selection is None:
            continue
        best = min(o.rmse[name] for name in ("t0", "t4", "t8"))
        if best < (1.0 - margin) * o.rmse["direct"]:
            gains.append((o.rmse["direct"] - best, o.rmse["direct"] - o.rmse["auto"]))
    if not gains:
        return None
    best_gain, auto_gain = (float(np.mean(values)) for values in zip(*gains))
    return {"cases": len(gains), "best_gain": best_gain, "auto_gain": auto_gain, "share": auto_gain / best_gain}


def rows_of(protocol: Protocol, found: list[Outcome]) -> list[tuple[str, str, list[Outcome]]]:
    """``(label, group, outcomes)`` per row in protocol order, then an overall line per group."""
    lines = []
    for group in protocol.groups:
        in_group = [o for o in found if o.case.row.group == group]
        for row in protocol.rows:
            if row.group == group:
                lines.append((row.label, group, [o for o in in_group if o.case.row == row]))
        labels = {row.label for row in protocol.rows if row.group == group}
        if len(labels) > 1:
            lines.append((OVERALL, group, in_group))
    return lines


def summary(protocol: Protocol, found: list[Outcome], *, seconds: float | None = None,
            skips: list[Skip] | None = None) -> dict:
    """The one JSON line of ``terrex experiment --json``: the protocol's overall RMSE mean and
    std per column (the variants and the constant baseline ``mean``) over all cases, per group, and the worst relative excess of auto over
    direct in any case (≤ 0: never worse); ``skipped``: the cases skipped (no usable training sample),
    ``skipped_folds``: the further auto folds left out of the cases that ran."""
    with_teacher = [o for o in found if o.selection is not None]
    folds_left_out: int = sum(len(o.selection.skipped_folds) for o in with_teacher if o.selection is not None)
    out = {"table": protocol.name, "scenarios": protocol.scenarios, "cases": len(found),
           "skipped": len(skips or []), "skipped_folds": folds_left_out,
           "rmse": column_stats(with_teacher or found),
           "auto_max_excess_over_direct": max_excess(found), "auto_gain_kept": gain_kept(found),
           "negative_transfer": sum(o.selection.negative_transfer for o in with_teacher),
           "groups": {group: column_stats([o for o in with_teacher if o.case.row.group == group])
                      for group in protocol.groups if len(protocol.groups) > 1}}
    if seconds is not None:
        out["seconds"] = round(seconds, 1)
    return out


def _number(value: float) -> str:
    """Two decimals, three below 1 (Spot's angle costs are about 0.1)."""
    return f"{value:.3f}" if abs(value) < 1 else f"{value:.2f}"


def _cell(stats: list[float] | None) -> str:
    return "—" if stats is None or not np.isfinite(stats[0]) else f"{_number(stats[0])} ({_number(stats[1])})"


def _thesis_cell(protocol: Protocol, label: str, group: str, name: str) -> str:
    value = protocol.thesis.get((label, group), {}).get(name)
    return "" if value is None else f"{value[0]:.2f} ({value[1]:.2f})"


# The previous run's figures per row, kept beside a protocol's results: {"source": ..., "rows":
# {"label|group": {"direct", "best_transfer", "auto", "mean"}}} (mean test RMSE of each).
BEFORE_FILE = "before.json"


def load_before(folder: Path) -> dict[str, dict]:
    """The previous figures kept in ``folder/before.json`` (``{}`` when there are none)."""
    path = Path(folder) / BEFORE_FILE
    return json.loads(path.read_text())["rows"] if path.is_file() else {}


def _before_cell(before: dict, label: str, group: str) -> str:
    entry = before.get(f"{label}|{group}")
    if entry is None:
        return "—"
    parts = [(short, entry.get(key)) for short, key in (("D", "direct"), ("T", "best_transfer"), ("A", "auto"),
                                                        ("M", "mean"))]
    return " · ".join(f"{short} {_number(value)}" for short, value in parts if value is not None)


def markdown_table(protocol: Protocol, found: list[Outcome], before: dict | None = None) -> str:
    """Rows × columns, ours beside the thesis's (where it published one) and, with
    ``before``, the previous run's direct (D), best transfer (T), auto (A) and constant (M)."""
    before = before or {}
    has_thesis = bool(protocol.thesis)
    head = ["Scenario"] + (["Group"] if len(protocol.groups) > 1 else [])
    for name in COLUMNS:
        head.append(HEADERS[name])
        if has_thesis and name not in NOT_IN_THESIS:
            head.append(f"{HEADERS[name]} thesis")
    head.append("auto chose")
    if before:
        head.append("before (D · T · A · M)")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, group, outcomes in rows_of(protocol, found):
        stats = column_stats(outcomes)
        cells = [f"**{label}**" if label == OVERALL else label] + ([group] if len(protocol.groups) > 1 else [])
        for name in COLUMNS:
            cells.append(_cell(stats.get(name)))
            if has_thesis and name not in NOT_IN_THESIS:
                cells.append(_thesis_cell(protocol, label, group, name))
        choices = Counter(o.selection.choice for o in outcomes if o.selection is not None)
        cells.append(", ".join(f"{name} ×{count}" for name, count in sorted(choices.items())) or "—")
        if before:
            cells.append(_before_cell(before, label, group))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _thesis_overall(protocol: Protocol, group: str) -> dict | None:
    """The thesis's overall line of ``group`` (its only row when the group has one)."""
    if (OVERALL, group) in protocol.thesis:
        return protocol.thesis[(OVERALL, group)]
    labels = [row.label for row in protocol.rows if row.group == group]
    return protocol.thesis.get((labels[0], group)) if len(labels) == 1 else None


def ratio_lines(protocol: Protocol, found: list[Outcome]) -> list[str]:
    """Overall mean RMSE of each column over Direct's, ours and the thesis's, per group."""
    lines = ["| Group | " + " | ".join(f"{HEADERS[n]}/Direct" for n in COLUMNS[1:]) + " |",
             "|---|" + "---|" * (len(COLUMNS) - 1)]
    for group in protocol.groups:
        stats = column_stats([o for o in found if o.case.row.group == group and o.selection is not None])
        if "direct" not in stats:
            continue
        cells = []
        for name in COLUMNS[1:]:
            ours = f"{stats[name][0] / stats['direct'][0]:.2f}" if name in stats else "—"
            thesis = _thesis_overall(protocol, group)
            if thesis and name in thesis:
                ours += f" (thesis {thesis[name][0] / thesis['direct'][0]:.2f})"
            cells.append(ours)
        lines.append(f"| {group or 'all'} | " + " | ".join(cells) + " |")
    return lines


def case_lines(found: list[Outcome]) -> list[str]:
    """Every case: test RMSE per column, the auto choice, its bootstrap probability."""
    lines = ["| scenario | row | group | " + " | ".join(HEADERS[n] for n in COLUMNS)
             + " | auto chose | P(best transfer < direct) on validation | auto/direct − 1 |",
             "|---|---|---|" + "---|" * (len(COLUMNS) + 3)]
    for o in found:
        cells = [str(o.case.scenario), o.case.row.label, o.case.row.group or "—"]
        cells += [f"{o.rmse[name]:.3f}" if name in o.rmse else "—" for name in COLUMNS]
        if o.selection is not None:
            cells += [o.selection.choice, f"{o.selection.prob_better:.3f} ({o.selection.best_transfer})",
                      f"{excess(o):+.3f}"]
        else:
            cells += ["—", "—", "—"]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def skip_lines(found: list[Outcome], skips: list[Skip]) -> list[str]:
    """The "Skipped" section: every case skipped and every further auto fold left out, with why
    (none: no section)."""
    folds = [(o, k, why) for o in found if o.selection is not None for k, why in o.selection.skipped_folds.items()]
    if not skips and not folds:
        return []
    lines = ["## Skipped", "", f"{len(skips)} case(s) skipped (a training of a table column, or its teacher, had no "
             "usable sample in its fit runs, or — what: auto — fold 0's held-out runs had no pose to choose on; not "
             f"in the means above) and {len(folds)} further auto fold(s) left out of the automatic choice of a case "
             "that ran (as `costmodel.transfer` leaves them out).", "",
             "| scenario | row | group | what | why |", "|---|---|---|---|---|"]
    lines += [f"| {s.case.scenario} | {s.case.row.label} | {s.case.row.group or '—'} | case ({s.column}) | {s.reason} |"
              for s in skips]
    lines += [f"| {o.case.scenario} | {o.case.row.label} | {o.case.row.group or '—'} | auto fold {k} | {why} |"
              for o, k, why in folds]
    return lines + [""]


def write_table_md(path: Path, protocol: Protocol, found: list[Outcome], *, preset: str, figures: list[Path],
                   run_info: dict, extra: list[str] | None = None, before: dict | None = None,
                   reduction: str | None = None, skips: list[Skip] | None = None) -> Path:
    """``TABLE.md``: the protocol, the table beside the thesis's (and the previous run's
    figures, ``before``), ratios, auto, what was skipped (``skips``: :func:`skip_lines`), every
    case, figures. ``preset``: the sizes' name (``full``, ``quick``, ``smoke``; the title says any but
    ``full``); ``reduction``: a line saying how the run was reduced from the preset's protocol,
    when it was."""
    x = max_excess(found)
    with_teacher = [o for o in found if o.selection is not None]
    lines = [f"# {protocol.title}{'' if preset == 'full' else f' ({preset})'}", "", protocol.description, ""]
    if reduction:
        lines += [f"**Reduced preset, not the full protocol:** {reduction}", ""]
    lines += [f"Recipe for every model (direct, transferred and the teachers): {protocol.recipe} — the "
              f"other fields `costmodel.learn.recipe.DEFAULT_RECIPE`'s; each model trains on the fit runs of "
              f"its runs' split (held-out terrain; the last fifth of a single run) with early stopping and "
              f"the shrinkage toward the constant decided on the held-out runs; training seed = scenario "
              f"index; test RMSE per pose (Eq. 4). Auto: `costmodel.transfer(frozen=\"auto\")` — {AUTO_RULE} "
              f"(confidence {TRANSFER_OPTIONS['confidence']:g}, min_blocks {TRANSFER_OPTIONS['min_blocks']}; "
              f"docs/transfer.md); never a test run. Mean: the constant baseline — the mean "
              f"training target of the student's runs predicted at every test pose "
              f"(`costmodel.experiments.baseline`); a model not below it has learned nothing beyond the "
              f"student's average cost. Before: the previous run's figures (thesis recipe: fixed epochs, "
              f"MAPE, no validation; Pioneer heights at 1 m; cross-validated auto).", "",
              f"## Test RMSE, mean (std) over {protocol.scenarios} scenarios", "",
              markdown_table(protocol, found, before), ""]
    if with_teacher:
        lines += ["## Overall mean RMSE relative to Direct", ""] + ratio_lines(protocol, found) + [""]
        negative = sum(o.selection.negative_transfer for o in with_teacher)
        lines += ["## Auto", "",
                  f"- largest relative excess of auto's RMSE over direct's in any case: "
                  f"{x:+.3f} ({'never worse' if x <= 0 else 'worse in some case'}; target ≤ +0.02)",
                  f"- negative transfer declared (direct returned) in {negative} of {len(with_teacher)} cases",
                  f"- cases more than 2 % worse than direct: "
                  f"{sum((excess(o) or 0) > 0.02 for o in with_teacher)} of {len(with_teacher)}"]
        kept = gain_kept(found)
        lines += [f"- over the {kept['cases']} cases where the best transfer beats direct by more than 5 %: its mean "
                  f"RMSE gain {kept['best_gain']:.3f}, auto's {kept['auto_gain']:.3f}, a share of "
                  f"{kept['share']:.2f} (target ≥ 0.5)" if kept else
                  "- no case where the best transfer beats direct by more than 5 %", ""]
    lines += skip_lines(found, skips or [])
    lines += extra or []
    if figures:
        lines += ["## Figures", ""] + [f"![{figure.stem}]({figure.name})" for figure in figures] + [""]
    lines += ["## Every case", ""] + case_lines(found) + [""]
    lines += ["## Run", ""] + [f"- {key}: {value}" for key, value in run_info.items()] + [""]
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


BESIDE_TARGET = 0.02   # issue 23: no protocol's direct or best-transfer mean worse than the thesis network's by more


def read_results(path: Path) -> list[dict]:
    """The cases (``{"scenario", "row", "group", "rmse"}``) of another run's ``results.json``; a
    clear error for a file that is not one."""
    from costmodel.core.errors import FormatError

    try:
        cases = json.loads(Path(path).read_text())["cases"]
        return [{"scenario": int(case["scenario"]), "row": case["row"], "group": case["group"],
                 "rmse": dict(case["rmse"])} for case in cases]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise FormatError(f"{path} is not the results.json of a protocol run ({exc})") from None


def _means(cases: list[dict]) -> dict[str, float | str]:
    """Mean test RMSE of direct, of the best transfer column (t0/t4/t8: the lowest mean, named by
    ``"best"``) and of auto over ``cases`` with transfers; ``{}`` for none."""
    cases = [case for case in cases if "auto" in case["rmse"]]
    if not cases:
        return {}
    means = {name: float(np.mean([case["rmse"][name] for case in cases])) for name in ("direct", "t0", "t4", "t8", "auto")}
    best = min(("t0", "t4", "t8"), key=lambda name: means[name])
    return {"direct": means["direct"], "best transfer": means[best], "auto": means["auto"], "best": best}


def beside_lines(found: list[Outcome], other: list[dict], source: str) -> list[str]:
    """This run's direct, best-transfer and auto mean test RMSE beside another run's (``other``:
    :func:`read_results` of the thesis network's run on the same protocol) per row and overall, on
    the scenarios both ran (a reduced preset's first ones), as ratios, and whether the overall
    direct and best-transfer means are within :data:`BESIDE_TARGET` of it."""
    ours: list[dict] = [{"scenario": o.case.scenario, "row": o.case.row.label, "group": o.case.row.group,
                         "rmse": o.rmse} for o in found]

    def key(case: dict) -> tuple[int, str, str]:
        return case["scenario"], case["row"], case["group"]

    # the cases both runs have (a reduced preset's first scenarios; neither's skipped cases)
    common = {key(case) for case in ours} & {key(case) for case in other}
    left_out = len({key(case) for case in [*ours, *other]} - common)
    ours, other = ([case for case in cases if key(case) in common] for cases in (ours, other))
    keys: list[tuple[str, str]] = list(dict.fromkeys((case["row"], case["group"]) for case in ours))
    lines = [f"## Beside another run ({source})", "",
             f"Mean test RMSE of the cases with a teacher in scenarios {sorted({k[0] for k in common})} that both "
             f"runs have ({left_out} case(s) only one of them has left out): this run / the other run (ratio); "
             "best transfer: the transfer column with the lowest mean.", "",
             "| row | group | Direct | best transfer | Auto |", "|---|---|---|---|---|"]

    def cells(a: dict, b: dict) -> list[str]:
        return [f"{_number(float(a[name]))} / {_number(float(b[name]))} ({float(a[name]) / float(b[name]):.3f})"
                + (f" {str(a['best']).upper()} / {str(b['best']).upper()}" if name == "best transfer" else "")
                for name in ("direct", "best transfer", "auto")]

    for label, group in keys + [(OVERALL, "")]:
        a, b = _means(_of_row(ours, label, group)), _means(_of_row(other, label, group))
        if a and b:
            name = f"**{label}**" if label == OVERALL else label
            lines.append(f"| {name} | {group or '—'} | " + " | ".join(cells(a, b)) + " |")
    a, b = _means(ours), _means(other)
    if a and b:
        verdict = {name: float(a[name]) / float(b[name]) - 1 for name in ("direct", "best transfer")}
        lines += ["", "Target (issue 23, the other run being the thesis network's: no direct or best-transfer mean "
                  f"worse than it by more than {BESIDE_TARGET:.0%}): " + ", ".join(
                      f"{name} {value:+.1%} ({'met' if value <= BESIDE_TARGET else 'missed'})"
                      for name, value in verdict.items())]
    return lines + [""]


def _of_row(cases: list[dict], label: str, group: str) -> list[dict]:
    """The cases of row ``(label, group)``; every case for :data:`OVERALL`."""
    return cases if label == OVERALL else [case for case in cases if (case["row"], case["group"]) == (label, group)]
