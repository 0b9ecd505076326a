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
        if self._n == 4:
            self._step4(t, x, u, params, dt)
            return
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

    def _step4(self, t: float, x: list[float], u: Sequence[float], params: P,
               dt: float) -> None:
        """The same step unrolled for the arm's four states (the plant's hot path)."""
        f, k1, k2, k3, k4, tmp = self._f, self._k1, self._k2, self._k3, self._k4, self._tmp
        half = 0.5 * dt
        x0, x1, x2, x3 = x
        f(t, x, u, params, k1)
        tmp[0], tmp[1] = x0 + half * k1[0], x1 + half * k1[1]
        tmp[2], tmp[3] = x2 + half * k1[2], x3 + half * k1[3]
        f(t + half, tmp, u, params, k2)
        tmp[0], tmp[1] = x0 + half * k2[0], x1 + half * k2[1]
        tmp[2], tmp[3] = x2 + half * k2[2], x3 + half * k2[3]
        f(t + half, tmp, u, params, k3)
        tmp[0], tmp[1] = x0 + dt * k3[0], x1 + dt * k3[1]
        tmp[2], tmp[3] = x2 + dt * k3[2], x3 + dt * k3[3]
        f(t + dt, tmp, u, params, k4)
        sixth = dt / 6.0
        x[0] = x0 + sixth * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
        x[1] = x1 + sixth * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        x[2] = x2 + sixth * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
        x[3] = x3 + sixth * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])

    def advance(self, t: float, x: list[float], u: Sequence[float], params: P, duration: float,
                substeps: int) -> float:
        """Hold u (zero-order hold) for ``duration`` split into ``substeps`` RK4 steps."""
        dt = duration / substeps
        for i in range(substeps):
            self.step(t + i * dt, x, u, params, dt)
        return t + duration
