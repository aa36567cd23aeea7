"""What a parse worker (app/service/parse_pool.py) does with an upload: read it with the core's
readers, check it, and leave in the store's ``tmp/`` what the service then moves into place.

Arguments and results are small (paths, descriptions): a map never crosses to the service,
which only renames the map file and commits its row (``Store.publish_map``,
``Store.publish_dataset``). Errors of the readers name the upload (``upload_errors``).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from app.service.map_payloads import map_from_file, map_from_json_bytes
from app.store.datasets import describe_run_file
from app.store.maps import PreparedMap, prepare_map
from costmodel.core.errors import FormatError, TerrexError


@contextmanager
def upload_errors(label: str | None, path: Path | None = None) -> Iterator[None]:
    """Errors about an upload's temporary file name the upload (``label``) instead; and what the
    libraries under the readers raise on corrupt bytes (h5py: OSError, KeyError, RuntimeError;
    numpy and decoders: ValueError, ArithmeticError) is the upload's fault, a 4xx. The readers
    themselves raise FormatError for bad content: a TypeError, IndexError or AttributeError out
    of them is a bug, a 500 (``costmodel.core.errors``). A MemoryError passes: in a parse worker
    it is a limit passed (app/service/parse_pool.py, 413)."""
    label = label or "upload"
    try:
        yield
    except TerrexError as exc:
        raise type(exc)(str(exc).replace(str(path), label) if path else str(exc)) from None
    except (OSError, ValueError, KeyError, RuntimeError, ArithmeticError) as exc:
        raise FormatError(f"{label}: not readable ({type(exc).__name__}: {exc})") from None


def convert_map(path: Path, label: str | None, tmp: Path, *, json_body: bool = False,
                resolution: float | None = None, height_scale: float | None = None) -> PreparedMap:
    """The upload at ``path`` (a JSON body with ``json_body``, else a file of any map format,
    ``label`` its file name) read as a map and written as a map file in folder ``tmp``."""
    with upload_errors(label or ("the JSON map" if json_body else None), path):
        if json_body:
            terrain, source = map_from_json_bytes(path.read_bytes())
        else:
            terrain, source = map_from_file(path, label, resolution=resolution, height_scale=height_scale)
        return prepare_map(terrain, source, tmp)


def describe_dataset(path: Path, filename: str | None) -> dict:
    """The description of the run file uploaded at ``path`` (``describe_run_file``)."""
    with upload_errors(filename, path):
        return describe_run_file(path, filename)
