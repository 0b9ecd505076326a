"""The scalar simulation's random streams (``random.Random``), drawn in blocks with numpy.

``random.Random(seed)`` and numpy's legacy ``RandomState`` are the same Mersenne Twister with
the same 53-bit ``random()``; copying the state makes numpy draw the identical sequence.
``gauss`` is CPython's Box-Muller pair (cos part first, sin part cached for the next call),
evaluated with ``math`` (or compiled, ``uwarm_hil.simulation.batch.jit``) so every value is
bit-equal to the scalar plant's.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable

import numpy as np

from uwarm_hil.simulation.batch import jit

TWOPI = 2.0 * math.pi


def exact_map(fn: Callable[[float], float], x: np.ndarray) -> np.ndarray:
    """``fn`` from ``math`` applied element-wise: the scalar code's value, bit for bit."""
    return np.fromiter(map(fn, x.tolist()), dtype=float, count=x.size)


class UniformStream:
    """``random.Random(seed).random()`` values, as many at a time as asked."""

    def __init__(self, seed: int) -> None:
        state = random.Random(seed).getstate()[1]
        self._rs = np.random.RandomState()
        self._rs.set_state(("MT19937", np.array(state[:624], dtype=np.uint32), state[624], 0,
                            0.0))

    def take(self, n: int) -> np.ndarray:
        return self._rs.random_sample(n)


class GaussStream:
    """``random.Random(seed).gauss(0.0, 1.0)`` values (even counts, pairs kept together)."""

    def __init__(self, seed: int) -> None:
        self._u = UniformStream(seed)

    def take(self, n: int) -> np.ndarray:
        if n % 2:
            raise ValueError("GaussStream draws whole Box-Muller pairs: n must be even")
        u = self._u.take(n)
        if jit.AVAILABLE:
            return jit.box_muller(u)  # the same libm calls, compiled
        return box_muller(u)


def box_muller(u: np.ndarray) -> np.ndarray:
    """CPython's ``gauss`` pairs from its uniforms (angle, radius), through ``math``."""
    x2pi = u[0::2] * TWOPI
    g2rad = np.sqrt(-2.0 * exact_map(math.log, 1.0 - u[1::2]))
    out = np.empty(u.size)
    out[0::2] = exact_map(math.cos, x2pi) * g2rad
    out[1::2] = exact_map(math.sin, x2pi) * g2rad
    return out
