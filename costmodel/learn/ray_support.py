"""Ray: joining a cluster (or starting a local one), checking it can train, and Ray tasks.

``connect(address)`` takes the address forms of docs/scale-out.md — ``local`` (start a Ray
instance in this process, using this machine's cores), ``auto`` (the cluster this machine
is part of), ``HOST:PORT`` (a cluster's head, as a driver on the cluster's network) and
``ray://HOST:PORT`` (the head's Ray Client port, from anywhere) — with a bounded connect
time: an address nobody answers is a :class:`TerrexError` within ``timeout_s``, never a
hang. It then runs a probe task on the cluster: a cluster whose Python cannot import
terrex, or trains with other code than this process (another version of the training
code or of torch, which would give other numbers under the same cache keys), is refused
with a message that says so.

Tasks run with the same torch thread count as a worker of the experiments' process pool
(one: :func:`task_threads`), so their numbers are bit for bit the pool's. ``ray`` is an
optional dependency (``pip install 'terrex[ray]'``); it is imported on first use.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any
from urllib.parse import urlsplit

from costmodel.core.errors import TerrexError
from costmodel.learn.parallel import use_training_map

LOCAL = "local"
AUTO = "auto"
# Ray's own default for tasks: a task whose worker dies (killed, out of memory, node lost)
# runs again up to this many times before its caller sees the failure.
MAX_RETRIES = int(os.environ.get("TERREX_RAY_MAX_RETRIES", 3))
CONNECT_TIMEOUT_S = float(os.environ.get("TERREX_RAY_CONNECT_TIMEOUT", 60))
TASK_THREADS = 1  # torch threads per task: what a pool worker of the experiments uses
# Ray lowers its task workers' priority by 15 nice levels (its `worker_niceness`), so beside
# other busy processes of the same session a training gets a few per cent of a core (an experiment
# or job beside two busy loops barely ran). A local instance's workers run at the priority of the
# process that started it, as the process pool's workers do; a cluster keeps its own setting
# (`RAY_worker_niceness=0 ray start ...` does the same there).
WORKER_NICENESS = 0


def local_system_config() -> dict:
    """Ray's ``_system_config`` for a local instance: its task workers not niced. A new dict
    each time: ``ray.init`` adds the session's own entries (its spilling folder) to the one given."""
    return {"worker_niceness": WORKER_NICENESS}


def import_ray():
    """The ``ray`` module; a clear error when the optional dependency is missing."""
    try:
        import ray
    except ImportError:
        raise TerrexError("Ray is not installed: pip install 'terrex[ray]'") from None
    return ray


@dataclass
class RaySession:
    """A connection of this process to Ray. ``owns``: this session called ``ray.init`` (and
    disconnects on :meth:`close`; a local instance it started stops then)."""

    address: str
    owns: bool
    cpus: int
    probe: dict

    def close(self) -> None:
        if self.owns:
            import_ray().shutdown()
            self.owns = False

    def __enter__(self) -> RaySession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def check_address(address: str) -> str:
    """``address`` if it is one of the forms ``local``, ``auto``, ``HOST:PORT``,
    ``ray://HOST:PORT``; a clear error otherwise."""
    if address in (LOCAL, AUTO):
        return address
    host_port(address)
    return address


def host_port(address: str) -> tuple[str, int]:
    """Host and port of ``HOST:PORT`` or ``ray://HOST:PORT``."""
    parts = urlsplit(address if "://" in address else f"gcs://{address}")
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme not in ("ray", "gcs") or not parts.hostname or port is None or parts.path not in ("", "/"):
        raise TerrexError(f"{address!r} is not a Ray address: give 'local', 'auto', HOST:PORT (the head's GCS "
                          f"port, e.g. head:6379) or ray://HOST:PORT (the head's Ray Client port, e.g. ray://head:10001)")
    return parts.hostname, port


