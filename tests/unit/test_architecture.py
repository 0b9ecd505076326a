"""The roles share only the DBC and uwarm_common: neither imports the other."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _imports(package: str) -> set[str]:
    found = set()
    for path in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module:
                found.add(node.module.split(".")[0])
    return found


@pytest.mark.parametrize("package, forbidden", [
    ("controller", {"plant_emulator", "uwarm_hil"}),
    ("plant_emulator", {"controller", "uwarm_hil"}),
    ("uwarm_common", {"controller", "plant_emulator", "uwarm_hil"}),
])
def test_role_packages_do_not_import_each_other(package, forbidden) -> None:
    assert not (_imports(package) & forbidden)


def test_the_control_law_is_pure() -> None:
    """No I/O, clock or logging in the law, the fuzzy tuner or the core."""
    for name in ("laws.py", "fuzzy.py", "core.py", "velocity.py", "trajectory.py"):
        mods = set()
        for node in ast.walk(ast.parse((ROOT / "controller" / name).read_text())):
            if isinstance(node, ast.Import):
                mods |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module:
                mods.add(node.module)
        assert not mods & {"can", "time", "logging", "socket", "os", "uwarm_common.bus"}, name
