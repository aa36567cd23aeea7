"""Plans in a real ``terrex serve`` on a stored costmap with a ``p_stuck`` layer: the chance
constraint ``p_max`` and the failure price ``failure_cost``, the answer's ``p_through``, the
422s when a costmap has no such layer, and answers walked down a cached cost-to-go field."""

from __future__ import annotations

import numpy as np
import pytest
from tests.testkit.costmaps import store_with_p_stuck
from tests.testkit.service import assert_problem, view

import planner

RESOLUTION = 0.5


def layers() -> tuple[np.ndarray, np.ndarray]:
    """A cheap middle row (row 2) where the robot is likely to get stuck, and P(stuck) small elsewhere."""
    costs = np.full((5, 9), 2.0, dtype=np.float32)
    costs[2, :] = 1.0
    p_stuck = np.full(costs.shape, 0.05, dtype=np.float32)
    p_stuck[2, 1:-1] = 0.6
    return costs, p_stuck


@pytest.fixture(scope="module")
def server(shared_server):
    """The session's shared server, this module's map and costmaps written into its store from
    this process (read by id only: no server of its own)."""
    _, ids = store_with_p_stuck(shared_server.data_dir, *layers(), RESOLUTION, ground=2.0)
    return view(shared_server, ids=ids)


def cell(row: int, col: int) -> dict:
    """The centre of a cell, in metres (x along columns, y along rows)."""
    return {"x": (col + 0.5) * RESOLUTION, "y": (row + 0.5) * RESOLUTION}


def plan(client, costmap_id: str, **options):
    return client.post("/v1/plans", json={"costmap_id": costmap_id, "start": cell(2, 0), "goal": cell(2, 8),
                                          **options})


def test_p_max_and_failure_cost_act_on_the_p_stuck_layer(server, client):
    costs, p_stuck = layers()
    free = plan(client, server.ids["with"]).json()
    assert all(row == 2 for row, _ in free["cells"]) and free["p_through"] == pytest.approx(0.95 ** 2 * 0.4 ** 7)
    safe = plan(client, server.ids["with"], p_max=0.5).json()
    expected = planner.plan(costs, (2, 0), (2, 8), p_stuck=p_stuck, p_max=0.5)
    assert safe["cost"] == pytest.approx(expected.cost) and safe["cost"] > free["cost"]
    assert not any(p_stuck[r, c] > 0.5 for r, c in safe["cells"])
    assert safe["p_through"] == pytest.approx(expected.p_through)
    priced = plan(client, server.ids["with"], failure_cost=10.0).json()
    assert priced["cost"] == pytest.approx(planner.plan(costs, (2, 0), (2, 8), p_stuck=p_stuck,
                                                        failure_cost=10.0).cost)
    without = plan(client, server.ids["without"]).json()
    assert without["found"] and without["p_through"] is None


def test_failure_options_need_the_layer_and_a_probability(server, client):
    for options, needle in (({"p_max": 0.3}, "p_max acts on the costmap's p_stuck layer"),
                            ({"failure_cost": 2.0}, "failure_cost acts on the costmap's p_stuck layer")):
        response = plan(client, server.ids["without"], **options)
        assert_problem(response, 422)
        assert needle in response.json()["detail"]
    for bad in ({"p_max": 1.5}, {"p_max": -0.1}, {"failure_cost": -1.0}):
        assert_problem(plan(client, server.ids["with"], **bad), 422)
    infeasible = client.post("/v1/plans", json={"costmap_id": server.ids["with"], "start": cell(2, 0),
                                                "goal": cell(2, 4), "p_max": 0.5})
    assert_problem(infeasible, 422)
    assert "infeasible under p_max" in infeasible.json()["detail"]


def test_a_repeated_goal_is_answered_from_its_cached_field(server, client):
    costs, _ = layers()

    def to_goal(start, **options) -> dict:
        answer = client.post("/v1/plans", json={"costmap_id": server.ids["with"], "start": cell(*start),
                                                "goal": cell(4, 7), **options}).json()
        assert answer["cost"] == pytest.approx(planner.plan(costs, start, (4, 7), **options).cost)
        return answer["stats"]

    # the first plan to a goal searches, the second makes its field, the later ones walk it
    first, second, third = to_goal((0, 1)), to_goal((0, 0)), to_goal((1, 1))  # (1, 1) is nearer than (0, 0)
    assert (first["method"], first["cached_field"]) == ("astar", False)
    assert (second["method"], second["cached_field"]) == ("dijkstra", False)
    assert (third["method"], third["cached_field"], third["expanded"]) == ("dijkstra", True, 0)
    assert not to_goal((0, 1), connectivity=4)["cached_field"]   # another field


def test_binary_answers_for_paths_and_costmaps(server, client):
    import io
    import json

    from app.service.schemas import PlanOut

    as_json = plan(client, server.ids["with"])
    PlanOut.model_validate(as_json.json())  # the answer, written straight from the arrays, is a PlanOut
    response = client.post("/v1/plans", headers={"Accept": "application/x-npy"},
                           json={"costmap_id": server.ids["with"], "start": cell(2, 0), "goal": cell(2, 8)})
    assert response.status_code == 200 and response.headers["content-type"] == "application/x-npy"
    poses = np.load(io.BytesIO(response.content), allow_pickle=False)
    expected = as_json.json()
    xy = [[p["pose"]["position"]["x"], p["pose"]["position"]["y"]] for p in expected["path"]["poses"]]
    assert poses.shape == (len(xy), 4) and poses.dtype == np.float64
    np.testing.assert_allclose(poses[:, :2], xy)
    np.testing.assert_allclose(poses[:, 3], expected["costs"])
    head = json.loads(response.headers["terrex-plan"])
    assert head["cost"] == expected["cost"] and head["p_through"] == expected["p_through"] and "path" not in head
    costmap = client.get(f"/v1/costmaps/{server.ids['with']}", headers={"Accept": "application/x-npy"})
    assert costmap.headers["content-type"] == "application/x-npy"
    np.testing.assert_array_equal(np.load(io.BytesIO(costmap.content)), layers()[0])
    p_stuck = client.get(f"/v1/costmaps/{server.ids['with']}?format=npy&layer=p_stuck")
    np.testing.assert_array_equal(np.load(io.BytesIO(p_stuck.content)), layers()[1])


def test_several_starts_in_one_request_share_the_goals_field(server, client):
    costs, _ = layers()   # a goal no other test plans to
    starts = [(0, 0), (4, 0), (0, 3), (4, 2)]
    response = client.post("/v1/plans", json={"costmap_id": server.ids["without"], "goal": cell(3, 7),
                                              "starts": [cell(*start) for start in starts]})
    plans = response.json()["plans"]
    assert [plan["cells"][0] for plan in plans] == [list(start) for start in starts]
    for start, answer in zip(starts, plans):
        assert answer["cost"] == pytest.approx(planner.plan(costs, start, (3, 7)).cost)
    # the first searches, the second makes the goal's field, the later ones walk it
    assert [plan["stats"]["cached_field"] for plan in plans] == [False, False, True, True]
    for bad in ({"start": cell(0, 0), "starts": [cell(0, 1)]}, {}, {"starts": []}):
        assert_problem(client.post("/v1/plans", json={"costmap_id": server.ids["without"], "goal": cell(3, 7),
                                                      **bad}), 422)
    one_path = client.post("/v1/plans?format=path", json={"costmap_id": server.ids["without"], "goal": cell(3, 7),
                                                          "starts": [cell(0, 0), cell(4, 0)]})
    assert_problem(one_path, 422)
    assert "not starts" in one_path.json()["detail"]