def connect(address: str = LOCAL, *, num_cpus: int | None = None, timeout_s: float = CONNECT_TIMEOUT_S,
            **init_options: Any) -> RaySession:
    """Join the Ray cluster at ``address`` (or start a local instance with ``num_cpus`` CPUs,
    default all) and probe it (:func:`probe_cluster`). A process already connected to Ray
    keeps that connection (the session then does not own it). ``init_options`` go to
    ``ray.init`` (e.g. ``object_store_memory``)."""
    ray = import_ray()
    address = check_address(address)
    owns = not ray.is_initialized()
    if owns:
        if address == LOCAL:
            # address "local": a new instance, even where `ray start` left a cluster running
            init_options.setdefault("_system_config", local_system_config())
            ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, logging_level=logging.WARNING,
                     **init_options)
        else:
            if address != AUTO:
                _check_reachable(address, min(timeout_s, 10.0))
            _check_answers(address, timeout_s)
            try:
                ray.init(address, logging_level=logging.WARNING, **init_options)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise TerrexError(f"could not connect to the Ray cluster at {address}: {first_line(exc)}") from None
    try:
        found = probe_cluster(address, timeout_s)
        cpus = int(ray.cluster_resources().get("CPU", 0))
    except BaseException:
        if owns:
            ray.shutdown()
        raise
    return RaySession(address=address, owns=owns, cpus=cpus, probe=found)


def _check_reachable(address: str, timeout_s: float) -> None:
    """A TCP connection to the address's port, so that a wrong host or port is reported in
    seconds (``ray.init`` retries an unanswered GCS address for minutes)."""
    host, port = host_port(address)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise TerrexError(f"no Ray cluster at {address}: cannot connect to {host}:{port} "
                          f"({exc.strerror or exc.__class__.__name__})") from None


def _check_answers(address: str, timeout_s: float) -> None:
    """One gRPC request to ``address`` from this process, given up after ``timeout_s``:
    ``ray.init`` has no overall deadline (it retries a port that accepts but does not answer
    for minutes) and must run in the thread that then uses Ray, so it cannot be abandoned.
    A GCS address (``HOST:PORT``, ``auto``) is asked for its cluster id, the first request
    ``ray.init`` makes; a Ray Client address must complete gRPC's handshake (Ray Client bounds
    its own requests after that). Any answer will do, a refusal too: ``ray.init`` reports those.
    The channel is Ray's own (``RAY_USE_TLS`` and token authentication as ``ray.init`` has them)."""
    import grpc
    from ray._private.grpc_utils import init_grpc_channel
    from ray._private.services import canonicalize_bootstrap_address
    from ray.core.generated import gcs_service_pb2, gcs_service_pb2_grpc

    client = address.startswith("ray://")
    target = "{}:{}".format(*host_port(address)) if client else canonicalize_bootstrap_address(address)
    if target is None:                      # `auto` and no Ray instance on this machine: ray.init says so
        return
    deadline = time.monotonic() + timeout_s
    with init_grpc_channel(target) as channel:
        try:
            grpc.channel_ready_future(channel).result(timeout=timeout_s)
            if not client:
                gcs_service_pb2_grpc.NodeInfoGcsServiceStub(channel).GetClusterId(
                    gcs_service_pb2.GetClusterIdRequest(), timeout=max(deadline - time.monotonic(), 0.1))
        except grpc.FutureTimeoutError:
            raise TerrexError(f"could not connect to the Ray cluster at {address} within {timeout_s:g} s "
                              f"(TERREX_RAY_CONNECT_TIMEOUT sets the limit)") from None
        except grpc.RpcError as exc:
            if exc.code() == grpc.StatusCode.DEADLINE_EXCEEDED:
                raise TerrexError(f"the Ray cluster at {address} did not answer within {timeout_s:g} s "
                                  f"(TERREX_RAY_CONNECT_TIMEOUT sets the limit)") from None


def first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def local_versions() -> dict:
    """What decides a training's numbers here: terrex's version, the training code's digest,
    torch's version."""
    from importlib.metadata import version

    import torch

    from costmodel.learn.provenance import training_digest

    return {"terrex": version("terrex"), "training_code": training_digest(), "torch": torch.__version__}


