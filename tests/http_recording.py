"""Record the answers of a real ``terrex serve`` to a fixed set of requests, and compare two
recordings: the check that a refactoring changed no HTTP answer (issue 24).

    python tests/http_recording.py record before.json     # on the old code
    python tests/http_recording.py record after.json      # on the new code
    python tests/http_recording.py compare before.json after.json

The requests (about 60) cover maps in several formats, costmaps in every format and every
heading and layer selection (a map-frame model, a robot-frame model with K heading bins,
``builtin:geometric``, an ensemble's σ, a resampled map with and without ``resample_back``),
plans with every grid method and objective and an OMPL one, models, robots (a custom one,
trained for by a job, the job an ensemble), datasets, jobs and errors. The models are
trained here, deterministically (seeded, one torch thread), so a change of the training code
shows as changed answers too.

Each answer is kept as its status, its content type, a few headers and its body: JSON and
text bodies as text with what legitimately differs between two runs masked (times, durations,
job ids: :func:`mask`), binary bodies (npy, png, mcap, weights) as their sha256. ``compare``
prints every answer that differs and exits 1 if any does.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import io
import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
START_TIMEOUT_S = 120.0
JOB_TIMEOUT_S = 600.0
# JSON fields whose values are wall-clock times or durations (masked in every answer)
TIMED = ("created", "updated", "started", "finished", "seconds", "elapsed", "time", "timestamp")
_TIMED = re.compile(r'"(' + "|".join(TIMED) + r')":\s?("[^"]*"|-?[0-9][0-9.eE+-]*|null)')
TEXT_TYPES = ("application/json", "application/problem+json", "text/")
KEPT_HEADERS = ("content-type", "location", "content-disposition", "retry-after")


def mask(text: str, job_ids: list[str]) -> str:
    """``text`` with times and durations (:data:`TIMED` fields) and the given job ids masked."""
    text = _TIMED.sub(lambda m: f'"{m[1]}":"<masked>"', text)
    for k, job in enumerate(job_ids):
        text = text.replace(job, f"<job-{k}>")
    return text


class Server:
    """``terrex serve --no-seed`` over ``data_dir`` on a free port, in a child process."""

    def __init__(self, data_dir: Path) -> None:
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            self.port = sock.getsockname()[1]
        self.log = data_dir.parent / "server.log"
        env = {**os.environ, "TERREX_JOB_THREADS": "1"}
        command = [sys.executable, "-m", "app.cli.main", "serve", "--port", str(self.port), "--data-dir",
                   str(data_dir), "--no-seed", "--log-level", "warning"]
        with open(self.log, "ab") as log:
            self.process = subprocess.Popen(command, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)

    def wait_live(self, client) -> None:
        import httpx

        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"terrex serve exited: {self.log.read_text()[-2000:]}")
            try:
                if client.get("/v2/health/live", timeout=1).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        raise RuntimeError(f"terrex serve did not come up in {START_TIMEOUT_S} s")

    def children(self) -> list[int]:
        """The server's child processes (its job workers and pools), from /proc."""
        found = []
        for task in Path(f"/proc/{self.process.pid}/task").glob("*"):
            try:
                found += [int(pid) for pid in (task / "children").read_text().split()]
            except OSError:
                continue
        return found

    def stop(self) -> None:
        """SIGTERM, and SIGKILL for any of its child processes still alive after it ended (its
        OMPL pool's processes may outlive it: none may outlive the recording)."""
        if self.process.poll() is None:
            children = self.children()
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(30)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(10)
            for pid in children:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass


