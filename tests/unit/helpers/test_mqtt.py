"""tests.helpers.mqtt: a missing broker fails the MQTT tests under CI=true and skips them elsewhere."""

from __future__ import annotations

import pytest

from tests.helpers import mqtt


@pytest.fixture
def no_mosquitto(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(mqtt, "find_mosquitto", lambda: None)


def test_a_missing_broker_fails_under_ci(no_mosquitto: None, monkeypatch: pytest.MonkeyPatch) -> None:
    for value in ("true", "True", "TRUE"):
        monkeypatch.setenv("CI", value)
        with pytest.raises(pytest.fail.Exception, match=r"CI=true but mosquitto is not installed .*scripts/test\.sh"):
            mqtt.require_mosquitto()


@pytest.mark.parametrize("value", [None, "", "false", "0"])
def test_a_missing_broker_skips_outside_ci(no_mosquitto: None, monkeypatch: pytest.MonkeyPatch,
                                           value: str | None) -> None:
    if value is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", value)
    with pytest.raises(pytest.skip.Exception) as exc:
        mqtt.require_mosquitto()
    assert str(exc.value.msg) == mqtt.INSTALL_HINT and "\n" not in mqtt.INSTALL_HINT


def test_an_installed_broker_is_returned_in_and_out_of_ci(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(mqtt, "find_mosquitto", lambda: "/opt/bin/mosquitto")
    for value in ("true", "false"):
        monkeypatch.setenv("CI", value)
        assert mqtt.require_mosquitto() == "/opt/bin/mosquitto"
