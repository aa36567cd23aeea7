# Set-up and the two main jobs. `make run` and `make test` do all set-up on a fresh machine.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.terrex-installed

# Compiled bytecode is cached in the venv, outside the tree: where PYTHONDONTWRITEBYTECODE is set
# (as on this project's machines) every run would compile the sources again and pytest would
# rewrite every test module's asserts again (about 10 s of each run).
export PYTHONPYCACHEPREFIX := $(abspath $(VENV))/pycache
unexport PYTHONDONTWRITEBYTECODE

.PHONY: install browser run lint types check test proofs bench clean

install: $(STAMP)

# The CPU build of torch goes in first: a bare `torch` requirement would pull a CUDA build.
# The ray extra: the tests run the Ray executor and job backend against a local Ray instance.
$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[test,ray]'
	touch $(STAMP)

# The HTTP service on http://127.0.0.1:8000 (store in ./.terrex; the first start trains the
# demo models in the background, about a minute on 2 cores).
run: install
	$(VENV)/bin/terrex serve

# Debian's chromium and chromium-driver for the workbench's browser tests, installed with
# apt-get when missing (as root). Where that cannot work the browser tests skip and say why.
browser:
	@if command -v chromium >/dev/null && command -v chromedriver >/dev/null; then :; \
	elif command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
	  export DEBIAN_FRONTEND=noninteractive; \
	  { apt-get update -q && apt-get install -y -q --no-install-recommends chromium chromium-driver; } \
	    || echo "make: apt-get could not install chromium and chromium-driver: the browser tests will skip"; \
	else echo "make: no apt-get as root to install chromium and chromium-driver: the browser tests will skip"; fi

# The checked packages: ruff over them and the tests (rules in pyproject.toml), mypy over them.
CHECKED := app costmodel planner bench
FAST := not server and not browser and not ray and not training and not pool and not subprocess and not slow

# pytest-xdist's options for $(1) workers, each test module on one worker (its module fixtures
# start once); none for 0 (one process).
workers = $(if $(filter 0,$(1)),,-n $(1) --dist loadfile)

lint: install
	$(VENV)/bin/ruff check $(CHECKED) tests

types: install
	$(VENV)/bin/mypy

# Before every commit: lint, types and the fast tier (no server, browser, Ray, model training,
# process pool, child process or slow work; tests/conftest.py derives the tiers from what each
# test uses). tests/app/service holds the tests of a running service: not even collected here,
# and the fuzzing plugins only they use are not loaded (1 s). CHECK_WORKERS pytest-xdist workers;
# by default two where two cores are idle as the check starts (their idle share over 0.3 s,
# tests/testkit/idle_cores.py: the 1-minute load average trails a busy minute), else 0, one
# process: each worker collects the whole tier (7-10 CPU-s), which idle cores do side by side,
# while on a busy machine the two workers share one session's CPU (the kernel's autogroups) and
# the second collection is only more work: 56 CPU-s against 46 at load 9 (docs/testing.md).
CHECK_WORKERS ?= $(shell python3 tests/testkit/idle_cores.py 2>/dev/null || echo 0)
check: lint types
	$(PY) -m pytest -q -m "$(FAST)" --ignore=tests/app/service -p no:schemathesis -p no:hypothesispytest \
	  $(call workers,$(CHECK_WORKERS))

# The whole suite, after lint and types: what CI runs. TEST_WORKERS pytest-xdist workers, each
# test module on one worker (its module fixtures, a server or Ray, are started once); 0: one process.
# The planner's kernels are compiled into numba's cache first, once: on a fresh clone every test
# server's warm-up would otherwise compile them (25-90 CPU-s) while its liveness is measured, and a
# server stopped before its compile ends writes no cache, so the next one compiles again.
TEST_WORKERS ?= 2
test: install browser lint types
	$(PY) -c "from planner import warm_up; warm_up()"
	$(PY) -m pytest -q $(call workers,$(TEST_WORKERS))

# Issue 27's proof of no flakes: the Ray and workbench modules PROOF_ROUNDS times in a row, in two
# pytest-xdist workers, beside two busy loops (tests/testkit/rounds.py: one JSON line per round in
# PROOF_OUT, each round's output and phases beside it; the exit status says whether every round passed).
PROOF_ROUNDS ?= 20
PROOF_OUT ?= out/proofs/rounds.jsonl
proofs: install browser
	$(PY) -c "from planner import warm_up; warm_up()"
	mkdir -p $(dir $(PROOF_OUT))
	$(PY) -m tests.testkit.rounds --rounds $(PROOF_ROUNDS) --busy 2 --out $(PROOF_OUT) -- \
	  $(call workers,2) tests/costmodel/test_ray.py tests/app/service/test_workbench.py

bench: install
	$(PY) bench/costmap.py --json
	$(PY) bench/plan.py --json
	$(PY) bench/service.py --json

clean:
	rm -rf $(VENV) out .pytest_cache
