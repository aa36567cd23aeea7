"""The experiments' trainings as Ray tasks: an executor in place of the runner's process pool.

``RayExecutor(session).submit(execute, spec, key, cache)`` is what the runner asks of its
process pool — a future of ``execute(spec, key, cache)``'s result, with the model stored in
``cache/models/<key>/`` when the future is done — but the training runs as a Ray task,
anywhere on the cluster, with nothing shared but Ray's object store: the driver puts each
input file the task reads (its runs and test runs, ``spec["runs"]``/``spec["test"]``, and
its teacher's artifact, ``spec["teacher"]``) into the object store once; the task writes
them into a temporary folder of its own laid out as the cache, runs the very same
``execute`` there with one torch thread (as a pool worker does), and returns the result and
the files of its model folder; the driver writes them into its cache (``result.json``
last: the cache's mark of a finished training, so a training is in the cache whole or not
at all). Cancelling a future (Ctrl-C in the runner) cancels its task (``ray.cancel``).
"""

from __future__ import annotations

import tempfile
import threading
from collections.abc import Iterator
from concurrent.futures import Executor, Future, InvalidStateError, ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

from costmodel.io.model_files import CARD_FILE, WEIGHTS_FILE
from costmodel.experiments.tasks import model_dir, write_model_files
from costmodel.learn.ray_support import MAX_RETRIES, RaySession, connect, import_ray, remote, task_error, task_threads


def input_files(spec: dict) -> list[str]:
    """The files (relative to the cache) a task of ``spec`` reads: its runs, its test runs and
    its teacher's artifact."""
    files = list(spec["runs"]) + list(spec["test"])
    if spec.get("teacher"):
        teacher = model_dir(Path("."), spec["teacher"])
        files += [str(teacher / name) for name in (WEIGHTS_FILE, CARD_FILE)]
    return files


def run_in_task(fn, spec: dict, key: str, inputs: dict) -> tuple[dict, dict[str, bytes]]:
    """In the Ray worker: ``fn(spec, key, cache)`` over a private cache holding ``inputs``
    (relative path → object reference); returns its result and its model folder's files."""
    ray = import_ray()
    task_threads()
    with tempfile.TemporaryDirectory(prefix="terrex-task-") as tmp:
        root = Path(tmp)
        for relative, data in zip(inputs, ray.get(list(inputs.values()))):
            path = root / relative
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        result = fn(spec, key, tmp)
        folder = model_dir(root, key)
        return result, {path.name: path.read_bytes() for path in sorted(folder.iterdir()) if path.is_file()}


class RayFuture(Future):
    """A runner's future whose :meth:`cancel` cancels the Ray task behind it."""

    def __init__(self, ref) -> None:
        super().__init__()
        self.ref = ref

    def cancel(self) -> bool:
        if self.done():
            return False
        try:
            import_ray().cancel(self.ref, force=True)
        except Exception:  # noqa: BLE001 - Ray already gone (Ctrl-C reaches its processes too)
            pass
        return super().cancel()


class RayExecutor(Executor):
    """The runner's pool on a Ray cluster (see the module docstring). ``max_workers``: how
    many trainings the runner keeps in flight (default the cluster's CPUs when connected)."""

    def __init__(self, session: RaySession, *, max_retries: int = MAX_RETRIES, max_workers: int | None = None) -> None:
        self.session = session
        self.max_retries = max_retries
        self.max_workers = max(1, max_workers or session.cpus)
        self._objects: dict[Path, object] = {}
        self._lock = threading.Lock()
        # The driver's writes into the cache, off Ray's callback thread.
        self._writer = ThreadPoolExecutor(1, thread_name_prefix="terrex-ray-results")
        self._futures: set[RayFuture] = set()
        self._shut = False

    @property
    def description(self) -> str:
        return f"--ray {self.session.address}"

    def _put(self, path: Path):
        """The object-store copy of a file (put once: pools and models never change)."""
        with self._lock:
            if path not in self._objects:
                self._objects[path] = import_ray().put(path.read_bytes())
            return self._objects[path]

    def submit(self, fn, spec: dict, key: str, cache: str) -> RayFuture:  # type: ignore[override]  # the runner's narrower submit(fn, spec, key, cache)
        if self._shut:
            raise RuntimeError("cannot schedule new futures after shutdown")
        cache = Path(cache)
        inputs = {relative: self._put(cache / relative) for relative in input_files(spec)}
        task = remote(run_in_task).options(name=f"terrex-train-{key}", max_retries=self.max_retries)
        ref = task.remote(fn, spec, key, inputs)
        future = RayFuture(ref)
        self._futures.add(future)

        def finished(done: Future) -> None:
            try:
                self._writer.submit(self._collect, done, future, cache, key)
            except RuntimeError:  # shut down after a cancel: nobody waits for this result
                pass

        ref.future().add_done_callback(finished)
        return future

    def _collect(self, done: Future, future: RayFuture, cache: Path, key: str) -> None:
        try:
            try:
                result, files = done.result()
            except BaseException as exc:  # noqa: BLE001 - the runner sees it through the future
                if not future.cancelled():
                    future.set_exception(task_error(exc, f"training {key}", self.max_retries))
                return
            if future.cancelled():
                return
            write_model_files(model_dir(cache, key), files)
            future.set_result(result)
        except InvalidStateError:  # cancelled meanwhile
            pass
        except BaseException as exc:  # noqa: BLE001 - e.g. a full disk while writing the cache
            try:
                future.set_exception(exc)
            except InvalidStateError:
                pass
        finally:
            self._futures.discard(future)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._shut = True
        if cancel_futures:
            for future in list(self._futures):
                future.cancel()
        self._writer.shutdown(wait=wait)


@contextmanager
def ray_executor(address: str | None) -> Iterator[RayExecutor | None]:
    """A :class:`RayExecutor` on the cluster at ``address`` (``local``: a Ray instance started
    here) for the block, disconnected after it; None for ``address`` None (the process pool)."""
    if address is None:
        yield None
        return
    with connect(address) as session:
        yield RayExecutor(session)
