"""Schemathesis against the service's own OpenAPI document: generated requests, valid and
malformed (schemathesis' positive and negative modes), to every operation of a live server
with models and a map in it, never get a 5xx. Bounded: a few examples per operation.

The schema is built in-process at collection time (schemathesis' lazy ``from_fixture``
loader does not work with pytest 9); the test checks it is the one the live server serves.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
import schemathesis
from hypothesis import HealthCheck, settings

from tests.testkit.service import Server, map_json, upload_model

# A deeper search: TERREX_FUZZ_EXAMPLES=200 python -m pytest tests/test_service_fuzz.py
EXAMPLES_PER_OPERATION = int(os.environ.get("TERREX_FUZZ_EXAMPLES", 10))


@pytest.fixture(scope="module")
def live(tmp_path_factory, model_dirs):
    server = Server(tmp_path_factory.mktemp("fuzz") / "data").start()
    with server.client() as client:
        for robot, folder in model_dirs.items():
            upload_model(client, robot, folder)
            client.put(f"/v1/models/{robot}/aliases/default", json={"version": 1})
        client.post("/v1/maps", json=map_json(np.random.default_rng(0).random((40, 40))))
    yield server
    server.stop()


def _openapi() -> dict:
    from app.service import Settings, create_app

    with tempfile.TemporaryDirectory() as folder:
        return create_app(Settings(data_dir=Path(folder), seed=False)).openapi()


@schemathesis.serializer("application/x-hdf5")
def _hdf5_bytes(ctx, value) -> bytes:
    """Generated binary bodies (HDF5 uploads) go out as the bytes schemathesis made."""
    return value if isinstance(value, bytes) else str(value).encode()


OPENAPI = _openapi()
schema = schemathesis.openapi.from_dict(OPENAPI)


def test_the_fuzzed_schema_is_the_served_one(live):
    with live.client() as client:
        assert client.get("/openapi.json").json() == OPENAPI


@schema.parametrize()
@settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
def test_no_request_gets_a_server_error(case, live):
    response = case.call(base_url=live.base, timeout=60)
    assert response.status_code < 500, f"{case.method} {case.formatted_path} -> {response.status_code}: {response.text[:500]}"
    if response.status_code >= 400:
        content_type = response.headers.get("content-type", [""])[0]  # schemathesis: lists of values
        assert content_type.startswith("application/problem+json"), response.text[:300]
