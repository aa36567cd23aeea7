"""A real ``terrex serve`` on costmaps with a ``p_stuck`` layer: ``lethal_p`` in the costmap
formats that mark lethal cells (as ``terrex costmap --lethal-p``), its refusals, and a plan
after a costmap was deleted and computed again under the same id with other values."""

from __future__ import annotations

import numpy as np
import pytest
from tests.testkit.costmaps import store_with_p_stuck, stored_costmap
from tests.testkit.service import assert_problem, npy, view

import planner
from app.store import Store
from costmodel.ros import outputs as ros_outputs

RESOLUTION = 0.5
SHAPE = (5, 9)


def costs_and_p_stuck() -> tuple[np.ndarray, np.ndarray]:
    """Costs 1…3 and a row (row 2) where P(not traversable) is 0.6, 0.05 elsewhere."""
    costs = np.linspace(1.0, 3.0, SHAPE[0] * SHAPE[1], dtype=np.float32).reshape(SHAPE)
    p_stuck = np.full(SHAPE, 0.05, dtype=np.float32)
    p_stuck[2, 1:-1] = 0.6
    return costs, p_stuck


@pytest.fixture(scope="module")
def server(shared_server):
    """The session's shared server, this module's map and costmaps written into its store from
    this process (read by id only: no server of its own)."""
    map_id, ids = store_with_p_stuck(shared_server.data_dir, *costs_and_p_stuck(), RESOLUTION, ground=1.0)
    return view(shared_server, ids=ids, map_id=map_id, data=shared_server.data_dir)


def test_lethal_p_makes_the_likely_stuck_cells_lethal(server, client):
    costs, p_stuck = costs_and_p_stuck()
    link = f"/v1/costmaps/{server.ids['with']}"
    stuck = p_stuck > 0.5
    plain = client.get(f"{link}?format=occupancy_grid").json()["data"]
    marked = client.get(f"{link}?format=occupancy_grid&lethal_p=0.5").json()["data"]
    assert marked == ros_outputs.occupancy_values(costs, stuck=stuck).ravel().tolist()
    assert [m for m, s in zip(marked, stuck.ravel()) if s] == [100] * int(stuck.sum())
    assert [m for m, p, s in zip(marked, plain, stuck.ravel()) if not s] == \
        [p for p, s in zip(plain, stuck.ravel()) if not s]
    nav2 = client.get(f"{link}?format=nav2_costmap&lethal_p=0.5&inflate=0.5").json()["data"]
    expected = ros_outputs.nav2_costmap_values(costs, inflation_cells=1.0, stuck=stuck)
    assert nav2 == expected.ravel().tolist() and 254 in nav2 and 253 in nav2
    assert 254 not in client.get(f"{link}?format=nav2_costmap").json()["data"]
    assert 254 not in client.get(f"{link}?format=nav2_costmap&lethal_p=0.7").json()["data"]
    bag = client.get(f"{link}?format=mcap&lethal_p=0.5")
    assert bag.status_code == 200 and bag.content[:5] == b"\x89MCAP"
    assert bag.content != client.get(f"{link}?format=mcap").content


def test_lethal_p_is_refused_where_it_cannot_act(server, client):
    with_layer, without = (f"/v1/costmaps/{server.ids[name]}" for name in ("with", "without"))
    detail = assert_problem(client.get(f"{without}?format=nav2_costmap&lethal_p=0.5"), 422)["detail"]
    assert "lethal_p acts on a p_stuck layer" in detail and "has none" in detail
    for fmt in ("json", "npy", "png", "grid_map"):
        detail = assert_problem(client.get(f"{with_layer}?format={fmt}&lethal_p=0.5"), 422)["detail"]
        assert f"format={fmt} has none" in detail
    assert_problem(client.get(f"{with_layer}?lethal_p=0.5"), 422)
    for bad in ("1.5", "-0.1", "nan", "half"):
        assert_problem(client.get(f"{with_layer}?format=occupancy_grid&lethal_p={bad}"), 422, "validation")