class Recorder:
    """Sends requests and keeps their answers by name, in order."""

    def __init__(self, client) -> None:
        self.client = client
        self.answers: dict[str, dict] = {}
        self.job_ids: list[str] = []

    def __call__(self, name: str, method: str, path: str, **kwargs):
        response = self.client.request(method, path, **kwargs)
        kind = response.headers.get("content-type", "")
        entry = {"method": method, "path": path, "status": response.status_code,
                 "headers": {key: response.headers[key] for key in KEPT_HEADERS if key in response.headers}}
        if kind.startswith(TEXT_TYPES):
            entry["body"] = response.text
        else:
            entry["sha256"] = hashlib.sha256(response.content).hexdigest()
            entry["bytes"] = len(response.content)
        if name in self.answers:
            raise ValueError(f"two requests named {name!r}")
        self.answers[name] = entry
        return response

    def masked(self) -> dict[str, dict]:
        """Every answer with times and job ids masked (:func:`mask`)."""
        return {name: {**entry, "path": mask(entry["path"], self.job_ids),
                       **({"body": mask(entry["body"], self.job_ids)} if "body" in entry else {}),
                       "headers": {key: mask(value, self.job_ids) for key, value in entry["headers"].items()}}
                for name, entry in self.answers.items()}


def wait_for_job(client, location: str) -> None:
    deadline = time.monotonic() + JOB_TIMEOUT_S
    while time.monotonic() < deadline:
        if client.get(location).json()["state"] in ("succeeded", "failed", "cancelled"):
            return
        time.sleep(0.2)
    raise RuntimeError(f"job {location} did not end in {JOB_TIMEOUT_S} s")


def native_map(terrain) -> dict:
    import numpy as np

    def rows(values):
        return [[None if np.isnan(v) else round(float(v), 5) for v in row] for row in values]
    return {"resolution": terrain.resolution, "origin": [terrain.origin_x, terrain.origin_y], "frame": "map",
            "layers": {name: rows(values) for name, values in terrain.layers.items()}}


def fixtures(folder: Path) -> dict:
    """Run files, maps and trained models the requests use (deterministic)."""
    import numpy as np
    import torch

    from costmodel import TerrainMap, train, write_map, write_run
    from costmodel.core.resample import resample
    from costmodel.sim import simulate_runs

    torch.set_num_threads(1)
    scarab = simulate_runs("scarab2", 3, 7, size_m=6.0)
    spot = simulate_runs("spot", 2, 7, size_m=6.0)
    rover = [dataclasses.replace(run, robot="rover", costs={"velocity": run.costs["velocity"]}) for run in scarab]
    files = {"scarab2": [write_run(folder / f"scarab2-{k}.h5", run) for k, run in enumerate(scarab)],
             "rover": [write_run(folder / f"rover-{k}.h5", run) for k, run in enumerate(rover)]}
    models = {
        "scarab2": train(scarab[:2], robot="scarab2", cost="velocity", epochs=2, val_runs=scarab[2:]).save(
            folder / "scarab2-model"),
        "spot": train(spot[:1], robot="spot", cost="angle", epochs=2, val_runs=spot[1:], window_frame="robot",
                      name="spot-robot-frame").save(folder / "spot-model"),
    }
    terrain = scarab[0].map
    crop = TerrainMap({name: values[8:56, 4:60] for name, values in terrain.layers.items()}, terrain.resolution,
                      terrain.origin_x, terrain.origin_y, terrain.frame)
    fine = resample(crop, 0.05)
    elevation = crop.layer("elevation")
    grey = np.clip((elevation - np.nanmin(elevation)) / max(float(np.nanmax(elevation) - np.nanmin(elevation)), 1e-6)
                   * 255, 0, 255)
    png = io.BytesIO()
    from PIL import Image

    Image.fromarray(np.nan_to_num(grey[::-1], nan=0).astype(np.uint8)).save(png, format="PNG")
    return {"files": files, "models": models, "crop": crop, "spot_map": spot[0].map, "fine": fine,
            "fine_file": write_map(folder / "fine.h5", fine), "png": png.getvalue(),
            "points": np.column_stack([np.random.default_rng(3).uniform(0, 3, (400, 2)),
                                       np.random.default_rng(4).uniform(0, 0.2, 400)])}


