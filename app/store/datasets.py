"""Datasets: run files under ``datasets/`` as uploaded, deduplicated by their bytes."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

from app.files import check_hdf5, move_into_place, sha256_file
from app.store.base import NotFound, Repository, now, sharded
from costmodel import Run, read_run
from costmodel.core.text import MAX_LABEL, check_text


@dataclass(frozen=True)
class DatasetRecord:
    """A stored run file (``GET /v1/datasets/{id}``): its ``robot``, ``area`` and ``source``,
    the uploaded ``filename`` and ``size_bytes``, the trajectory's ``poses`` and
    ``duration_s``, the ``cost_methods`` it labels, and its map's ``channels``, ``map_shape``
    [rows, cols] and ``resolution`` (m)."""

    id: str
    robot: str
    area: str
    source: str
    filename: str | None
    size_bytes: int
    poses: int
    duration_s: float
    cost_methods: list[str]
    channels: list[str]
    map_shape: list[int]
    resolution: float
    created: str

    def to_dict(self) -> dict:
        """The record as JSON (the service's DatasetOut)."""
        return asdict(self)


def _record(row) -> DatasetRecord:
    return DatasetRecord(**json.loads(row["info"]), created=row["created"])


def dataset_info(dataset_id: str, run: Run, size: int, filename: str | None) -> dict:
    """The JSON description of a stored run file."""
    return {"id": dataset_id, "robot": run.robot, "area": run.area, "source": run.source,
            "filename": filename, "size_bytes": size, "poses": len(run.trajectory),
            "duration_s": float(run.trajectory.t[-1] - run.trajectory.t[0]),
            "cost_methods": list(run.costs), "channels": run.map.channels,
            "map_shape": list(run.map.shape), "resolution": run.map.resolution}


def describe_run_file(path: Path, filename: str | None = None) -> dict:
    """Validate run file ``path`` (``costmodel.read_run``: the format, the budgets, finite
    contents, bounded text) and describe it (:func:`dataset_info`, the id the sha256 of its
    bytes); ``filename`` (the upload's) bounded too. What a parse worker does with an upload."""
    check_hdf5(path, "a dataset (run file)")
    if filename is not None:
        check_text(filename, "the file name", MAX_LABEL)
    run = read_run(path)
    return dataset_info(sha256_file(path), run, path.stat().st_size, filename)


class DatasetRepository(Repository):
    """The ``datasets`` table and ``datasets/``."""

    def dataset_path(self, dataset_id: str) -> Path:
        return sharded(self.root / "datasets", dataset_id, ".h5")

    def add_dataset(self, path: Path, filename: str | None = None) -> tuple[DatasetRecord, bool]:
        """Validate run file ``path`` (moved into the store on success); returns (record, created)."""
        return self.publish_dataset(path, describe_run_file(path, filename))

    def publish_dataset(self, path: Path, info: dict) -> tuple[DatasetRecord, bool]:
        """Move run file ``path``, described by :func:`describe_run_file`, into the store and
        commit its row (the file is taken: moved, or removed when the store holds it already)."""
        dataset_id = info["id"]
        with self._publishing(dataset_id):
            if self._has_dataset(dataset_id):
                path.unlink(missing_ok=True)
                return self.get_dataset(dataset_id), False
            stored = move_into_place(path, self.dataset_path(dataset_id))
            with self._published([stored], lambda: self._has_dataset(dataset_id)), self.db.write() as conn:
                conn.execute("INSERT OR IGNORE INTO datasets VALUES (?, ?, ?)", (dataset_id, json.dumps(info), now()))
        return self.get_dataset(dataset_id), True

    def _has_dataset(self, dataset_id: str) -> bool:
        return self.db.one("SELECT 1 FROM datasets WHERE id = ?", (dataset_id,)) is not None

    def get_dataset(self, dataset_id: str) -> DatasetRecord:
        row = self.db.one("SELECT info, created FROM datasets WHERE id = ?", (dataset_id,))
        if row is None:
            raise NotFound(f"no dataset {dataset_id!r}")
        return _record(row)

    def list_datasets(self) -> list[DatasetRecord]:
        """Every stored run file, oldest first."""
        return [_record(r) for r in self.db.query("SELECT info, created FROM datasets ORDER BY created, id")]

    def load_run(self, dataset_id: str) -> Run:
        self.get_dataset(dataset_id)
        return read_run(self.dataset_path(dataset_id))

    def delete_dataset(self, dataset_id: str) -> None:
        self.get_dataset(dataset_id)
        with self.db.write() as conn:
            conn.execute("DELETE FROM datasets WHERE id = ?", (dataset_id,))
        self.dataset_path(dataset_id).unlink(missing_ok=True)
