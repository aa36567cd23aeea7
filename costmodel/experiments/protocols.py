"""The experiments' protocols (thesis ch. 6, SPEC §2) and the thesis's published numbers.

A :class:`Protocol` says which pools runs are drawn from, how many runs each role gets per
scenario (``draws``; draws from one pool are disjoint), how many scenarios are drawn, and its
rows: a teacher (robot, cost, channels, window, which drawn runs train it) and a student
(robot, cost, channels, window, how many of the drawn student runs it gets). Every row trains
a direct student model, the transfers T0, T4, T8, and evaluates ``auto`` (the choice
``costmodel.transfer`` makes); all on the scenario's test runs. Full protocols follow the
thesis's counts; ``--quick`` ones keep the structure with small pools, few epochs and three
scenarios; ``--smoke`` ones (:data:`PRESETS`) are the smallest that run every step of it: tiny
pools, two to four epochs and two scenarios (the test suite's size, or a check of an install).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from costmodel.experiments.pools import PoolSpec
from costmodel.learn.recipe import DEFAULT_RECIPE

# The training recipe: one for every model of every protocol, direct and transferred alike —
# costmodel.train's generalizing recipe (MSE, AdamW, early stopping on held-out runs with
# best-epoch restore, augmentation, shrinkage toward the constant; docs/model.md "The recipe"),
# with the protocols' smaller batches of one sample per visited cell (docs/results.md).
RECIPE: dict = {**{key: value for key, value in DEFAULT_RECIPE.options().items()
                   if key in ("lr", "weight_decay", "loss", "patience", "augmentation", "fallback", "val_fraction")},
                "batch_size": 64, "average_cells": True}
FIXED_EPOCHS: dict = {**RECIPE, "patience": None}   # the epochs study (Table 2): no early stopping
VARIANTS = ("direct", "t0", "t4", "t8", "auto")
BASELINE = "mean"   # the constant predictor every row is also scored with (experiments.baseline)
SHORT = {"velocity": "c_v", "slope": "c_s", "difference": "c_d", "angle": "c_a"}
SCARAB_COSTS = ("difference", "slope", "velocity")
SCARAB, SPOT, PIONEER = "scarab2", "spot", "pioneer3at"
PIONEER_POOL = "pioneer"


@dataclass(frozen=True)
class ModelSpec:
    """What a model reads and predicts: robot, cost method, map layers, window cells."""

    robot: str
    cost: str
    channels: tuple[str, ...]
    window: int


@dataclass(frozen=True)
class Draw:
    """``count`` runs drawn at random from ``pool`` for ``role`` in every scenario; ``avoid``:
    a role drawn before whose terrains (heightmaps) this role's runs must not be on."""

    role: str
    pool: str
    count: int
    avoid: str | None = None


@dataclass(frozen=True)
class Row:
    """One line of a table: a teacher transferred to a student (or, ``teacher`` None, a
    direct model only), ``student_count`` of the scenario's student runs (None: all)."""

    label: str
    group: str
    teacher: ModelSpec | None
    student: ModelSpec
    epochs: int
    teacher_role: str = "teacher"
    student_count: int | None = None

    @property
    def key(self) -> tuple[str, str]:
        return self.label, self.group


@dataclass(frozen=True)
class Protocol:
    """One experiment (see the module docstring). ``scenario_seed``: the name scenarios are
    drawn under (Table 2 reuses Table 1's draws, as the thesis did); ``thesis``: the published
    mean (std) per ``(label, group)`` and variant."""

    name: str
    title: str
    description: str
    pools: dict[str, PoolSpec | str]
    draws: tuple[Draw, ...]
    scenarios: int
    rows: tuple[Row, ...]
    scenario_seed: str
    thesis: dict[tuple[str, str], dict[str, tuple[float, float]]] = field(default_factory=dict)
    groups: tuple[str, ...] = ("",)
    test_role: str = "test"
    figure_row: tuple[str, str] | None = None
    recipe: dict = field(default_factory=lambda: dict(RECIPE))
    # None: every model is the thesis network (terrex-cnn-v1, the thesis's figures); else an id of
    # costmodel.learn.recipe.ARCHITECTURE_IDS or "default" (each robot's), per row as
    # costmodel.experiments.training_plan.row_architectures says
    architecture: str | None = None


