"""bench/service.py's workload, shared by the service benches (bench/service_ab.py,
bench/loop_cpu.py): the 512² synthetic maps, the model, the start/goal pairs."""

from __future__ import annotations

import base64
from pathlib import Path

import numpy as np

SIZE = 512
RESOLUTION = 0.075
LOAD_PAIRS = 20000  # more than a 30 s load run posts: no goal repeats


def synthetic_map(seed: int) -> dict:
    """A 512² map with smooth elevation (m) and colour (Lab a, b) layers, as base64 JSON."""
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    layers = {"elevation": gaussian_filter(rng.standard_normal((SIZE, SIZE)), 6) * 2.0,
              "a": gaussian_filter(rng.standard_normal((SIZE, SIZE)), 10) * 40.0,
              "b": gaussian_filter(rng.standard_normal((SIZE, SIZE)), 10) * 40.0}
    return {"resolution": RESOLUTION, "origin": [0.0, 0.0], "frame": "map",
            "layers": {name: {"dtype": "float32", "shape": [SIZE, SIZE],
                              "base64": base64.b64encode(values.astype("<f4").tobytes()).decode()}
                       for name, values in layers.items()}}


def train_model(folder: Path) -> Path:
    from costmodel import train
    from costmodel.sim import simulate_runs

    runs = simulate_runs("scarab2", 2, 0)
    # the thesis network: its costmap has one bin, as the OMPL and plan figures of earlier runs had
    return train(runs[:1], robot="scarab2", cost="velocity", epochs=1, val_runs=runs[1:],
                 architecture_id="terrex-cnn-v1").save(folder)


def queries(n: int, seed: int) -> list[tuple[dict, dict]]:
    rng = np.random.default_rng(seed)
    span = SIZE * RESOLUTION
    points = rng.uniform(0.05 * span, 0.95 * span, size=(n, 4))
    return [({"x": a, "y": b}, {"x": c, "y": d}) for a, b, c, d in points.tolist()]


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")
