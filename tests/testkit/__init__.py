"""Helpers shared by the test modules (``tests.testkit.*``); fixtures live in ``tests/conftest.py``.
No test module imports another test module."""