def gridmap_message(terrain) -> dict:
    from costmodel.ros import outputs as ros_outputs

    return ros_outputs.costmap_message("grid_map", terrain.layer("elevation"), terrain)


def upload(record: Recorder, name: str, label: str, folder: Path):
    files = {"weights": ("model.safetensors", (folder / "model.safetensors").read_bytes(), "application/octet-stream"),
             "card": ("card.json", (folder / "card.json").read_bytes(), "application/json")}
    return record(label, "POST", f"/v1/models/{name}/versions", files=files)


def requests(record: Recorder, data: dict) -> None:
    """The requests, in order (each answer named)."""
    import numpy as np

    record("live", "GET", "/v2/health/live")
    record("robots", "GET", "/v1/robots")
    record("robot-spot", "GET", "/v1/robots/spot")
    rover = {"kind": "wheeled", "channels": ["elevation"], "cost_methods": ["velocity"], "footprint": [0.5, 0.4],
             "resolution": 0.075}
    record("robot-put-custom", "PUT", "/v1/robots/rover", json=rover)
    record("robot-put-again", "PUT", "/v1/robots/rover", json=rover)
    record("robot-put-bad-window", "PUT", "/v1/robots/tiny", json={**rover, "window": 4})
    record("robot-put-builtin-change", "PUT", "/v1/robots/spot", json={**rover})

    scarab = upload(record, "scarab2", "model-upload-scarab2", data["models"]["scarab2"]).json()
    record("alias-scarab2", "PUT", "/v1/models/scarab2/aliases/default", json={"version": scarab["version"]})
    spot = upload(record, "spot", "model-upload-spot", data["models"]["spot"]).json()
    record("alias-spot", "PUT", "/v1/models/spot/aliases/default", json={"version": spot["version"]})
    record("models", "GET", "/v1/models")
    record("model-version", "GET", "/v1/models/scarab2/versions/1")
    record("model-weights", "GET", "/v1/models/scarab2/versions/default/weights")
    record("model-card", "GET", "/v1/models/spot/versions/1/card")
    record("model-missing", "GET", "/v1/models/nobody")

    crop = data["crop"]
    native = record("map-native-json", "POST", "/v1/maps", json=native_map(crop)).json()["id"]
    record("map-native-again", "POST", "/v1/maps", json=native_map(crop))
    gridmap = record("map-gridmap-json", "POST", "/v1/maps", json=gridmap_message(crop)).json()["id"]
    fine = record("map-hdf5", "POST", "/v1/maps", content=data["fine_file"].read_bytes(),
                  headers={"content-type": "application/x-hdf5"}).json()["id"]
    record("map-png", "POST", "/v1/maps", files={"file": ("height.png", data["png"], "image/png")},
           data={"resolution": "0.075", "height_scale": "0.01"})
    buffer = io.BytesIO()
    np.save(buffer, data["points"])
    record("map-npy-points", "POST", "/v1/maps", files={"file": ("points.npy", buffer.getvalue(), "application/x-npy")},
           data={"resolution": "0.1"})
    spot_map = record("map-spot", "POST", "/v1/maps", json=native_map(data["spot_map"])).json()["id"]
    record("map-bad-json", "POST", "/v1/maps", content=b"{not json", headers={"content-type": "application/json"})
    record("map-unsupported-type", "POST", "/v1/maps", content=b"x", headers={"content-type": "text/plain"})
    record("maps", "GET", "/v1/maps")
    record("map-get", "GET", f"/v1/maps/{native}")
    record("map-layer", "GET", f"/v1/maps/{native}/layers/elevation")
    record("map-layer-missing", "GET", f"/v1/maps/{native}/layers/nothing")

    scarab_costmap = record("costmap-robot-default", "POST", "/v1/costmaps",
                            json={"map_id": native, "robot": "scarab2"}).json()
    record("costmap-robot-cached", "POST", "/v1/costmaps", json={"map_id": native, "robot": "scarab2"})
    record("costmap-gridmap-map", "POST", "/v1/costmaps", json={"map_id": gridmap, "model": "builtin:geometric",
                                                               "robot": "pioneer3at"})
    geometric = record("costmap-geometric-spot", "POST", "/v1/costmaps",
                       json={"map_id": spot_map, "model": "builtin:geometric", "robot": "spot", "heading": 3}).json()
    oriented = record("costmap-robot-frame", "POST", "/v1/costmaps",
                      json={"map_id": spot_map, "model": "spot@default", "heading": "all"}).json()
    resampled = record("costmap-resampled", "POST", "/v1/costmaps",
                       json={"map_id": fine, "robot": "scarab2"}).json()
    back = record("costmap-resampled-back", "POST", "/v1/costmaps",
                  json={"map_id": fine, "robot": "scarab2", "resample_back": True}).json()
    record("costmap-inline-map", "POST", "/v1/costmaps", json={"map": native_map(crop), "model": "scarab2@1"})
    record("costmap-wrong-robot", "POST", "/v1/costmaps", json={"map_id": native, "model": "spot@1",
                                                               "robot": "scarab2"})
    record("costmap-missing-channels", "POST", "/v1/costmaps", json={"map_id": spot_map, "robot": "scarab2"})
    record("costmap-unknown-map", "POST", "/v1/costmaps", json={"map_id": "0" * 64, "robot": "scarab2"})

    for costmap, label in ((scarab_costmap, "scarab2"), (resampled, "resampled"), (back, "back")):
        link = f"/v1/costmaps/{costmap['id']}"
        record(f"get-{label}", "GET", link)
        for fmt in ("json", "npy", "png", "occupancy_grid", "nav2_costmap", "grid_map", "grid_map_ros1", "mcap"):
            record(f"get-{label}-{fmt}", "GET", link, params={"format": fmt})
    link = f"/v1/costmaps/{scarab_costmap['id']}"
    record("get-nav2-inflated", "GET", link, params={"format": "nav2_costmap", "inflate": "0.2", "lethal": "6"})
    record("get-occupancy-free-lethal", "GET", link, params={"format": "occupancy_grid", "free": "2", "lethal": "5"})
    record("get-bad-lethal", "GET", link, params={"format": "occupancy_grid", "free": "5", "lethal": "2"})
    record("get-sigma-single", "GET", link, params={"format": "npy", "layer": "sigma"})
    for costmap, label in ((oriented, "oriented"), (geometric, "geometric")):
        link = f"/v1/costmaps/{costmap['id']}"
        for heading in ("min", "0", "5", "all"):
            record(f"get-{label}-heading-{heading}", "GET", link, params={"format": "npy", "heading": heading})
        record(f"get-{label}-json-heading-2", "GET", link, params={"format": "json", "heading": "2"})
        record(f"get-{label}-png-heading-7", "GET", link, params={"format": "png", "heading": "7"})
        record(f"get-{label}-grid-map-heading-1", "GET", link, params={"format": "grid_map", "heading": "1"})
        record(f"get-{label}-heading-16", "GET", link, params={"format": "npy", "heading": "16"})
        record(f"get-{label}-all-json", "GET", link, params={"format": "json", "heading": "all"})
        record(f"get-{label}-description-all", "GET", link, params={"heading": "all"})
    record("costmaps", "GET", "/v1/costmaps")

    start, goal = {"x": 0.6, "y": 0.6}, {"x": 3.4, "y": 2.9}
    plans = {"astar": {}, "dijkstra": {"method": "dijkstra"}, "cost-distance": {"objective": "cost_distance"},
             "four": {"connectivity": 4}, "no-corners": {"corner_cutting": False},
             "unknown-lethal": {"unknown_cost": 20.0, "lethal": 8.0}}
    for label, options in plans.items():
        record(f"plan-{label}", "POST", "/v1/plans", json={"map_id": native, "robot": "scarab2", "start": start,
                                                          "goal": goal, **options})
    record("plan-costmap-id", "POST", "/v1/plans", json={"costmap_id": scarab_costmap["id"], "start": start,
                                                        "goal": goal})
    record("plan-path", "POST", "/v1/plans", params={"format": "path"},
           json={"costmap_id": scarab_costmap["id"], "start": start, "goal": goal})
    record("plan-path-ros1", "POST", "/v1/plans", params={"format": "path_ros1"},
           json={"costmap_id": scarab_costmap["id"], "start": start, "goal": goal})
    record("plan-oriented", "POST", "/v1/plans", json={"map_id": spot_map, "robot": "spot", "start": start,
                                                      "goal": goal})
    record("plan-oriented-geometric", "POST", "/v1/plans", json={"map_id": spot_map, "robot": "spot",
                                                                "model": "builtin:geometric", "start": start,
                                                                "goal": goal, "objective": "cost_distance"})
    record("plan-robots", "POST", "/v1/plans", json={"map_id": spot_map, "robots": ["spot", "pioneer3at"],
                                                    "model": "builtin:geometric", "start": start, "goal": goal})
    record("plan-resampled", "POST", "/v1/plans", json={"map_id": fine, "robot": "scarab2", "start": start,
                                                       "goal": goal})
    record("plan-ompl", "POST", "/v1/plans", json={"map_id": native, "robot": "scarab2", "start": start,
                                                  "goal": goal, "method": "ompl:rrtconnect", "seed": 3,
                                                  "time_limit": 2.0})
    record("plan-ompl-oriented", "POST", "/v1/plans", json={"map_id": spot_map, "robot": "spot", "start": start,
                                                           "goal": goal, "method": "ompl:bitstar"})
    record("plan-risk-single", "POST", "/v1/plans", json={"map_id": native, "robot": "scarab2", "start": start,
                                                         "goal": goal, "risk": 1.0})
    record("plan-unknown-method", "POST", "/v1/plans", json={"map_id": native, "robot": "scarab2", "start": start,
                                                            "goal": goal, "method": "ompl:prm"})
    record("plan-off-map", "POST", "/v1/plans", json={"map_id": native, "robot": "scarab2", "start": start,
                                                     "goal": {"x": 40.0, "y": 1.0}})
    record("plan-two-sources", "POST", "/v1/plans", json={"map_id": native, "costmap_id": scarab_costmap["id"],
                                                         "start": start, "goal": goal})
    for label, wrong in (("connectivity", {"connectivity": 5}), ("time-limit", {"time_limit": 0}),
                         ("seed", {"seed": -1}), ("objective", {"objective": "shortest"}), ("risk", {"risk": -1}),
                         ("unknown-cost", {"unknown_cost": 0}), ("option", {"heuristic": "zero"})):
        record(f"plan-bad-{label}", "POST", "/v1/plans", json={"map_id": native, "robot": "scarab2", "start": start,
                                                              "goal": goal, **wrong})
    record("plans-path-several", "POST", "/v1/plans", params={"format": "path"},
           json={"map_id": spot_map, "robots": ["spot", "pioneer3at"], "model": "builtin:geometric",
                 "start": start, "goal": goal})

    datasets = []
    for k, path in enumerate(data["files"]["rover"]):
        answer = record(f"dataset-upload-{k}", "POST", "/v1/datasets",
                        files=[("file", (path.name, path.read_bytes(), "application/x-hdf5"))]).json()
        datasets += [d["id"] for d in answer["datasets"]]
    record("datasets", "GET", "/v1/datasets")
    job = {"kind": "train", "robot": "rover", "datasets": datasets, "epochs": 2, "ensemble": 2, "patience": 0}
    posted = record("job-train-ensemble", "POST", "/v1/jobs", json=job)
    record.job_ids.append(posted.json()["id"])
    wait_for_job(record.client, posted.headers["location"])
    done = record("job-train-ensemble-done", "GET", posted.headers["location"]).json()
    teacher = {"kind": "transfer", "robot": "rover", "datasets": datasets, "epochs": 1, "teacher": "scarab2@1",
               "frozen": 4, "name": "rover-transfer"}
    posted_transfer = record("job-transfer", "POST", "/v1/jobs", json=teacher)
    record.job_ids.append(posted_transfer.json()["id"])
    wait_for_job(record.client, posted_transfer.headers["location"])
    record("job-transfer-done", "GET", posted_transfer.headers["location"])
    record("job-bad", "POST", "/v1/jobs", json={**job, "teacher": "scarab2@1"})
    record("jobs", "GET", "/v1/jobs")
    ensemble = done["result"]["model"] if done.get("result") else "rover@1"
    sigma = record("costmap-ensemble", "POST", "/v1/costmaps", json={"map_id": native, "model": ensemble,
                                                                    "robot": "rover"}).json()
    link = f"/v1/costmaps/{sigma['id']}"
    for fmt in ("json", "npy", "png"):
        record(f"get-ensemble-sigma-{fmt}", "GET", link, params={"format": fmt, "layer": "sigma"})
    for fmt in ("grid_map", "nav2_costmap", "mcap"):
        record(f"get-ensemble-{fmt}", "GET", link, params={"format": fmt})
    record("get-ensemble-sigma-occupancy", "GET", link, params={"format": "occupancy_grid", "layer": "sigma"})
    record("plan-risk", "POST", "/v1/plans", json={"costmap_id": sigma["id"], "start": start, "goal": goal,
                                                  "risk": 2.0})
    record("plan-risk-model", "POST", "/v1/plans", json={"map_id": native, "robot": "rover", "model": ensemble,
                                                        "start": start, "goal": goal, "risk": 0.5})
    record("costmap-delete", "DELETE", f"/v1/costmaps/{sigma['id']}")
    record("costmap-deleted", "GET", f"/v1/costmaps/{sigma['id']}")
    record("ready", "GET", "/v2/health/ready")
    record("openapi", "GET", "/openapi.json")