def probe_cluster(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> dict:
    """Run one task on the cluster that imports terrex and reports :func:`local_versions`
    there; a clear error when it cannot, or when the versions differ from this process's."""
    ray = import_ray()

    # Defined here so that Ray ships the function's code by value: a cluster without terrex
    # can run it and say so (a module-level function would fail to unpickle there).
    def probe() -> dict:
        import platform
        import sys
        try:
            from costmodel.learn.ray_support import local_versions
            return {"python": platform.python_version(), **local_versions()}
        except ImportError as exc:
            return {"python": platform.python_version(), "executable": sys.executable, "error": str(exc)}

    ref = ray.remote(probe).options(num_cpus=0, max_retries=0, name="terrex-probe").remote()
    try:
        found = ray.get(ref, timeout=timeout_s)
    except ray.exceptions.GetTimeoutError:
        ray.cancel(ref, force=True)
        raise TerrexError(f"the Ray cluster at {address} ran no probe task within {timeout_s:g} s "
                          f"(no node has room, or none has joined)") from None
    except ray.exceptions.RayError as exc:
        raise TerrexError(f"the Ray cluster at {address} could not run a probe task: {first_line(exc)}") from None
    here = local_versions()
    if "error" in found:
        raise TerrexError(f"the Ray cluster at {address} cannot import terrex ({found['error']}; Python "
                          f"{found['executable']}): install terrex {here['terrex']} on every node "
                          f"(pip install 'terrex[ray]', docs/scale-out.md)")
    differ = [f"{key} {found[key]} there, {here[key]} here" for key in here if found.get(key) != here[key]]
    if differ:
        raise TerrexError(f"the Ray cluster at {address} trains with other code than this machine "
                          f"({'; '.join(differ)}): install the same terrex and torch on the cluster, or the "
                          f"results would differ from this machine's under the same cache keys")
    return found


def task_threads(count: int = TASK_THREADS) -> None:
    """Set torch's threads in a task's worker process (as the process pool's initializer does;
    the inter-op pool can be sized once per process, later calls keep it)."""
    import torch

    torch.set_num_threads(count)
    try:
        torch.set_num_interop_threads(count)
    except RuntimeError:
        pass


def task_error(exc: BaseException, what: str, retries: int) -> BaseException:
    """The error a caller should see for a Ray task that failed: a TerrexError raised in the
    task as itself, a worker or node that died (after ``retries`` retries) or a missing
    package as a TerrexError saying so; anything else (a bug) as it came."""
    ray = import_ray()
    if isinstance(exc, ray.exceptions.RayTaskError):
        cause = exc.cause
        if isinstance(cause, TerrexError):
            return TerrexError(str(cause))
        if isinstance(cause, ImportError):
            return TerrexError(f"{what}: a Ray worker cannot import terrex ({cause}); install it on every node")
        return exc
    if isinstance(exc, (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                        ray.exceptions.OwnerDiedError, ray.exceptions.ObjectLostError)):
        return TerrexError(f"{what}: the Ray worker running it died, {1 + retries} tries in all "
                           f"({first_line(exc)})")
    if isinstance(exc, ray.exceptions.RaySystemError):
        return TerrexError(f"{what}: Ray could not run the task ({first_line(exc)})")
    return exc


def _call(fn: Callable, shared: Any, item: Any, threads: int) -> Any:
    task_threads(threads)
    return fn(shared, item)


@cache
def remote(fn: Callable):
    """``fn`` as a Ray remote function (one CPU), made once per function."""
    return import_ray().remote(num_cpus=1)(fn)


class RayMap:
    """A :class:`costmodel.learn.parallel.TrainingMap` whose trainings are Ray tasks (one CPU and
    :data:`TASK_THREADS` torch threads each; ``shared`` goes to the object store once)."""

    parallel = True

    def __init__(self, *, max_retries: int = MAX_RETRIES, threads: int = TASK_THREADS) -> None:
        self.max_retries = max_retries
        self.threads = threads

    def map(self, fn: Callable, shared: Any, items: Sequence, on_done: Callable[[int, Any], None] | None = None) -> list:
        ray = import_ray()
        shared_ref = ray.put(shared)
        task = remote(_call).options(max_retries=self.max_retries, name=f"terrex-{fn.__name__.strip('_')}")
        refs = [task.remote(fn, shared_ref, item, self.threads) for item in items]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list = [None] * len(refs)
        pending = list(refs)
        try:
            while pending:
                (ready,), pending = ray.wait(pending, num_returns=1)
                try:
                    results[index[ready]] = ray.get(ready)
                except ray.exceptions.RayError as exc:
                    raise task_error(exc, f"training {index[ready] + 1} of {len(refs)}", self.max_retries) from None
                if on_done is not None:
                    on_done(index[ready], results[index[ready]])
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        return results


def parallel_trainings(max_retries: int = MAX_RETRIES):
    """A block in which independent trainings (auto candidates, ensemble members) are Ray tasks."""
    return use_training_map(RayMap(max_retries=max_retries))
