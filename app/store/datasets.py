"""Datasets: run files under ``datasets/`` as uploaded, deduplicated by their bytes."""

from __future__ import annotations

import json
from pathlib import Path

from app.files import check_hdf5, move_into_place, sha256_file
from app.store.base import NotFound, Repository, now, sharded
from costmodel import Run, read_run


def dataset_info(dataset_id: str, run: Run, size: int, filename: str | None) -> dict:
    """The JSON description of a stored run file."""
    return {"id": dataset_id, "robot": run.robot, "area": run.area, "source": run.source,
            "filename": filename, "size_bytes": size, "poses": len(run.trajectory),
            "duration_s": float(run.trajectory.t[-1] - run.trajectory.t[0]),
            "cost_methods": list(run.costs), "channels": run.map.channels,
            "map_shape": list(run.map.shape), "resolution": run.map.resolution}


class DatasetRepository(Repository):
    """The ``datasets`` table and ``datasets/``."""

    def dataset_path(self, dataset_id: str) -> Path:
        return sharded(self.root / "datasets", dataset_id, ".h5")

    def add_dataset(self, path: Path, filename: str | None = None) -> tuple[dict, bool]:
        """Validate run file ``path`` (moved into the store on success); returns (info, created)."""
        check_hdf5(path, "a dataset (run file)")
        run = read_run(path)
        dataset_id = sha256_file(path)
        info = dataset_info(dataset_id, run, path.stat().st_size, filename)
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

    def get_dataset(self, dataset_id: str) -> dict:
        row = self.db.one("SELECT info, created FROM datasets WHERE id = ?", (dataset_id,))
        if row is None:
            raise NotFound(f"no dataset {dataset_id!r}")
        return {**json.loads(row["info"]), "created": row["created"]}

    def list_datasets(self) -> list[dict]:
        rows = self.db.query("SELECT info, created FROM datasets ORDER BY created, id")
        return [{**json.loads(r["info"]), "created": r["created"]} for r in rows]

    def load_run(self, dataset_id: str) -> Run:
        self.get_dataset(dataset_id)
        return read_run(self.dataset_path(dataset_id))

    def delete_dataset(self, dataset_id: str) -> None:
        self.get_dataset(dataset_id)
        with self.db.write() as conn:
            conn.execute("DELETE FROM datasets WHERE id = ?", (dataset_id,))
        self.dataset_path(dataset_id).unlink(missing_ok=True)
