"""The student's runs split into fit and validation runs: held-out terrain where there is
more than one, a held-out stretch of time where there is a single run."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from costmodel.core.errors import TerrexError
from costmodel.core.run import Run, Trajectory
from costmodel.learn.splits import validation_split


def chunk_run(run: Run, chunks: int) -> list[Run]:
    """``run`` cut into ``chunks`` consecutive pieces of (nearly) equal length, each a Run on
    the same map (costs were computed on the whole trajectory and are kept as they are)."""
    bounds = np.linspace(0, len(run.trajectory), chunks + 1).round().astype(int)
    pieces = []
    tr = run.trajectory
    for k, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:])):
        if hi <= lo:
            continue
        part = Trajectory(t=tr.t[lo:hi], x=tr.x[lo:hi], y=tr.y[lo:hi], z=tr.z[lo:hi], roll=tr.roll[lo:hi],
                          pitch=tr.pitch[lo:hi], yaw=tr.yaw[lo:hi], v_cmd=tr.v_cmd[lo:hi],
                          feet=None if tr.feet is None else tr.feet[lo:hi])
        pieces.append(Run(robot=run.robot, area=run.area, source=f"{run.source}#chunk{k}", map=run.map,
                          trajectory=part, costs={m: c[lo:hi] for m, c in run.costs.items()}, c_max=run.c_max))
    return pieces


def student_split(runs: Sequence[Run], val_fraction: float, seed: int) -> tuple[list[Run], list[Run], str]:
    """``(fit runs, validation runs, how)`` of the student's ``runs``, the same for every
    candidate (direct, T0, T4, T8) so that they are compared on equal terms.

    Several runs: :func:`costmodel.learn.splits.validation_split` — ``round(val_fraction · n)``
    of the runs' terrains (at least one) held out whole, drawn with ``seed``. One run: its
    last ``1/round(1/val_fraction)`` of time (the last of that many contiguous chunks) is the
    validation run, so early stopping, the fall-back toward the constant and the automatic
    choice still have data the model did not fit (contiguous: the nearly identical windows
    of neighbouring poses rarely straddle the boundary). ``val_fraction`` 0: no validation."""
    runs = list(runs)
    fit_runs, val_runs, how = validation_split(runs, val_fraction, seed)
    if val_runs or val_fraction == 0 or len(runs) != 1:
        return fit_runs, val_runs, how
    pieces = chunk_run(runs[0], max(2, round(1.0 / val_fraction)))
    if len(pieces) < 2:
        raise TerrexError("the student's run is too short to hold out a stretch of it for validation")
    return pieces[:-1], pieces[-1:], f"the last {len(pieces[-1].trajectory)} poses of the one run"
