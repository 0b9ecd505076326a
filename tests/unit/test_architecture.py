"""The roles share only the DBC and uwarm_common: neither imports the other."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.source_scan import imported_modules

ROOT = Path(__file__).resolve().parents[2]


def _imports(package: str) -> set[str]:
    """The top-level packages the modules of ``package`` import."""
    return {m.split(".")[0] for path in (ROOT / package).rglob("*.py")
            for m in imported_modules(path)}


@pytest.mark.parametrize("package, forbidden", [
    ("controller", {"plant_emulator", "uwarm_hil"}),
    ("plant_emulator", {"controller", "uwarm_hil"}),
    ("uwarm_common", {"controller", "plant_emulator", "uwarm_hil"}),
])
def test_role_packages_do_not_import_each_other(package, forbidden) -> None:
    assert not (_imports(package) & forbidden)


IMPURE = {"can", "time", "logging", "socket", "os", "uwarm_common.bus", "uwarm_common.port",
          "uwarm_common.timing"}


def test_the_control_law_and_the_supervisor_are_pure() -> None:
    """No I/O, clock or logging in the laws, the fuzzy tuner, the core or the supervisor."""
    files = [*(ROOT / "controller" / "laws").glob("*.py")] + [
        ROOT / "controller" / n for n in ("fuzzy.py", "core.py", "rehearsal.py", "trajectory.py",
                                          "supervisor.py", "contract.py")]
    files += [ROOT / "plant_emulator" / n for n in ("lag.py", "stepping.py")]
    files += [*(ROOT / "plant_emulator" / "physics").glob("*.py"),  # the arm's physics
              *(ROOT / "plant_emulator" / "drives").glob("*.py"),
              ROOT / "uwarm_common" / "cia402.py"]
    assert len(files) > 8
    for path in files:
        assert not imported_modules(path) & IMPURE, path.name


@pytest.mark.parametrize("package", ["controller", "plant_emulator"])
def test_only_the_hardware_interface_knows_frames(package) -> None:
    """Signal names and the bus live in the hardware interface (and the wiring's types)."""
    for path in (ROOT / package).glob("*.py"):
        text = path.read_text()
        if path.name not in ("hardware.py", "dbc_link.py"):
            assert "TorqueCmd_" not in text and "Encoder_" not in text, path.name
        if path.name not in ("hardware.py", "dbc_link.py", "node.py", "node_parts.py", "cli.py",
                             "cia402_hardware.py", "cia402_bringup.py", "cia402_link.py"):
            assert "can" not in {m.split(".")[0] for m in imported_modules(path)}, path.name


def test_only_the_plants_hardware_folder_knows_frames() -> None:
    """plant_emulator: signal names only in ``hardware/``; the bus there, in the node's
    wiring and the CLI (its physics and drives: pure, above)."""
    hardware = ROOT / "plant_emulator" / "hardware"
    for path in (ROOT / "plant_emulator").rglob("*.py"):
        if hardware in path.parents:
            continue
        text = path.read_text()
        assert "TorqueCmd_" not in text and "Encoder_" not in text, path.name
        if path.name not in ("node.py", "cli.py"):
            assert "can" not in {m.split(".")[0] for m in imported_modules(path)}, path.name


def test_the_node_uses_its_io_only_through_the_contract() -> None:
    """The controller node (controller/node.py and its parts, node_parts.py) reaches its I/O
    (``self.hw``) only by the members ControllerIO declares, and never assigns to one of
    them (issue 22: values, not shared state)."""
    contract = ast.parse((ROOT / "controller" / "contract.py").read_text())
    protocol = next(n for n in contract.body
                    if isinstance(n, ast.ClassDef) and n.name == "ControllerIO")
    declared = {n.name for n in protocol.body if isinstance(n, ast.FunctionDef)} | {
        n.target.id for n in protocol.body
        if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)}
    used, assigned = set(), set()
    for node in (n for f in ("node.py", "node_parts.py")
                 for n in ast.walk(ast.parse((ROOT / "controller" / f).read_text()))):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Attribute) \
                and node.value.attr == "hw":
            used.add(node.attr)
            if isinstance(node.ctx, ast.Store | ast.Del):
                assigned.add(node.attr)
    assert used and used <= declared, used - declared
    assert not assigned, assigned
    assert "sample" in {n.target.id for n in ast.walk(contract)  # the value types are there
                        if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)}


def test_every_module_docs_architecture_names_by_path_exists() -> None:
    import re

    text = (ROOT / "docs" / "architecture.md").read_text()
    named = set(re.findall(r"`((?:[a-z_0-9]+/)+[a-z_0-9]+\.py)(?::[^`]*)?`", text))
    assert len(named) > 30
    assert not {p for p in named if not (ROOT / p).is_file()}
    # `path.py: name`: the name is defined at the top of that module
    for path, name in re.findall(r"`((?:[a-z_0-9]+/)+[a-z_0-9]+\.py): ([A-Za-z_]\w*)", text):
        tree = ast.parse((ROOT / path).read_text())
        defined = {n.name for n in tree.body
                   if isinstance(n, ast.FunctionDef | ast.ClassDef)} | {
            t.id for n in tree.body if isinstance(n, ast.Assign) for t in n.targets
            if isinstance(t, ast.Name)}
        assert name in defined, (path, name)


def test_every_package_is_in_docs_architecture() -> None:
    """A newcomer finds each room from the doc: every package of the four roles is named
    there (as its folder, or by a module path inside it)."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    packages = sorted(str(p.parent.relative_to(ROOT))
                      for role in ("controller", "plant_emulator", "uwarm_common", "uwarm_hil")
                      for p in (ROOT / role).rglob("__init__.py"))
    assert "uwarm_hil/launch" in packages and len(packages) > 15
    assert not [p for p in packages if f"`{p}/" not in text], packages


def test_uwarm_hil_has_rooms_not_a_flat_list() -> None:
    """Commands in commands/, library modules in their rooms: at the top only the entry
    point, and every subcommand's module in commands/, which holds nothing else."""
    from uwarm_hil.cli import COMMANDS

    top = {p.name for p in (ROOT / "uwarm_hil").glob("*.py")}
    assert top == {"__init__.py", "cli.py"}, top
    modules = {module for module, _ in COMMANDS.values()}
    assert all(m.startswith("commands.") for m in modules), modules
    files = {f"commands.{p.stem}" for p in (ROOT / "uwarm_hil" / "commands").glob("*.py")}
    assert files - {"commands.__init__"} == modules
