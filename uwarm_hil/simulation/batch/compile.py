"""Plain Python functions compiled with numba, with everything they call, keyed on source.

The laws, the arm terms and the fuzzy centroid are written once, as plain functions that the
node runs in CPython; the batch kernels call the same functions.  ``Kernel`` compiles an
entry point and every plain function it reaches through its globals: each gets a copy whose
globals name the compiled copies, so the originals stay plain Python for the node.  numba
compiles without fast-math, and cos/sin/tanh/exp/log resolve to the same C library as
CPython's ``math``, so a compiled scenario is the scalar code's to the bit (the agreement
tests check it).

The on-disk cache of an entry point lives in a folder named by a hash of every source file
it is built from (and of generated code), so an edit anywhere in them builds afresh; numba's
own cache checks only the entry point's file, and went stale when the centroid's file
changed.  The constants the functions read from their globals count too (numba freezes
them): the centroid's rule table is built from ``controller/fuzzy.py``'s Table 2.  Without
numba, ``Kernel`` hands back the plain functions (same code, slowly).
"""

from __future__ import annotations

import hashlib
import inspect
import os
import types
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

numba: Any
try:
    import numba
except ImportError:  # the kernels run as plain Python
    numba = None

AVAILABLE = numba is not None


def _jit(fn: Any) -> Any:
    """A standalone function (no plain-Python callees) compiled and cached beside its file."""
    if numba is None:
        return fn
    try:
        return numba.njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # "no locator available": no writable cache folder (a read-only
        return numba.njit(nogil=True)(fn)  # install, no $HOME); compiled each run instead


def _names(code: types.CodeType) -> set[str]:
    names = set(code.co_names)
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            names |= _names(c)
    return names


def reachable(roots: Iterable[types.FunctionType]) -> tuple[list[types.FunctionType],
                                                             list[Any]]:
    """The plain functions reachable from ``roots`` through their globals, and the
    already-compiled ones met on the way (they count in the hash, not in the copies)."""
    seen: dict[types.FunctionType, None] = {}
    compiled: dict[int, Any] = {}
    todo = list(roots)
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen[f] = None
        for name in _names(f.__code__):
            v = f.__globals__.get(name)
            if isinstance(v, types.FunctionType):
                todo.append(v)
            elif isinstance(getattr(v, "py_func", None), types.FunctionType):
                compiled[id(v)] = v
    return list(seen), list(compiled.values())


_CONSTANT = (bool, int, float, str, bytes, tuple)


def source_hash(functions: Iterable[types.FunctionType], texts: Iterable[str] = ()) -> str:
    """sha256 over the files the functions come from (generated code: its text) and the
    constants they read from their globals: numba freezes those into the kernel, and one can
    be built from another file's data (the centroid's rule table from ``controller.fuzzy``'s
    Table 2), so an edit there must build afresh too."""
    h = hashlib.sha256()
    files = {Path(__file__).resolve()}
    constants: set[str] = set()
    for f in functions:
        src = inspect.getsourcefile(f)
        if src:
            files.add(Path(src).resolve())
        for name in _names(f.__code__):
            value = f.__globals__.get(name)
            if isinstance(value, _CONSTANT):
                constants.add(f"{f.__module__}.{name}={value!r}")
    for path in sorted(files):
        h.update(str(path.name).encode() + b"\0" + path.read_bytes())
    for text in [*sorted(constants), *texts]:
        h.update(text.encode())
    return h.hexdigest()


def _cache_base() -> Path | None:
    """Where the kernels' caches go: $NUMBA_CACHE_DIR, else beside this file, else the
    user's cache folder; None when none is writable (then compiled each run)."""
    env = os.environ.get("NUMBA_CACHE_DIR")
    candidates = ([Path(env)] if env else []) + [Path(__file__).parent / "__pycache__",
                                                Path.home() / ".cache" / "uwarm-hil"]
    for base in candidates:
        try:
            base.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(base, os.W_OK):
            return base / "kernels"
    return None


class Kernel:
    """Entry points compiled with everything they reach (attributes by name)."""

    def __init__(self, entries: dict[str, types.FunctionType], texts: Iterable[str] = ()
                 ) -> None:
        functions, compiled = reachable(entries.values())
        self.sources = sorted({Path(inspect.getsourcefile(f) or "<generated>").name
                               for f in functions + [c.py_func for c in compiled]})
        self.digest = source_hash(functions + [c.py_func for c in compiled], texts)
        self.compiled = numba is not None
        if numba is None:
            self._fns: dict[str, Callable[..., Any]] = dict(entries)
            return
        copies = {f: _rebound(f) for f in functions}
        cache = _cache_base()
        jitted = {f: _njit(copy, cache / self.digest[:20] if cache and f in entries.values()
                           else None) for f, copy in copies.items()}
        for copy in copies.values():
            g = copy.__globals__
            for name, v in list(g.items()):
                if isinstance(v, types.FunctionType) and v in jitted:
                    g[name] = jitted[v]
        self._fns = {name: jitted[f] for name, f in entries.items()}

    def __getattr__(self, name: str) -> Callable[..., Any]:
        try:
            return self.__dict__["_fns"][name]
        except KeyError:
            raise AttributeError(name) from None


def _rebound(f: types.FunctionType) -> types.FunctionType:
    """A copy of ``f`` over a copy of its module's globals (rebound to compiled copies)."""
    copy = types.FunctionType(f.__code__, dict(f.__globals__), f.__name__, f.__defaults__,
                              f.__closure__)
    copy.__qualname__ = f.__qualname__
    return copy


def _njit(fn: types.FunctionType, cache_dir: Path | None) -> Any:
    if cache_dir is None:
        return numba.njit(nogil=True)(fn)
    old = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(cache_dir)  # read when the dispatcher makes its cache
    try:
        return numba.njit(cache=True, nogil=True)(fn)
    except (RuntimeError, OSError):
        return numba.njit(nogil=True)(fn)
    finally:
        numba.config.CACHE_DIR = old