def scarab_spec(cost: str, channels: tuple[str, ...] = ("elevation", "a", "b")) -> ModelSpec:
    return ModelSpec(SCARAB, cost, channels, 8)


def spot_spec(window: int = 16) -> ModelSpec:
    return ModelSpec(SPOT, "angle", ("elevation",), window)


def pioneer_spec(cost: str) -> ModelSpec:
    return ModelSpec(PIONEER, cost, ("elevation",), 8)


def _pairs() -> list[tuple[str, str]]:
    return [(t, s) for t in SCARAB_COSTS for s in SCARAB_COSTS if t != s]


def _t(*pairs: tuple[float, float]) -> dict[str, tuple[float, float]]:
    return dict(zip(("direct", "t0", "t4", "t8"), pairs))


THESIS_TABLE1 = {
    ("c_d → c_s", ""): _t((2.93, 1.47), (2.42, 0.53), (2.22, 0.20), (3.37, 2.43)),
    ("c_d → c_v", ""): _t((2.42, 0.99), (1.59, 0.45), (1.63, 0.52), (1.63, 0.51)),
    ("c_s → c_d", ""): _t((2.80, 1.18), (1.40, 0.17), (1.42, 0.27), (1.40, 0.24)),
    ("c_s → c_v", ""): _t((1.84, 0.42), (1.53, 0.33), (1.54, 0.38), (1.68, 0.35)),
    ("c_v → c_d", ""): _t((2.68, 1.32), (1.55, 0.20), (1.75, 0.51), (1.78, 1.00)),
    ("c_v → c_s", ""): _t((3.76, 1.55), (2.23, 0.38), (2.08, 0.22), (2.55, 0.90)),
    ("Overall", ""): _t((2.74, 1.15), (1.79, 0.34), (1.77, 0.35), (2.07, 0.90)),
}
THESIS_TABLE2 = {
    ("c_v → c_s", "300 epochs"): _t((3.76, 1.55), (2.23, 0.38), (2.08, 0.22), (2.55, 0.90)),
    ("c_v → c_s", "600 epochs"): _t((2.39, 0.45), (2.29, 0.32), (2.18, 0.34), (2.26, 0.29)),
}
THESIS_TABLE3 = {
    ("Spot → c_d", "n=1"): _t((1.92, 1.27), (1.25, 0.15), (1.26, 0.14)),
    ("Spot → c_s", "n=1"): _t((2.93, 0.88), (1.91, 0.48), (1.70, 0.13)),
    ("Spot → c_v", "n=1"): _t((2.72, 0.99), (1.79, 0.65), (1.67, 0.54)),
    ("Overall", "n=1"): _t((2.52, 1.05), (1.65, 0.43), (1.54, 0.27)),
    ("Spot → c_d", "n=3"): _t((1.65, 0.66), (1.33, 0.18), (1.34, 0.21)),
    ("Spot → c_s", "n=3"): _t((2.67, 1.44), (1.70, 0.13), (1.70, 0.18)),
    ("Spot → c_v", "n=3"): _t((2.24, 1.02), (2.93, 2.11), (1.88, 0.67)),
    ("Overall", "n=3"): _t((2.19, 1.04), (1.98, 0.80), (1.64, 0.35)),
}
THESIS_TABLE4 = {
    ("c_d → Spot", "n=1"): _t((2.14, 2.32), (0.57, 0.44), (0.65, 0.35)),
    ("c_s → Spot", "n=1"): _t((0.99, 0.76), (0.26, 0.18), (0.32, 0.23)),
    ("c_v → Spot", "n=1"): _t((0.84, 0.43), (2.14, 2.97), (1.48, 1.96)),
    ("Overall", "n=1"): _t((1.32, 1.17), (0.99, 1.20), (0.82, 0.85)),
    ("c_d → Spot", "n=3"): _t((2.14, 2.32), (0.60, 0.08), (0.92, 0.38)),
    ("c_s → Spot", "n=3"): _t((0.99, 0.76), (0.85, 0.18), (0.66, 0.07)),
    ("c_v → Spot", "n=3"): _t((0.84, 0.43), (0.60, 0.13), (0.60, 0.17)),
    ("Overall", "n=3"): _t((1.32, 1.17), (0.68, 0.13), (0.73, 0.21)),
}


