"""The controller's nominal error and the plant's spread: two names, one flag (issue 22)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from controller.cli import build_parser as controller_parser
from controller.cli import configure
from controller.config import ControllerConfig, with_nominal_error
from uwarm_hil.cli import build_parser as hil_parser

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("flag", ["--nominal-error", "--model-error"])
def test_both_spellings_set_the_controller_s_nominal_model(flag, capsys) -> None:
    args = controller_parser().parse_args([flag, "0.3"])
    assert args.nominal_error == 0.3
    assert configure(args).nominal == with_nominal_error(ControllerConfig().nominal, 0.3)
    note = capsys.readouterr().err
    assert ("--model-error is now --nominal-error" in note) == (flag == "--model-error")
    run = hil_parser("run").parse_args(["run", flag, "-0.2"])
    assert run.nominal_error == -0.2


def test_the_flag_is_declared_once() -> None:
    """No ``add_argument("--nominal-error" | "--model-error", ...)`` but cli_support's."""
    found = []
    for folder in ("controller", "plant_emulator", "uwarm_common", "uwarm_hil"):
        for path in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                        and node.func.attr == "add_argument"
                        and any(isinstance(a, ast.Constant)
                                and a.value in ("--nominal-error", "--model-error")
                                for a in node.args)):
                    found.append(path.relative_to(ROOT).as_posix())
    assert found == ["uwarm_common/cli_support.py"]
