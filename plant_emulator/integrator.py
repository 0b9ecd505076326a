"""Fixed-step classical Runge-Kutta 4 over ``f(t, x, u, params, out)``.

All stage buffers are allocated once in the constructor; ``step`` advances x in place.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Generic, TypeVar

P = TypeVar("P")
Derivative = Callable[[float, Sequence[float], Sequence[float], P, list[float]], None]


class RK4(Generic[P]):
    def __init__(self, f: Derivative[P], size: int) -> None:
        self._f = f
        self._n = size
        self._k1 = [0.0] * size
        self._k2 = [0.0] * size
        self._k3 = [0.0] * size
        self._k4 = [0.0] * size
        self._tmp = [0.0] * size

    def step(self, t: float, x: list[float], u: Sequence[float], params: P, dt: float) -> None:
        f, k1, k2, k3, k4, tmp = self._f, self._k1, self._k2, self._k3, self._k4, self._tmp
        rn = range(self._n)
        half = 0.5 * dt
        f(t, x, u, params, k1)
        for i in rn:
            tmp[i] = x[i] + half * k1[i]
        f(t + half, tmp, u, params, k2)
        for i in rn:
            tmp[i] = x[i] + half * k2[i]
        f(t + half, tmp, u, params, k3)
        for i in rn:
            tmp[i] = x[i] + dt * k3[i]
        f(t + dt, tmp, u, params, k4)
        sixth = dt / 6.0
        for i in rn:
            x[i] += sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])

    def advance(self, t: float, x: list[float], u: Sequence[float], params: P, duration: float,
                substeps: int) -> float:
        """Hold u (zero-order hold) for ``duration`` split into ``substeps`` RK4 steps."""
        dt = duration / substeps
        for i in range(substeps):
            self.step(t + i * dt, x, u, params, dt)
        return t + duration