@dataclass(frozen=True)
class Sizes:
    """The knobs that differ between a full protocol and its ``--quick`` and ``--smoke`` forms."""

    scenarios: int
    scarab_pool: PoolSpec
    spot_pool: PoolSpec
    counts: dict[str, dict[str, int]]
    epochs: dict[str, int]
    pioneer_costs: tuple[str, ...]
    pioneer_k: tuple[int, ...]
    efficiency_direct: tuple[int, ...]
    efficiency_transfer: tuple[int, ...]


FULL = Sizes(
    scenarios=5,
    scarab_pool=PoolSpec(SCARAB, seed=1, runs=40),
    spot_pool=PoolSpec(SPOT, seed=2, runs=30),
    counts={"table1": {"test": 5, "teacher": 12, "student": 5},
            "table3": {"teacher": 5, "student": 6, "test": 5},
            "table4": {"teacher": 5, "student": 1, "test": 3},
            "pioneer": {"teacher": 12, "teacher_spot": 5, "student": 3, "test": 10},
            "efficiency": {"test": 5, "teacher": 12, "student": 5, "student_extra": 10}},
    epochs={"table1": 300, "table2": 600, "table3": 300, "table4": 100, "pioneer": 300, "efficiency": 300},
    pioneer_costs=("difference", "slope", "velocity"),
    pioneer_k=(1, 2, 3),
    efficiency_direct=(1, 2, 3, 4, 5, 6, 10, 15),
    efficiency_transfer=(1, 2, 5),
)
QUICK = Sizes(
    scenarios=3,
    scarab_pool=PoolSpec(SCARAB, seed=1, runs=12, duration_s=40.0, size_m=12.0),
    spot_pool=PoolSpec(SPOT, seed=2, runs=8, duration_s=40.0, size_m=12.0),
    counts={"table1": {"test": 2, "teacher": 4, "student": 2},
            "table3": {"teacher": 2, "student": 2, "test": 2},
            "table4": {"teacher": 2, "student": 1, "test": 2},
            "pioneer": {"teacher": 3, "teacher_spot": 2, "student": 2, "test": 4},
            "efficiency": {"test": 2, "teacher": 4, "student": 2, "student_extra": 4}},
    epochs={"table1": 15, "table2": 30, "table3": 15, "table4": 5, "pioneer": 15, "efficiency": 15},
    pioneer_costs=("velocity",),
    pioneer_k=(1, 2),
    efficiency_direct=(1, 2, 3, 4, 6),
    efficiency_transfer=(1, 2),
)
# Every step at the least work: two scenarios (a mean and a std, and a reduced --scenarios 1),
# two student runs (auto's cross-fitting needs two validation groups), one test run, pools of
# 20 s runs on 8 m terrains, 2-4 epochs (Table 2's two groups still differ).
SMOKE = Sizes(
    scenarios=2,
    scarab_pool=PoolSpec(SCARAB, seed=1, runs=7, duration_s=20.0, size_m=8.0),
    spot_pool=PoolSpec(SPOT, seed=2, runs=5, duration_s=20.0, size_m=8.0),
    counts={"table1": {"test": 1, "teacher": 2, "student": 2},
            "table3": {"teacher": 2, "student": 2, "test": 1},
            "table4": {"teacher": 2, "student": 1, "test": 1},
            "pioneer": {"teacher": 2, "teacher_spot": 2, "student": 2, "test": 2},
            "efficiency": {"test": 1, "teacher": 2, "student": 2, "student_extra": 2}},
    epochs={"table1": 2, "table2": 4, "table3": 2, "table4": 2, "pioneer": 2, "efficiency": 2},
    pioneer_costs=("velocity",),
    pioneer_k=(1, 2),
    efficiency_direct=(1, 2, 4),
    efficiency_transfer=(1, 2),
)
PRESETS = {"full": FULL, "quick": QUICK, "smoke": SMOKE}


