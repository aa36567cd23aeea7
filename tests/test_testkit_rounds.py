"""The proofs' runner (tests/testkit/rounds.py): pytest rounds beside busy loops, one JSON line per
round and arm, the arms alternated, failures counted, the CPU of what a round orphaned reaped."""

import json
import subprocess
import sys

from tests.testkit.rounds import arms_of, outcome_counts, summary_line
from tests.testkit.timing import loaded_limit

QUIET_PYTEST = ["-p", "no:cacheprovider", "-p", "no:schemathesis", "-p", "no:hypothesispytest"]


def test_pytest_summary_lines_are_counted():
    assert outcome_counts("3 failed, 11 passed, 1 skipped in 105.25s (0:01:45)") == {
        "failed": 3, "passed": 11, "skipped": 1}
    assert outcome_counts("1 passed, 2 errors in 0.1s") == {"passed": 1, "errors": 2}
    output = "....F\n=== FAILURES ===\n2 passed here\n=== 1 failed, 4 passed in 2.00s ===\n"
    assert summary_line(output) == "1 failed, 4 passed in 2.00s"
    assert summary_line("no summary\n") == ""


def test_arms_are_labels_with_shell_split_arguments():
    assert arms_of(["n2=-n 2 --dist loadfile", "one=-k 'a or b'"]) == [
        ("n2", ["-n", "2", "--dist", "loadfile"]), ("one", ["-k", "a or b"])]
    assert arms_of([]) == [("run", [])]


def test_rounds_alternate_the_arms_and_report_each_outcome(tmp_path):
    module = tmp_path / "test_tiny.py"
    module.write_text("def test_passes():\n    pass\n\ndef test_fails():\n    assert False\n")
    out = tmp_path / "rounds.jsonl"
    # no busy loop here (it would take a core from the suite) and none of the fuzzing plugins (2.6 CPU-s a run)
    result = subprocess.run([sys.executable, "-m", "tests.testkit.rounds", "--rounds", "2", "--busy", "0",
                             "--out", str(out), "--arm", "passing=-k passes", "--arm", "all=", "--",
                             *QUIET_PYTEST, str(module)],
                            capture_output=True, text=True, timeout=loaded_limit(120))
    assert result.returncode == 1, result.stderr                                  # a round failed
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert [line["arm"] for line in lines] == ["passing", "all", "all", "passing"]  # A B, then B A
    for line in lines:
        if line["arm"] == "passing":
            assert line["rc"] == 0 and line["passed"] == 1 and "failed" not in line, line
        else:
            assert line["rc"] == 1 and line["failed"] == 1 and line["passed"] == 1, line
        assert line["busy"] == 0 and line["subreaper"] and line["cpu_s"] > 0 and line["pytest_s"] >= 0
    assert (tmp_path / "rounds.jsonl.all.2.log").read_text().count("assert False") >= 1


def test_a_stop_file_ends_the_series_before_its_next_run(tmp_path):
    out = tmp_path / "rounds.jsonl"
    (tmp_path / "rounds.jsonl.stop").touch()
    result = subprocess.run([sys.executable, "-m", "tests.testkit.rounds", "--rounds", "3", "--busy", "0",
                             "--out", str(out), "--", *QUIET_PYTEST, str(tmp_path)],
                            capture_output=True, text=True, timeout=loaded_limit(60))
    assert result.returncode == 0 and "stopped before round 1" in result.stdout, result.stderr
    assert not out.exists()
