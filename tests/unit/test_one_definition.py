"""One definition of each law's step, the arm terms and the fuzzy centroid (issue 22).

The node runs these plain functions and the batch kernels compile the very same ones
(``uwarm_hil.simulation.batch.compile``).  A second definition (a numpy or compiled transcription, a
copy under another name) fails here: by name, each is defined once outside tests; by shape,
no other function outside tests reads like one of them (identifiers, attribute names and
numbers blanked, token sequences compared).  Both checks failed on the tree that had the
numpy and numba copies (uwarm_hil/simulation/batch/law.py, arm.py, jit.py, spread/kernel.py).
"""

from __future__ import annotations

import ast
import difflib
import inspect
import io
import tokenize
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FunctionType

from controller.laws import registry, steps
from uwarm_common import arm_model

ROOT = Path(__file__).resolve().parents[2]
FOLDERS = ("controller", "plant_emulator", "uwarm_common", "uwarm_hil", "tools")
# token-shape ratio from which a function is a copy: the old tree's copies scored 0.77-1.00
# (the numpy arm terms 0.77, the numba centroid 0.86); the rest of today's tree stays below
SIMILAR = 0.75
MIN_TOKENS = 100  # shorter functions (sign, a clamp) say too little to compare (by name only)


def one_definitions() -> list[FunctionType]:
    law_steps = {e.step for e in registry().values()}
    law = [f for _, f in inspect.getmembers(steps, inspect.isfunction)
           if f.__module__ == steps.__name__]
    arm = [arm_model.arm_terms, arm_model.arm_accelerations, arm_model.strip_drag_integrals,
           arm_model._coulomb, arm_model.mass_matrix, arm_model.terms, arm_model._terms,
           arm_model.accelerations]
    centroid = [steps.kfuzz_exact, steps._half, steps.fuzzy_gain]
    return sorted(law_steps | set(law) | set(arm) | set(centroid), key=lambda f: f.__name__)


def sources(root: Path) -> Iterator[Path]:
    for folder in FOLDERS:
        yield from sorted((root / folder).rglob("*.py"))
    if (root / "tools" / "vcan-vm").is_file():
        yield root / "tools" / "vcan-vm"  # a Python script without the .py


def functions(path: Path) -> Iterator[tuple[str, ast.FunctionDef, str]]:
    text = path.read_text()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.FunctionDef):
            yield node.name, node, ast.get_source_segment(text, node) or ""


def shape(source: str) -> list[str]:
    """The token sequence with names and numbers blanked, docstrings and comments dropped."""
    out: list[str] = []
    body = ast.parse(inspect.cleandoc("\n" + source) if source.startswith(" ") else source)
    fn = body.body[0]
    if isinstance(fn, ast.FunctionDef) and fn.body and isinstance(fn.body[0], ast.Expr) \
            and isinstance(fn.body[0].value, ast.Constant):
        fn.body = fn.body[1:] or [ast.Pass()]
    fn.returns = None
    for a in ast.walk(fn):
        if isinstance(a, ast.arg):
            a.annotation = None
    for tok in tokenize.generate_tokens(io.StringIO(ast.unparse(fn)).readline):
        if tok.type == tokenize.NAME and tok.string not in KEYWORDS:
            out.append("N")
        elif tok.type == tokenize.NUMBER:
            out.append("0")
        elif tok.type in (tokenize.OP, tokenize.NAME):
            out.append(tok.string)
    return out


KEYWORDS = {"if", "else", "elif", "for", "in", "return", "and", "or", "not", "def", "while",
            "is", "None", "True", "False", "lambda", "with", "try", "except", "raise"}


def copies(root: Path, defs: list[FunctionType],
           similar: Callable[[list[str], list[str]], float]) -> list[str]:
    wanted = {f.__name__: f for f in defs}
    homes = {(Path(inspect.getsourcefile(f) or "").resolve(), f.__name__) for f in defs}
    shapes = {f.__name__: shape(inspect.getsource(f)) for f in defs}
    found = []
    for path in sources(root):
        for name, node, src in functions(path):
            if (path.resolve(), name) in homes:
                continue
            where = f"{path.relative_to(root)}:{node.lineno} {name}"
            if name in wanted:
                found.append(f"{where}: a second {name}")
                continue
            s = shape(src)
            if len(s) < MIN_TOKENS:
                continue
            for ref, t in shapes.items():
                if len(t) >= MIN_TOKENS and similar(s, t) >= SIMILAR:
                    found.append(f"{where}: reads like {ref}")
    return found


def ratio(a: list[str], b: list[str]) -> float:
    return difflib.SequenceMatcher(None, a, b, autojunk=False).ratio()


def test_each_law_step_the_arm_terms_and_the_centroid_are_defined_once() -> None:
    defs = one_definitions()
    assert {"pd_step", "pid_step", "arm_terms", "kfuzz_exact", "equivalent_control"} <= {
        f.__name__ for f in defs}
    found = copies(ROOT, defs, ratio)
    assert not found, "\n".join(found)


def test_the_check_finds_a_transcription(tmp_path: Path) -> None:
    """A numba-style copy of the centroid (levels as scalars, renamed) and a copy of the
    arm terms reading coefficients by column are found; the originals are not."""
    (tmp_path / "uwarm_hil").mkdir()
    src = inspect.getsource(steps.kfuzz_exact).replace("kfuzz_exact", "_kf")
    src = src.replace("strength", "st").replace("mu_s", "a")
    terms = inspect.getsource(arm_model.arm_terms).replace("arm_terms", "_t")
    for field in ("p_a", "p_b", "p_d", "p_g1", "p_g2", "c_d", "c_b", "c_a0", "c_a2", "c_g1a",
                  "c_g2", "k_drag1", "k_drag2", "l1_4", "l1", "l2", "kv1", "kv2", "kc1",
                  "kc2", "eps"):
        terms = terms.replace(f"k.{field}", f"k[{field.upper()}]")
    (tmp_path / "uwarm_hil" / "copy.py").write_text(src + "\n\n" + terms)
    found = copies(tmp_path, one_definitions(), ratio)
    assert any("_kf: reads like kfuzz_exact" in f for f in found), found
    assert any("_t: reads like arm_terms" in f for f in found), found


def test_the_kernel_cache_is_keyed_on_every_source_it_is_built_from(tmp_path: Path) -> None:
    """numba's own cache checks the entry point's file only: an edit of the centroid left a
    stale kernel.  The kernels' cache folder is named by a hash over all their sources."""
    import importlib.util

    from uwarm_hil.simulation.batch import jit
    from uwarm_hil.simulation.batch.compile import source_hash

    sources = set(jit.kernel().sources)
    assert {"steps.py", "arm_model.py", "jit.py",
            "<generated>"} <= sources, sources
    dep = tmp_path / "dep.py"
    dep.write_text("def f(x):\n    return x + 1.0\n")
    spec = importlib.util.spec_from_file_location("dep", dep)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    before = source_hash([module.f])
    dep.write_text("def f(x):\n    return x + 2.0\n")
    assert source_hash([module.f]) != before
    # a table read from the globals, built from another file (the centroid's rule table
    # from controller.fuzzy's RULES): its value counts, not only the file that reads it
    module.f.__globals__["TABLE"] = (0, 1, 2)
    module.f.__code__ = compile("def f(x):\n    return x + TABLE[1]\n", str(dep),
                                "exec").co_consts[0]
    with_table = source_hash([module.f])
    module.f.__globals__["TABLE"] = (0, 2, 2)
    assert source_hash([module.f]) != with_table
