"""Shared fixtures: the isolated loopback namespace, and vcan0 skips."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

from uwarm_common.bus import socketcan_available, vcan_exists
from uwarm_common.netns import isolated_command, unshare_prefix

PY = sys.executable


@pytest.fixture(scope="session")
def isolated() -> Callable[..., subprocess.CompletedProcess[str]]:
    """Run a command tree inside a fresh private network namespace holding only lo."""
    if unshare_prefix() is None:
        pytest.skip("cannot create an isolated network namespace (unshare --net and "
                    "unprivileged user namespaces both refused)")

    def run(argv: Sequence[str], timeout: float = 300.0,
            cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
        return subprocess.run(isolated_command(list(argv)), capture_output=True, text=True,
                              timeout=timeout, cwd=cwd)

    return run


def _missing(reason: str) -> None:
    """Skip, or fail where vcan tests must run (CI's guest sets UWARM_REQUIRE_VCAN=1)."""
    if os.environ.get("UWARM_REQUIRE_VCAN"):
        pytest.fail(f"UWARM_REQUIRE_VCAN is set but {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="session")
def vcan0() -> str:
    if not socketcan_available():
        _missing("no SocketCAN in this kernel (AF_CAN: errno 97); vcan0 tests run on "
                 "machines with it (tools/setup_vcan.sh), or in a guest: tools/vcan-vm")
    if not vcan_exists("vcan0"):
        _missing("SocketCAN present but no vcan0 interface: run tools/setup_vcan.sh")
    return "vcan0"


@pytest.fixture(scope="session")
def root() -> None:
    if os.geteuid() != 0:
        _missing("needs root (creates network interfaces)")


@pytest.fixture(scope="session")
def can_utils() -> None:
    missing = [t for t in ("candump", "canplayer") if shutil.which(t) is None]
    if missing:
        _missing(f"no {', '.join(missing)} (apt install can-utils)")


@pytest.fixture(autouse=True)
def no_leaked_buses(monkeypatch):
    """Fail a test that leaves a python-can bus open (as python-can's own suite does)."""
    import can

    opened: list[can.BusABC] = []
    real_init = can.BusABC.__init__

    def tracking_init(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        real_init(self, *args, **kwargs)
        opened.append(self)

    monkeypatch.setattr(can.BusABC, "__init__", tracking_init)
    yield
    leaked = [b for b in opened if not b._is_shutdown]
    for bus in leaked:
        bus.shutdown()
    assert not leaked, f"test left {len(leaked)} CAN bus(es) open: {leaked}"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):  # type: ignore[no-untyped-def]
    """With UWARM_REQUIRE_VCAN set, a vcan test that skips for any reason is a failure."""
    outcome = yield
    report = outcome.get_result()
    if report.skipped and os.environ.get("UWARM_REQUIRE_VCAN") and "vcan" in item.keywords:
        report.outcome = "failed"
        report.longrepr = f"UWARM_REQUIRE_VCAN is set but the test skipped: {report.longrepr}"


BUS_TESTS = Path(__file__).resolve().parent / "bus"


def pytest_collection_modifyitems(config, items):  # type: ignore[no-untyped-def]
    """Every test in tests/bus is a ``bus`` test: a real-time pair (or its scenario) that must
    have the machine to itself, so the README runs them alone (``-m bus``) after the rest has
    run in parallel (``-m 'not bus' -n auto``)."""
    for item in items:
        if item.path.is_relative_to(BUS_TESTS):
            item.add_marker(pytest.mark.bus)