def preset_flag(preset: str) -> str:
    """The ``terrex experiment`` option that selects ``preset`` (with its leading space; none for ``full``)."""
    return "" if preset == "full" else f" --{preset}"


def _draws(sizes: Sizes, name: str, pools: dict[str, str]) -> tuple[Draw, ...]:
    return tuple(Draw(role, pools[role], count) for role, count in sizes.counts[name].items())


def table1(sizes: Sizes) -> Protocol:
    epochs = sizes.epochs["table1"]
    rows = tuple(Row(f"{SHORT[t]} → {SHORT[s]}", "", scarab_spec(t), scarab_spec(s), epochs) for t, s in _pairs())
    c = sizes.counts["table1"]
    return Protocol(
        name="table1", title="Table 1 — Scarab II, transfer between cost methods",
        description=(f"Scarab II teacher and student with different cost methods (all 6 ordered pairs of "
                     f"c_d, c_s, c_v). Per scenario {c['test']} test, {c['teacher']} teacher and "
                     f"{c['student']} student runs drawn at random (disjoint) from a pool of "
                     f"{sizes.scarab_pool.runs} simulated Scarab II runs; {epochs} epochs; w = 8; channels "
                     f"elevation, a, b. One draw per scenario serves all six pairs."),
        pools={SCARAB: sizes.scarab_pool}, draws=_draws(sizes, "table1", {r: SCARAB for r in c}),
        scenarios=sizes.scenarios, rows=rows, scenario_seed="table1", thesis=THESIS_TABLE1,
        figure_row=("c_v → c_s", ""))


def table2(sizes: Sizes) -> Protocol:
    base = table1(sizes)
    rows = tuple(Row("c_v → c_s", f"{epochs} epochs", scarab_spec("velocity"), scarab_spec("slope"), epochs)
                 for epochs in (sizes.epochs["table1"], sizes.epochs["table2"]))
    return replace(base, name="table2", title="Table 2 — c_v → c_s, 300 vs 600 epochs",
                   description=("The c_v → c_s transfer of Table 1 on the same scenarios (same draws), every "
                                f"model (teacher included) trained for {rows[0].epochs} or {rows[1].epochs} epochs "
                                "(the recipe without early stopping: fixed epochs)."),
                   rows=rows, recipe=dict(FIXED_EPOCHS), thesis=dict(zip((row.key for row in rows), THESIS_TABLE2.values())), groups=tuple(row.group for row in rows),
                   figure_row=rows[-1].key)


CHANNEL_GROUPS = (("n=1", ("elevation",)), ("n=3", ("elevation", "a", "b")))


def _between_robots(sizes: Sizes, name: str, title: str, description: str, rows: tuple[Row, ...],
                    teacher_pool: str, student_pool: str, thesis: dict, figure_row: tuple[str, str]) -> Protocol:
    """A Spot ↔ Scarab II protocol: teacher runs from one pool, student and test runs from the other."""
    return Protocol(
        name=name, title=title, description=description, pools={SCARAB: sizes.scarab_pool, SPOT: sizes.spot_pool},
        draws=_draws(sizes, name, {"teacher": teacher_pool, "student": student_pool, "test": student_pool}),
        scenarios=sizes.scenarios, rows=rows, scenario_seed=name, thesis=thesis,
        groups=tuple(group for group, _ in CHANNEL_GROUPS), figure_row=figure_row)


