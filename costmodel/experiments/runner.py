"""Run tasks over the cores: worker processes with one torch thread each, a tqdm progress bar
(or over a cluster: an executor with the pool's interface, ``ray_executor.RayExecutor``).

Tasks whose results are cached count as done at once. A task starts when the tasks it needs
(its teacher) are done; among the ready ones the costliest goes first, teachers before the
students waiting for them, so the cores stay busy to the end.
"""

from __future__ import annotations

from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from pathlib import Path

from costmodel.experiments.tasks import Task, cached_result, execute
from costmodel.learn.parallel import init_training_process
from costmodel.core.processes import TRAINING_PRELOAD, forkserver_context


def run_tasks(tasks: dict[str, Task], cache: Path, *, workers: int = 2, desc: str = "trainings",
              show: bool | None = None, executor: Executor | None = None) -> dict[str, dict]:
    """Results of all ``tasks`` by key (running the ones not cached). ``show``: draw the
    progress bar (default: when stderr is a terminal). ``executor``: where the trainings run
    instead of ``workers`` local processes, ``executor.max_workers`` at a time (e.g.
    :class:`costmodel.experiments.ray_executor.RayExecutor`)."""
    from tqdm import tqdm

    results = {key: result for key in tasks if (result := cached_result(cache, key)) is not None}
    pending = {key: task for key, task in tasks.items() if key not in results}
    dependants = {key: 0 for key in tasks}
    for task in tasks.values():
        for dep in task.deps:
            dependants[dep] += 1
    bar = tqdm(total=len(tasks), initial=len(results), desc=desc, unit="model", disable=None if show is None else not show)

    def ready() -> list[Task]:
        found = [task for task in pending.values() if all(dep in results for dep in task.deps)]
        return sorted(found, key=lambda task: (-dependants[task.key], -task.weight, task.key))

    try:
        if executor is not None:
            _run_pool(pending, results, ready, cache, bar, executor.max_workers, executor)
        elif workers <= 1:
            _run_inline(pending, results, ready, cache, bar)
        else:
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=forkserver_context(TRAINING_PRELOAD),
                                       initializer=init_training_process)
            _run_pool(pending, results, ready, cache, bar, workers, pool)
    finally:
        bar.close()
    return results


def _run_inline(pending, results, ready, cache, bar) -> None:
    import torch

    threads = torch.get_num_threads()
    try:
        while pending:
            task = ready()[0]
            results[task.key] = execute(task.spec, task.key, str(cache))
            del pending[task.key]
            bar.update(1)
    finally:
        torch.set_num_threads(threads)


def _run_pool(pending, results, ready, cache, bar, workers: int, pool: Executor) -> None:
    running: dict[Future, str] = {}
    with pool:
        try:
            while pending or running:
                for task in ready():
                    if len(running) >= workers:
                        break
                    if task.key not in running.values():
                        running[pool.submit(execute, task.spec, task.key, str(cache))] = task.key
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    key = running.pop(future)
                    results[key] = future.result()
                    del pending[key]
                    bar.update(1)
        except BaseException:
            for future in running:
                future.cancel()
            raise
