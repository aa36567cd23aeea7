"""The test suite: folders mirror the packages; shared fixtures in conftest.py, helpers in testkit."""