def table3(sizes: Sizes) -> Protocol:
    epochs = sizes.epochs["table3"]
    rows = tuple(Row(f"Spot → {SHORT[s]}", group, spot_spec(), scarab_spec(s, channels), epochs)
                 for group, channels in CHANNEL_GROUPS for s in SCARAB_COSTS)
    c = sizes.counts["table3"]
    description = (f"Spot teacher (angle cost, w = 16, elevation) trained on {c['teacher']} runs drawn from "
                   f"{sizes.spot_pool.runs} simulated Spot runs; Scarab II student (c_d, c_s, c_v; w = 8) with "
                   f"{c['student']} runs, tested on {c['test']} other runs, drawn from {sizes.scarab_pool.runs} "
                   f"simulated Scarab II runs; {epochs} epochs. Student channels n = 1 (elevation: same feature "
                   f"channels as the teacher, no adapter) and n = 3 (elevation, a, b: name-aware 1 × 1 adapter).")
    return _between_robots(sizes, "table3", "Table 3 — Spot → Scarab II", description, rows, SPOT, SCARAB,
                           THESIS_TABLE3, ("Spot → c_s", "n=1"))


def table4(sizes: Sizes) -> Protocol:
    epochs = sizes.epochs["table4"]
    rows = tuple(Row(f"{SHORT[t]} → Spot", group, scarab_spec(t, channels), spot_spec(), epochs)
                 for group, channels in CHANNEL_GROUPS for t in SCARAB_COSTS)
    c = sizes.counts["table4"]
    description = (f"Scarab II teachers (c_d, c_s, c_v; w = 8) with n = 1 (elevation) or n = 3 (elevation, a, b) "
                   f"channels trained on {c['teacher']} runs drawn from {sizes.scarab_pool.runs} simulated Scarab II "
                   f"runs; Spot student (angle, w = 16, elevation; n = 3 teachers get a name-aware adapter) with "
                   f"{c['student']} run, tested on {c['test']} other runs drawn from {sizes.spot_pool.runs} simulated "
                   f"Spot runs; {epochs} epochs. One direct model per scenario serves both groups, as in the thesis.")
    return _between_robots(sizes, "table4", "Table 4 — Scarab II → Spot", description, rows, SCARAB, SPOT,
                           THESIS_TABLE4, ("c_s → Spot", "n=1"))


def pioneer(sizes: Sizes) -> Protocol:
    epochs = sizes.epochs["pioneer"]
    rows = []
    for k in sizes.pioneer_k:
        for cost in sizes.pioneer_costs:
            rows.append(Row(f"Scarab II → {SHORT[cost]}", f"k={k}", scarab_spec(cost, ("elevation",)),
                            pioneer_spec(cost), epochs, student_count=k))
            rows.append(Row(f"Spot → {SHORT[cost]}", f"k={k}", spot_spec(), pioneer_spec(cost), epochs,
                            teacher_role="teacher_spot", student_count=k))
    c = sizes.counts["pioneer"]
    return Protocol(
        name="pioneer", title="Pioneer 3AT — simulated legged teachers → real public wheeled runs",
        description=(f"Teachers trained on simulated runs: Scarab II ({c['teacher']} runs, the student's cost "
                     f"method, elevation only, w = 8) and Spot ({c['teacher_spot']} runs, angle, w = 16). Student: "
                     f"the Pioneer 3AT with k of {c['student']} public runs (chavez2018, corrected heights; nested "
                     f"draws), tested on {c['test']} other public runs on heightmaps none of the scenario's "
                     f"student runs drove; {epochs} epochs at most; w = 8; elevation."),
        pools={SCARAB: sizes.scarab_pool, SPOT: sizes.spot_pool, PIONEER_POOL: PIONEER_POOL},
        draws=tuple(replace(draw, avoid="student") if draw.role == "test" else draw for draw in _draws(
            sizes, "pioneer", {"teacher": SCARAB, "teacher_spot": SPOT, "student": PIONEER_POOL, "test": PIONEER_POOL})),
        scenarios=sizes.scenarios, rows=tuple(rows), scenario_seed="pioneer",
        groups=tuple(f"k={k}" for k in sizes.pioneer_k), figure_row=(f"Scarab II → {SHORT[sizes.pioneer_costs[-1]]}", "k=1"))


