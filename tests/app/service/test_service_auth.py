"""Who may read and write: with a token set, every /v1 request needs it, as the bearer header
or as the session cookie a login exchanges it for (cookie writes also need the CSRF header
or a same-origin Origin); health, the API description and (with TERREX_OPEN_METRICS=1)
/metrics stay open. A real ``terrex serve`` over HTTP."""

from __future__ import annotations

import httpx
import numpy as np
import pytest

from tests.testkit.service import Server, map_json

TOKEN = "s3cret-token"
PROBLEM = "application/problem+json"


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    # (nothing here plans: the planner's kernels are not loaded at its start, TERREX_WARM_UP=0)
    server = Server(tmp_path_factory.mktemp("auth") / "data", env={"TERREX_API_TOKEN": TOKEN}, warm_up=False).start()
    yield server
    server.stop()


def problem(response: httpx.Response, status: int, slug: str) -> dict:
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith(PROBLEM)
    body = response.json()
    assert body["type"] == f"urn:terrex:problem:{slug}" and body["status"] == status
    return body


def login(server: Server, token: str = TOKEN, **headers) -> httpx.Response:
    with server.client() as client:  # no stored cookies; its timeout scaled by the load (httpx's own is 5 s)
        return client.post("/v1/session", json={"token": token}, headers=headers)


def test_reads_and_writes_need_the_token(secured):
    body = map_json(np.zeros((4, 4)))
    with secured.client() as anonymous:
        for path in ("/v1/robots", "/v1/maps", "/v1/models", "/v1/jobs", "/v1/costmaps", "/metrics"):
            refused = anonymous.get(path)
            problem(refused, 401, "unauthorized")
            assert refused.headers["www-authenticate"].startswith("Bearer")
        problem(anonymous.post("/v1/maps", json=body), 401, "unauthorized")
        problem(anonymous.delete("/v1/maps/" + "0" * 64), 401, "unauthorized")
        problem(anonymous.post("/v1/jobs/" + "0" * 32 + "/cancel"), 401, "unauthorized")
        assert anonymous.get("/v2/health/live").status_code == 200
        assert anonymous.get("/v2/health/ready").status_code == 200
        assert anonymous.get("/openapi.json").status_code == 200 and anonymous.get("/docs").status_code == 200
        for page in ("/", "/ui/index.html"):  # the static page's routes: open (404 until it exists)
            assert anonymous.get(page).status_code != 401
        assert anonymous.get("/v1/session").json() == {"token_required": True, "authenticated": False}
    with secured.client("wrong") as wrong:
        assert "not valid" in problem(wrong.get("/v1/robots"), 401, "unauthorized")["detail"]
        assert wrong.get("/v1/session").json()["authenticated"] is False
    with secured.client(TOKEN) as allowed:
        assert allowed.get("/v1/robots").status_code == 200
        assert allowed.get("/metrics").status_code == 200
        assert allowed.post("/v1/maps", json=body).status_code == 201
        assert allowed.delete("/v1/maps/" + "0" * 64).status_code == 404
        assert allowed.get("/v1/session").json() == {"token_required": True, "authenticated": True}
    operation = secured.client().get("/openapi.json").json()["paths"]["/v1/maps"]["get"]
    assert {"bearer": []} in operation["security"] and {"session": []} in operation["security"]


def test_a_login_gives_a_session_cookie_that_never_holds_the_token(secured):
    problem(login(secured, "wrong"), 401, "unauthorized")
    response = login(secured)
    assert response.status_code == 204
    cookie = response.headers["set-cookie"]
    assert "; SameSite=Strict" in cookie and "; HttpOnly" in cookie and "; Path=/" in cookie  # as documented
    attributes = [part.strip().lower() for part in cookie.split(";")]
    name, value = cookie.split(";")[0].split("=", 1)
    assert name == "terrex_session" and len(value) >= 32 and TOKEN not in value
    assert {"httponly", "samesite=strict", "path=/"} <= set(attributes) and "secure" not in attributes
    over_https = login(secured, **{"X-Forwarded-Proto": "https"})  # behind a TLS proxy on loopback
    assert "secure" in [part.strip().lower() for part in over_https.headers["set-cookie"].split(";")]
    other = login(secured).cookies["terrex_session"]
    assert other != value  # a fresh random id per login

    with httpx.Client(base_url=secured.base, cookies={"terrex_session": value}) as browser:
        assert browser.get("/v1/robots").status_code == 200
        assert browser.get("/v1/session").json() == {"token_required": True, "authenticated": True}
        body = map_json(np.ones((4, 4)))
        # a cookie write needs the CSRF header, or an Origin that is this host
        assert "X-Terrex-CSRF" in problem(browser.post("/v1/maps", json=body), 403, "forbidden")["detail"]
        problem(browser.post("/v1/maps", json=body, headers={"Origin": "https://evil.example"}), 403, "forbidden")
        assert browser.post("/v1/maps", json=body, headers={"X-Terrex-CSRF": "1"}).status_code == 201
        same_site = browser.post("/v1/maps", json=body, headers={"Origin": secured.base})
        assert same_site.status_code == 200  # (the map is stored already)

        logout = browser.delete("/v1/session")
        assert logout.status_code == 204
        cleared = [part.strip().lower() for part in logout.headers["set-cookie"].split(";")]
        assert cleared[0] in ('terrex_session=""', "terrex_session=") and "max-age=0" in cleared
    with httpx.Client(base_url=secured.base, cookies={"terrex_session": value}) as forgotten:
        problem(forgotten.get("/v1/robots"), 401, "unauthorized")  # the server forgot the session
    with httpx.Client(base_url=secured.base, cookies={"terrex_session": other}) as still:
        assert still.get("/v1/robots").status_code == 200  # another login's session lives on


def test_metrics_can_be_left_open(tmp_path):
    server = Server(tmp_path / "data", env={"TERREX_API_TOKEN": TOKEN, "TERREX_OPEN_METRICS": "1"}, warm_up=False).start()
    try:
        with server.client() as client:
            assert client.get("/metrics").status_code == 200
            assert client.get("/v1/robots").status_code == 401
    finally:
        server.stop()