def record_command(out: Path) -> int:
    import httpx

    with tempfile.TemporaryDirectory(prefix="terrex-recording-") as tmp:
        folder = Path(tmp)
        data = fixtures(folder)
        server = Server(folder / "data")
        try:
            with httpx.Client(base_url=f"http://127.0.0.1:{server.port}", timeout=120) as client:
                server.wait_live(client)
                record = Recorder(client)
                requests(record, data)
        finally:
            server.stop()
    out.write_text(json.dumps(record.masked(), indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    print(f"{len(record.answers)} answers recorded in {out}")
    return 0


def compare_command(before: Path, after: Path) -> int:
    old = json.loads(before.read_text(encoding="utf-8"))
    new = json.loads(after.read_text(encoding="utf-8"))
    differ = [name for name in dict.fromkeys([*old, *new]) if old.get(name) != new.get(name)]
    for name in differ:
        print(f"{name}:\n  before {json.dumps(old.get(name))[:600]}\n  after  {json.dumps(new.get(name))[:600]}")
    same = len(set(old) & set(new)) - len([n for n in differ if n in old and n in new])
    print(f"{same} answers identical, {len(differ)} differ (of {len(old)} before, {len(new)} after)")
    return 1 if differ else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser("record").add_argument("out", type=Path)
    compare = commands.add_parser("compare")
    compare.add_argument("before", type=Path)
    compare.add_argument("after", type=Path)
    args = parser.parse_args(argv)
    if args.command == "record":
        return record_command(args.out)
    return compare_command(args.before, args.after)


if __name__ == "__main__":
    sys.exit(main())
