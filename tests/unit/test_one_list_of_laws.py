"""One list of laws: the registry (issue 22).  The batch simulator derives its laws from
the registry (it calls each entry's own step), so a second list of law names cannot drift
from it."""

from __future__ import annotations

import ast
from pathlib import Path

from controller.laws import registry
from uwarm_common.law_ids import LAW_WIRE_IDS
from uwarm_hil.simulation.batch.records import BATCH_LAWS

ROOT = Path(__file__).resolve().parents[2]


def test_the_batch_computes_every_registered_law() -> None:
    assert BATCH_LAWS == tuple(registry()) == tuple(LAW_WIRE_IDS)


def test_no_second_list_of_law_names_outside_the_registry() -> None:
    """A literal tuple, list or set naming two laws or more, in the role packages and the
    batch simulator (law_ids holds the wire IDs, the registry the laws: both checked)."""
    names = set(LAW_WIRE_IDS)
    allowed = {ROOT / "uwarm_common" / "law_ids.py"}
    found, read = [], 0
    for folder in ("controller", "plant_emulator", "uwarm_common", "uwarm_hil/simulation/batch"):
        paths = sorted((ROOT / folder).rglob("*.py"))
        assert paths, folder  # a folder that moved must not leave the check reading nothing
        read += len(paths)
        for path in paths:
            if path in allowed:
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
                    hits = {e.value for e in node.elts
                            if isinstance(e, ast.Constant) and e.value in names}
                    if len(hits) >= 2:
                        found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert read > 60 and not found, found
