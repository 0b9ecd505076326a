"""The plant's layout (issue 22): one node module for both profiles, within the size limits;
the physics apart from the I/O."""

from __future__ import annotations

import ast
from pathlib import Path

from tests.source_scan import imported_modules

ROOT = Path(__file__).resolve().parents[2]
PLANT = ROOT / "plant_emulator"
SHARED_LINK = [ROOT / "uwarm_common" / n for n in (
    "codec.py", "message_codec.py", "streams.py",
    "operator_link.py")]


def _sizes(path: Path) -> list[tuple[str, str, int]]:
    return [(type(n).__name__, n.name, n.end_lineno - n.lineno + 1)  # type: ignore[operator]
            for n in ast.walk(ast.parse(path.read_text()))
            if isinstance(n, ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)]


def test_no_class_over_200_lines_no_function_over_80() -> None:
    files = [*PLANT.rglob("*.py"), *SHARED_LINK]
    too_big = [(p.relative_to(ROOT).as_posix(), name, n) for p in files
               for kind, name, n in _sizes(p)
               if n > (200 if kind == "ClassDef" else 80)]
    assert not too_big


def test_one_node_module_for_both_profiles_within_150_lines() -> None:
    nodes = [p.name for p in PLANT.rglob("*.py") if "node" in p.stem and p.stem != "node_config"]
    assert nodes == ["node.py"]
    assert len((PLANT / "node.py").read_text().splitlines()) <= 150


def test_the_physics_knows_no_bus_nor_clock() -> None:
    impure = {"can", "canopen", "time", "socket", "uwarm_common.port", "uwarm_common.timing",
              "plant_emulator.hardware"}
    for path in (PLANT / "physics").glob("*.py"):
        mods = imported_modules(path)
        assert not {m for m in mods if m in impure or m.split(".")[0] in impure
                    or m.startswith("plant_emulator.hardware")}, path.name
