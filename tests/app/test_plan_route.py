"""The plans route's lean handler (app/service/routes/plans.py ``PlanRoute``): it reads its
``format`` itself instead of FastAPI's per-request parameter solving, so what FastAPI did for it
is checked here: the parameter documented, a bad value the same 422 validation problem, a
wrong method 405. In process (the app without its lifespan: no request here reaches a pool)."""

from __future__ import annotations

from fastapi.testclient import TestClient

from app.service.app import create_app
from app.service.settings import Settings
from costmodel.ros.outputs import PATH_FORMATS
from tests.testkit.service import assert_problem


def test_the_plan_route_documents_and_validates_its_format(tmp_path):
    app = create_app(Settings.from_env(data_dir=tmp_path, seed=False))
    client = TestClient(app)
    operation = client.get("/openapi.json").json()["paths"]["/v1/plans"]["post"]
    assert [parameter["name"] for parameter in operation["parameters"]] == ["format"]
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    assert set(schemas["PathFormat"]["enum"]) == set(PATH_FORMATS)
    body = assert_problem(client.post("/v1/plans?format=gpx", json={}), 422, "validation")
    assert body["errors"][0]["loc"] == ["query", "format"], body
    assert body["detail"].startswith("query.format: Input should be"), body
    assert_problem(client.get("/v1/plans"), 405, None)
    assert_problem(client.post("/v1/plans", content=b"{}", headers={"content-type": "text/csv"}), 415)
