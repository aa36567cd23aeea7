"""The suite's proofs under load (issue 27): pytest on some modules N rounds in a row while other
processes keep the cores busy, one JSON line per round and arm — passed, failed, wall seconds and
the CPU-seconds of everything that round started (orphans included).

``python -m tests.testkit.rounds --rounds 20 --out FILE [--busy 2] [--arm LABEL=ARGS]... [--tree LABEL=DIR]...
-- PYTEST_ARGS``

``--busy N`` nice-0-relative busy loops (``python -c 'while True: pass'``, started once for the
whole series, in this process's session: the scheduler weighs them against the tests thread by
thread, as ``make test`` beside them in one shell) are this process's children and run until it
ends. Each ``--arm LABEL=ARGS`` is run once per round with ``ARGS`` (split like a shell) added to
the pytest arguments after ``--``, the arms' order reversed every other round (A B, B A, ...) so that
a drifting load falls on both alike: an A/B of two settings on the same modules at the same time
(``--arm n2="-n 2 --dist loadfile" --arm n3="-n 3 --dist loadfile"``). Without ``--arm``, one arm
named ``run``. ``--tree LABEL=DIR`` runs that arm in another checkout of the project (its working
directory, and first on ``PYTHONPATH`` for every process it starts): an A/B of two trees.

CPU-seconds: this process is a child subreaper (Linux ``PR_SET_CHILD_SUBREAPER``), so a process
the run orphans (a Ray worker its raylet lost, a forkserver's child) is re-parented to it and
reaped here; a round's CPU is the growth of ``RUSAGE_CHILDREN`` over the round, after every
child that ended has been reaped (the busy loops, still running, are not in it). Each round's
pytest output goes to ``FILE.ARM.ROUND.log`` and its phases to ``FILE.ARM.ROUND.jsonl``
(``TERREX_TEST_TIMES``: ``python -m tests.testkit.durations`` reads it). Creating ``FILE.stop`` ends the
series before its next run."""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import re
import resource
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

PR_SET_CHILD_SUBREAPER = 36
# pytest's last line: "=== 3 failed, 11 passed, 1 skipped in 105.2s ===" (with -q: without the rules)
OUTCOME = re.compile(r"(\d+) (passed|failed|errors?|skipped|xfailed|xpassed)\b")
PYTEST_SECONDS = re.compile(r" in ([\d.]+)s\b")


def outcome_counts(last_line: str) -> dict[str, int]:
    """The counts of pytest's summary line (``error`` and ``errors`` as ``errors``)."""
    counts: dict[str, int] = {}
    for number, word in OUTCOME.findall(last_line):
        key = "errors" if word.startswith("error") else word
        counts[key] = counts.get(key, 0) + int(number)
    return counts


def summary_line(output: str) -> str:
    """pytest's summary line: the last line that counts outcomes (empty when there is none)."""
    found = [line for line in output.splitlines() if OUTCOME.search(line) and " in " in line]
    return found[-1].strip("= ") if found else ""


def become_subreaper() -> bool:
    """Have orphans of this process's descendants re-parented to it (Linux; False elsewhere)."""
    try:
        return ctypes.CDLL(None).prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def reap_ended() -> None:
    """Wait for every child that has ended (those re-parented here included), without blocking."""
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return


def children_cpu_seconds() -> float:
    """User + system CPU-seconds of every child this process has waited for."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_arm(pytest_args: list[str], log: Path, times: Path, tree: Path | None = None) -> dict:
    """One pytest run (its output in ``log``, its phases in ``times``; in checkout ``tree``, else
    here): outcome counts, rc, wall, CPU-seconds of its whole process tree."""
    reap_ended()
    env = {**os.environ, "TERREX_TEST_TIMES": str(times)}
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(tree), os.environ.get("PYTHONPATH")]))
    cpu_before, load_before, began = children_cpu_seconds(), os.getloadavg()[0], time.monotonic()
    with log.open("w") as out:
        rc = subprocess.call([sys.executable, "-m", "pytest", "-q", *pytest_args], stdout=out,
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, cwd=tree, env=env)
    wall = time.monotonic() - began
    time.sleep(1.0)  # orphans that end with the run (its leftover check kills what is still alive)
    reap_ended()
    last = summary_line(log.read_text(errors="replace"))
    seconds = PYTEST_SECONDS.search(last)
    return {"rc": rc, **outcome_counts(last), "pytest_s": float(seconds.group(1)) if seconds else None,
            "wall_s": round(wall, 1),
            "cpu_s": round(children_cpu_seconds() - cpu_before, 1), "load": [round(load_before, 1),
            round(os.getloadavg()[0], 1)], "summary": last}


def stop_file(out: Path) -> Path:
    """The file whose existence stops the series before its next run (``FILE.stop``): a series
    ended on time instead of killed in the middle of a round."""
    return Path(f"{out}.stop")


def arms_of(specs: list[str]) -> list[tuple[str, list[str]]]:
    """``LABEL=ARGS`` entries as (label, arguments); one arm ``run`` without any."""
    arms = []
    for spec in specs or ["run="]:
        label, _, args = spec.partition("=")
        arms.append((label, shlex.split(args)))
    return arms


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--out", type=Path, required=True, help="JSON lines, one per round and arm (appended)")
    parser.add_argument("--busy", type=int, default=2, help="busy loops beside the runs (0: none)")
    parser.add_argument("--arm", action="append", default=[], metavar="LABEL=ARGS")
    parser.add_argument("--tree", action="append", default=[], metavar="LABEL=DIR",
                        help="the checkout an arm runs in (default: the working directory)")
    parser.add_argument("pytest_args", nargs="*")
    options = parser.parse_args(argv)
    options.out = options.out.resolve()  # (the phases' file is written from each arm's own directory)
    reaper = become_subreaper()
    loops = [subprocess.Popen([sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL)
             for _ in range(options.busy)]
    arms = arms_of(options.arm)
    trees = {label: Path(folder).resolve() for label, _, folder in (spec.partition("=") for spec in options.tree)}
    failed_rounds = 0
    try:
        for number in range(1, options.rounds + 1):
            for label, extra in (arms if number % 2 else arms[::-1]):
                if stop_file(options.out).exists():
                    print(f"stopped before round {number} ({stop_file(options.out)} exists)", flush=True)
                    return 1 if failed_rounds else 0
                stem = f"{options.out}.{label}.{number}"
                result = run_arm([*extra, *options.pytest_args], Path(f"{stem}.log"), Path(f"{stem}.jsonl"),
                                 trees.get(label))
                line = {"round": number, "arm": label, "busy": options.busy, "subreaper": reaper, **result}
                failed_rounds += result["rc"] != 0
                with options.out.open("a") as out:
                    out.write(json.dumps(line) + "\n")
                print(json.dumps(line), flush=True)
    finally:
        for loop in loops:
            loop.send_signal(signal.SIGKILL)
            loop.wait()
    return 1 if failed_rounds else 0


if __name__ == "__main__":
    sys.exit(main())
