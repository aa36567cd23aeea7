"""Map uploads to a real ``terrex serve`` are read by their content, whatever the file is called
(app/service/map_payloads.py over costmodel.io.importers): the same map as the importer reads
from the original file, and a clear 4xx for bad content."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.testkit.data import shared_data
from costmodel import TerrainMap, write_map
from costmodel.io.importers import import_map

PROBLEM = "application/problem+json"


@pytest.fixture(scope="module")
def client(shared_server):
    """A client of the session's shared service (tests/conftest.py): these tests store maps of
    their own and read only those back."""
    with shared_server.client() as client:
        yield client


def _stored(response, source: str, expected: TerrainMap) -> None:
    assert response.status_code in (200, 201), response.text
    info = response.json()
    assert info["source"] == source and info["shape"] == list(expected.shape), info
    assert info["resolution"] == pytest.approx(expected.resolution) and info["channels"] == expected.channels


def test_uploads_are_read_by_content_whatever_their_name(client, tmp_path):
    cloud = shared_data("grid_map") / "input_cloud.pcd"
    expected = import_map(cloud, resolution=0.1)
    for name in ("scan", "scan.h5", "scan.png"):
        _stored(client.post("/v1/maps", files={"file": (name, cloud.read_bytes())}, data={"resolution": "0.1"}),
                "pcd", expected)
    png = shared_data("grid_map") / "terrain.png"
    _stored(client.post("/v1/maps", files={"file": ("heights.bin", png.read_bytes())},
                        data={"resolution": "0.05", "height_scale": "2"}),
            "png", import_map(png, resolution=0.05, height_scale=2.0))
    terrain = TerrainMap({"elevation": np.arange(20.0).reshape(4, 5)}, 0.2, 1.0, 2.0, "odom")
    native = {"resolution": 0.2, "origin": [1.0, 2.0], "frame": "odom",
              "layers": {"elevation": terrain.layer("elevation").tolist()}}
    _stored(client.post("/v1/maps", files={"file": ("map.h5", json.dumps(native).encode())}), "json", terrain)
    same = client.post("/v1/maps", content=json.dumps(native).encode(), headers={"content-type": "application/octet-stream"})
    _stored(same, "json", terrain)
    assert same.status_code == 200                      # the same map, stored once
    other = TerrainMap({"elevation": np.ones((3, 3))}, 0.5)
    write_map(tmp_path / "m.h5", other)
    _stored(client.post("/v1/maps", files={"file": ("m.json", (tmp_path / "m.h5").read_bytes())}), "hdf5", other)


@pytest.mark.parametrize("name, content, words", [
    ("scan.pcd", b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4\n", "scan.pcd"),   # the name still picks the reader
    ("scan", b"\x89PNG\r\n\x1a\n" + b"\0" * 40, "PNG"),
    ("scan", b"#ROSBAG V2.0\n" + b"\0" * 40, "ROS 1 bag"),
    ("scan", b"\x93NUMPY\x01\x00garbage", ".npy"),
    ("scan", b"\x80\x04junk", "HDF5"),
])
def test_bad_content_is_a_4xx_naming_the_upload(client, name, content, words):
    response = client.post("/v1/maps", files={"file": (name, content)}, data={"resolution": "0.1"})
    assert response.status_code == 422, response.text
    assert response.headers["content-type"].startswith(PROBLEM)
    assert words in response.json()["detail"] and ".tmp-" not in response.json()["detail"]
