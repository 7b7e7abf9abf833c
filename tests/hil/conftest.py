"""Shared fixtures for the HIL protocol tests.

* ``bus_factory`` creates python-can buses and fails the test if one is left
  open (a leaked bus keeps a socket/thread alive and hides shutdown bugs).
* ``vcan_channel`` yields ``"vcan0"`` when SocketCAN vcan is usable. Outside
  the UML harness a missing vcan skips the test with a clear reason; when
  ``MPTSC_REQUIRE_VCAN=1`` (set by ``tests/uml/run_in_uml.sh``) it FAILS, so CI
  can never silently skip the vcan suite.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from typing import Any

import can
import pytest

VCAN_CHANNEL = "vcan0"
REQUIRE_VCAN_ENV = "MPTSC_REQUIRE_VCAN"


def _vcan_problem(channel: str) -> str | None:
    """Return ``None`` if a socketcan bus on *channel* opens, else the reason."""
    try:
        bus = can.Bus(interface="socketcan", channel=channel)
    except Exception as exc:  # noqa: BLE001 - any failure means "no vcan"
        return f"{type(exc).__name__}: {exc}"
    bus.shutdown()
    return None


@pytest.fixture(scope="session")
def vcan_channel() -> str:
    """Name of a working vcan interface, or skip/fail (see module docstring)."""
    problem = _vcan_problem(VCAN_CHANNEL)
    if problem is None:
        return VCAN_CHANNEL
    msg = (
        f"SocketCAN interface {VCAN_CHANNEL} unavailable ({problem}); "
        "run tests/uml/run_in_uml.sh to get vcan under user-mode Linux"
    )
    if os.environ.get(REQUIRE_VCAN_ENV) == "1":
        pytest.fail(f"{REQUIRE_VCAN_ENV}=1 but {msg}", pytrace=False)
    pytest.skip(msg)


BusFactory = Callable[..., can.BusABC]


@pytest.fixture
def bus_factory() -> Iterator[BusFactory]:
    """Factory ``make(**can_bus_kwargs) -> can.BusABC``; fails on leaked buses.

    Tests must call ``bus.shutdown()`` (directly or via a ``with`` block) on
    every bus they create; any bus still open at teardown fails the test and
    is then shut down.
    """
    created: list[can.BusABC] = []

    def make(**kwargs: Any) -> can.BusABC:
        bus = can.Bus(**kwargs)
        created.append(bus)
        return bus

    yield make
    leaked = [b for b in created if not getattr(b, "_is_shutdown", True)]
    for b in leaked:
        b.shutdown()
    if leaked:
        pytest.fail(
            f"{len(leaked)} CAN bus(es) left open by the test: "
            + ", ".join(b.channel_info for b in leaked),
            pytrace=False,
        )


class CanConfig:
    """python-can's configuration sources under a test's control (see :func:`can_config`)."""

    def __init__(self, home, monkeypatch: pytest.MonkeyPatch) -> None:
        self.home = home
        self.mp = monkeypatch

    def env(self, **values: str) -> None:
        """Set ``CAN_<KEY>`` variables: ``env(INTERFACE="virtual", CHANNEL_beta="x")``."""
        for k, v in values.items():
            self.mp.setenv(f"CAN_{k}", v)

    def file(self, sections: dict[str, dict[str, str]]) -> None:
        """Write ``~/.canrc`` (python-can's config file) with these sections."""
        text = "".join(f"[{name}]\n" + "".join(f"{k} = {v}\n" for k, v in keys.items()) + "\n"
                       for name, keys in sections.items())
        (self.home / ".canrc").write_text(text, encoding="utf-8")


@pytest.fixture
def can_config(tmp_path_factory, monkeypatch: pytest.MonkeyPatch) -> CanConfig:
    """No CAN_* environment variables and an empty home (no ~/.canrc) unless the test sets them."""
    for k in list(os.environ):
        if k.startswith("CAN_"):
            monkeypatch.delenv(k)
    home = tmp_path_factory.mktemp("home")
    monkeypatch.setenv("HOME", str(home))
    return CanConfig(home, monkeypatch)