def test_a_costmap_computed_again_under_its_id_is_planned_on_its_new_values(server, client):
    """A deleted costmap computed again under the same id (its robot's profile or its model
    version replaced) is planned on its new values: no field or prepared grid of the old one."""
    costs, p_stuck = costs_and_p_stuck()
    costmap_id = server.ids["with"]
    start, goal = (2, 0), (2, 8)
    request = {"costmap_id": costmap_id, "start": {"x": 0.25, "y": 1.25}, "goal": {"x": 4.25, "y": 1.25},
               "p_max": 0.5}

    def planned() -> dict:
        answer = client.post("/v1/plans", json=request)
        assert answer.status_code == 200, answer.text
        return answer.json()

    before = [planned() for _ in range(3)]   # the third walks the goal's cached field
    assert before[2]["stats"]["cached_field"]
    old = planner.plan(costs, start, goal, p_stuck=p_stuck, p_max=0.5)
    assert before[2]["cost"] == pytest.approx(old.cost)
    assert client.delete(f"/v1/costmaps/{costmap_id}").status_code == 204
    cheap_middle = np.where(np.arange(SHAPE[0])[:, None] == 2, 1.0, 5.0) * np.ones(SHAPE, np.float32)
    safe = np.full(SHAPE, 0.05, dtype=np.float32)
    writer = Store(server.data)    # another process of the store (a worker, the CLI) computes it again
    again = stored_costmap(writer, server.map_id, "spot", {"mean": cheap_middle, "p_stuck": safe}, RESOLUTION)
    writer.db.close()
    assert again == costmap_id
    new = planner.plan(cheap_middle, start, goal, p_stuck=safe, p_max=0.5)
    assert new.cost != pytest.approx(old.cost)
    for answer in (planned(), planned(), planned()):
        assert answer["cost"] == pytest.approx(new.cost) and answer["cells"] == new.cells.tolist()


@pytest.fixture(scope="module")
def stuck_model_dir(sim_run_files, tmp_path_factory):
    """A small traversability classifier of Scarab II (2 epochs: a real artifact, not a good one)."""
    from costmodel import read_run, train
    from costmodel.core.traversability import TRAVERSABLE

    runs = [read_run(path) for path in sim_run_files["scarab2"]]
    model = train(runs[:1], robot="scarab2", cost=TRAVERSABLE, epochs=2, val_runs=runs[1:])
    return model.save(tmp_path_factory.mktemp("stuck") / "model")


def test_lethal_p_on_a_traversability_model_s_own_costmap(server, client, stuck_model_dir, sim_run_files):
    """A costmap the classifier scored holds P itself (no p_stuck layer beside it): lethal_p reads
    those values, as ``terrex costmap --model CLASSIFIER --lethal-p`` does."""
    from costmodel import read_map
    from tests.testkit.service import map_json, upload_model

    assert upload_model(client, "stuck-scarab2", stuck_model_dir).status_code == 201
    terrain = read_map(sim_run_files["scarab2"][0])
    cut = {name: terrain.layer(name)[:60, :60] for name in ("elevation", "a", "b")}
    posted = client.post("/v1/maps", json=map_json(cut.pop("elevation"), **cut))
    assert posted.status_code in (200, 201), posted.text
    map_id = posted.json()["id"]
    made = client.post("/v1/costmaps", json={"map_id": map_id, "model": "stuck-scarab2"})
    assert made.status_code == 201, made.text
    link = made.json()["links"]["self"]
    p_stuck = npy(client.get(f"{link}?format=npy"))
    threshold = float(np.nanmedian(p_stuck))            # half the scored cells above it
    occupancy = np.asarray(client.get(f"{link}?format=occupancy_grid&lethal_p={threshold}").json()["data"])
    stuck = p_stuck > threshold
    assert stuck.any() and (occupancy[stuck.ravel()] == 100).all()
    np.testing.assert_array_equal(occupancy, ros_outputs.occupancy_values(p_stuck, stuck=stuck).ravel())
