"""A 1024² ``p_stuck`` costmap against its cost costmap, side by side in one run; one JSON line.

    python bench/p_stuck_costmap.py [--frame map|robot] [--architecture terrex-cnn-v1|terrex-fourier-v1]
                                    [--stack] [--rounds 5]

Two models of scarab2 with the same recipe (``--architecture``, default terrex-cnn-v1; the robot's
default window; ``--frame robot``: robot-frame windows, K = 16 heading bins, ``heading="min"``;
terrex-fourier-v1: the heading-aware network, the Pioneer's default classifier, map frame, its
costmap the minimum over its heading bins as ``score`` gives it), trained one epoch on the
same simulated runs (the time does not depend on the weights): the cost model (``velocity``)
and the traversability classifier (``traversable``, ``costmodel.learn.classify``; ``--stack``: with a
logistic stack of its score and the geometric features, ``costmodel.model.stacked``, fitted on the
training runs' poses — the seven features where the network has heading bins, roughness alone for
a map-frame ``terrex-cnn-v1`` — as ``terrex train`` stores one where it is chosen). Each scores
a simulated 1024 × 1024 map through ``costmodel.model.costmaps.score`` in turn, ``rounds``
times; keys ``seconds_cost``, ``seconds_p_stuck`` (medians), ``p_stuck_over_cost`` (their
ratio), and the same in CPU seconds of this process (``cpu_p_stuck_over_cost``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frame", choices=("map", "robot"), default="map")
    parser.add_argument("--architecture", choices=("terrex-cnn-v1", "terrex-fourier-v1"), default="terrex-cnn-v1")
    parser.add_argument("--stack", action="store_true", help="the classifier with a stack (its P as the product scores it)")
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()

    import costmodel
    from costmodel.model.costmaps import score
    from costmodel.sim import generate_terrain, simulate_runs

    runs = simulate_runs("scarab2", 2, 5, size_m=10.0)
    options = {"window_frame": args.frame, "patience": None, "fallback": None, "architecture_id": args.architecture}
    models = {name: costmodel.train(runs, robot="scarab2", cost=cost, epochs=1, **options)
              for name, cost in (("cost", "velocity"), ("p_stuck", "traversable"))}
    if args.stack:
        from costmodel.core.robots import get_robot
        from costmodel.learn.stacking import fitted_head, stack_poses
        from costmodel.model.stacked import stacked

        classifier, footprint = models["p_stuck"], get_robot("scarab2").footprint
        name = "stack" if classifier.headings > 1 else "stack_roughness"
        head = fitted_head(name, [stack_poses(classifier, runs, footprint)], footprint)
        if head is None:
            raise SystemExit(f"the {name} fit of the one-epoch classifier has weights no card can hold")
        models["p_stuck"] = stacked(classifier, head, {"chosen": name})
    terrain = generate_terrain(9, size_m=1024 * 0.075).map
    wall: dict[str, list[float]] = {name: [] for name in models}
    cpu: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(args.rounds):
        for name, model in models.items():
            started, started_cpu = time.perf_counter(), time.process_time()
            found = score(model, terrain)
            wall[name].append(time.perf_counter() - started)
            cpu[name].append(time.process_time() - started_cpu)
            assert found.mean.shape == terrain.shape
    med = {name: statistics.median(values) for name, values in wall.items()}
    med_cpu = {name: statistics.median(values) for name, values in cpu.items()}
    print(json.dumps({"frame": args.frame, "architecture": args.architecture, "stack": args.stack, "shape": list(terrain.shape), "rounds": args.rounds,
                      "seconds_cost": round(med["cost"], 4), "seconds_p_stuck": round(med["p_stuck"], 4),
                      "p_stuck_over_cost": round(med["p_stuck"] / med["cost"], 3),
                      "cpu_p_stuck_over_cost": round(med_cpu["p_stuck"] / med_cpu["cost"], 3)}))


if __name__ == "__main__":
    main()