EFFICIENCY_PAIRS = (("velocity", "slope"), ("slope", "difference"), ("difference", "velocity"))


def efficiency(sizes: Sizes) -> Protocol:
    epochs = sizes.epochs["efficiency"]
    rows = []
    for teacher_cost, cost in EFFICIENCY_PAIRS:
        label = f"{SHORT[teacher_cost]} → {SHORT[cost]}"
        for n in sorted(set(sizes.efficiency_direct) | set(sizes.efficiency_transfer)):
            teacher = scarab_spec(teacher_cost) if n in sizes.efficiency_transfer else None
            rows.append(Row(label, f"k={n}", teacher, scarab_spec(cost), epochs, student_count=n))
    c = sizes.counts["efficiency"]
    return Protocol(
        name="efficiency", title="Data efficiency — transfer with k runs against direct with more",
        description=(f"Scarab II, pairs {', '.join(f'{SHORT[t]} → {SHORT[s]}' for t, s in EFFICIENCY_PAIRS)}, on "
                     f"Table 1's scenarios: the same test, teacher and student runs (so k = {c['student']} is "
                     f"Table 1's setting), plus {c['student_extra']} further student runs drawn from the rest of "
                     f"the pool; the student gets the first k of its runs (nested). Direct for k in "
                     f"{list(sizes.efficiency_direct)}, transfer for k in {list(sizes.efficiency_transfer)}; "
                     f"{epochs} epochs."),
        pools={SCARAB: sizes.scarab_pool}, draws=_draws(sizes, "efficiency", {r: SCARAB for r in c}),
        scenarios=sizes.scenarios, rows=tuple(rows), scenario_seed="table1",
        groups=tuple(f"k={n}" for n in sorted(set(sizes.efficiency_direct) | set(sizes.efficiency_transfer))),
        figure_row=("c_v → c_s", "k=1"))


PROTOCOLS = {"table1": table1, "table2": table2, "table3": table3, "table4": table4, "pioneer": pioneer,
             "efficiency": efficiency}


ROBOT_DEFAULT = "default"   # --architecture default: each robot's (costmodel.learn.recipe.DEFAULT_ARCHITECTURES)
THESIS_NETWORK = "terrex-cnn-v1"


def get_protocol(name: str, *, preset: str = "full", architecture: str | None = None) -> Protocol:
    """The protocol ``name`` (one of :data:`PROTOCOLS`) at the sizes of ``preset`` (a name of
    :data:`PRESETS`: ``full``, ``quick``, ``smoke``); ``architecture``: the models' (None or
    ``terrex-cnn-v1``: the thesis network; another id of ``costmodel.learn.recipe.ARCHITECTURE_IDS``;
    ``"default"``: each robot's)."""
    from costmodel.core.errors import TerrexError
    from costmodel.learn.recipe import ARCHITECTURE_IDS

    if name not in PROTOCOLS:
        raise TerrexError(f"unknown experiment {name!r} (known: {', '.join(PROTOCOLS)})")
    if preset not in PRESETS:
        raise TerrexError(f"unknown preset {preset!r} (known: {', '.join(PRESETS)})")
    if architecture is not None and architecture not in (*ARCHITECTURE_IDS, ROBOT_DEFAULT):
        raise TerrexError(f"unknown architecture {architecture!r} (known: {', '.join(ARCHITECTURE_IDS)}, "
                          f"{ROBOT_DEFAULT})")
    protocol = PROTOCOLS[name](PRESETS[preset])
    # the thesis network named is the protocols' own: the same trainings (task keys), the same cache
    return protocol if architecture in (None, THESIS_NETWORK) else replace(protocol, architecture=architecture)
