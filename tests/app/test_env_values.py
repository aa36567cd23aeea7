"""The service's environment values (app/service/env_values.py): one message per kind, the same
from the settings as from the work pools' ``TERREX_WORKER_NICE``."""

import pytest

from app.service.env_values import env_value
from app.service.settings import Settings
from costmodel.core.errors import TerrexError


@pytest.mark.parametrize("raw, kind, minimum, expected", [
    (None, int, 1, 7), ("  ", float, 1, 7), (" 3 ", int, 1, 3), ("2.5", float, 0.01, 2.5),
    ("on", bool, 0, True), ("0", bool, 0, False), ("x", str, 0, "x")])
def test_a_value_is_read_as_its_kind_or_defaults_when_unset(raw, kind, minimum, expected):
    assert env_value("TERREX_X", raw, kind, minimum, 7 if kind is not bool else None) == expected


@pytest.mark.parametrize("variable, raw, message", [
    ("TERREX_WORK_THREADS", "0", "TERREX_WORK_THREADS must be a whole number, 1 or more, got '0'"),
    ("TERREX_WORK_THREADS", "two", "TERREX_WORK_THREADS must be a whole number, 1 or more, got 'two'"),
    ("TERREX_DB_BUSY_TIMEOUT_S", "0", "TERREX_DB_BUSY_TIMEOUT_S must be a number, 0.01 or more, got '0'"),
    ("TERREX_SESSION_TTL_S", "nan", "TERREX_SESSION_TTL_S must be a number, 1 or more, got 'nan'"),
    ("TERREX_OPEN_METRICS", "maybe", "TERREX_OPEN_METRICS must be a flag (1 or 0), got 'maybe'")])
def test_the_settings_refuse_a_malformed_value_with_its_kind(monkeypatch, variable, raw, message):
    monkeypatch.setenv(variable, raw)
    with pytest.raises(TerrexError) as refused:
        Settings.from_env()
    assert str(refused.value) == message
