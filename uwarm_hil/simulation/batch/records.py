"""The law's workspace, gains and arm coefficients of N scenarios as numpy record arrays.

A compiled kernel reads ``ws.tau[i]``, ``g.lam[i]`` or ``k.p_a`` from a record exactly as the
node reads them from a ``Workspace``, ``Gains`` or ``ArmParams.coefficients``: the dtypes are
derived from those classes, so a field added there is a field here.  Without numba the
kernels take the objects themselves (``as_records`` is then the identity).  The laws come
from the registry: ``law_step`` is generated from its entries, one branch per law, calling
each law's own step function.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields
from typing import Any

import numpy as np

from controller.core import Workspace
from controller.laws import LawParams, registry
from controller.laws.gains import FLAGS, GAIN_FIELDS, PAIRS, Gains
from uwarm_common.arm_model import ArmParams, _Coefficients

BATCH_LAWS = tuple(registry())  # every registered law: the kernels call their own steps


def _ws_dtype() -> np.dtype:
    cols: list[tuple[Any, ...]] = []
    for name, v in vars(Workspace()).items():
        if isinstance(v, list):  # numba has no nested bool arrays: flags as uint8
            cols.append((name, "u1" if isinstance(v[0], bool) else "f8", (len(v),)))
        else:
            cols.append((name, "?" if isinstance(v, bool) else ("i8" if isinstance(v, int)
                                                                else "f8")))
    return np.dtype(cols)


WS_DTYPE = _ws_dtype()
GAINS_DTYPE = np.dtype([(f, "f8", (2,)) if f in PAIRS else (f, "?" if f in FLAGS else "f8")
                        for f in GAIN_FIELDS])
COEF_FIELDS = tuple(f.name for f in fields(_Coefficients))
COEF_DTYPE = np.dtype([(f, "f8") for f in COEF_FIELDS])


def law_index(params: Sequence[LawParams]) -> np.ndarray:
    names = list(registry())
    unknown = sorted({p.law for p in params} - set(names))
    if unknown:
        raise ValueError(f"the batch simulator has no law {unknown[0]!r}")
    return np.array([names.index(p.law) for p in params], dtype=np.int64)


def workspaces(n: int, compiled: bool) -> Any:
    return np.zeros(n, WS_DTYPE) if compiled else [Workspace() for _ in range(n)]


def gains(params: Sequence[LawParams], compiled: bool) -> Any:
    forms = [registry()[p.law].form for p in params]
    objs = [Gains(p, f.switch, f.gain) for p, f in zip(params, forms, strict=True)]
    if not compiled:
        return objs
    return np.array([tuple(getattr(g, f) for f in GAIN_FIELDS) for g in objs], GAINS_DTYPE)


def coefficients(arms: Sequence[ArmParams], compiled: bool) -> Any:
    objs = [a.coefficients for a in arms]
    if not compiled:
        return objs
    return np.array([tuple(getattr(k, f) for f in COEF_FIELDS) for k in objs], COEF_DTYPE)


def ws_column(ws: Any, name: str) -> np.ndarray:
    """One workspace field over the scenarios (records or objects)."""
    if isinstance(ws, np.ndarray):
        return ws[name]
    return np.array([getattr(w, name) for w in ws])


def law_dispatch_source() -> tuple[str, dict[str, Any]]:
    """``law_step(law, g, k, ws, q1, q2, qd1, qd2, ref, dt)``: the registry's laws by index,
    each branch the law's own step function (its form is in its gains); the source text and
    its globals."""
    ns: dict[str, Any] = {}
    lines = ["def law_step(law, g, k, ws, q1, q2, qd1, qd2, ref, dt):"]
    for j, entry in enumerate(registry().values()):
        name = entry.step.__name__
        if ns.setdefault(name, entry.step) is not entry.step:
            raise ValueError(f"two law steps named {name!r}")
        lines += [f"    {'if' if j == 0 else 'elif'} law == {j}:  # {entry.name}",
                  f"        {name}(g, k, ws, q1, q2, qd1, qd2, ref, dt)"]
    return "\n".join(lines) + "\n", ns


def law_dispatch() -> tuple[Any, str]:
    text, ns = law_dispatch_source()
    exec(compile(text, "<law_step: generated from the registry>", "exec"), ns)
    return ns["law_step"], text
