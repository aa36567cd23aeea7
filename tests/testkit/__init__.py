"""Helpers shared by the test modules (importable as ``testkit``: pytest puts ``tests/`` on the
path for its ``conftest.py``); fixtures live in the ``conftest.py`` files."""
