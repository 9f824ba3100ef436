"""Time integration, time-step control and the callback schedule (method.md §6).

TVD (SSP) Runge–Kutta 2 on the flat state buffer ``U``:

    U* = U^n + Δt R(U^n),   U** = U* + Δt R(U*),   U^{n+1} = ½(U^n + U**),

with the boundary conditions imposed after each stage, and forward Euler for tests. The
step is ``Δt = cfl · h / max_a(c_p / λ_min,a)`` (``λ_min`` the smallest principal stretch of
``F``). Nothing here knows a material or a boundary kind: a system offers

``U``, ``_U0``, ``_dU``
    the state buffer and two scratch buffers of its size;
``rhs(U, t, dU, x_hat=None) -> power``
    ``dU/dt`` into ``dU``; the external power (W);
``impose(U, t) -> work``
    the constraints after a stage; their work (J);
``midpoint_positions(U0, U, dt)``
    positions at the step's midpoint for the stage-2 right-hand side, or None.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from numba import njit, prange

from solver.tensor import det3, min_stretch


@dataclass
class Callback:
    """A function of the simulation called on a schedule during `run`.

    ``times``: simulated times to land on exactly (the step is shortened to reach them);
    ``every_steps``: every N steps; ``wall_interval``: at most once per this many wall-clock
    seconds (for live views). A callback returning ``False`` stops the run.
    """

    fn: Callable
    times: Sequence[float] | None = None
    every_steps: int | None = None
    wall_interval: float | None = None

    def __post_init__(self):
        self._next = 0
        self._last_wall = -math.inf
        if self.times is not None:
            self.times = np.sort(np.asarray(self.times, float))


@njit(parallel=True, nogil=True, cache=True)
def scan(F, J, carry_J, dim):
    """Per-step scan: ``(min J, its particle, min stretch)``; J is det F unless carried.

    In plane strain the stretches are those of the in-plane 2x2 block of ``C = FᵀF`` and
    ``F33 = 1`` (closed form, no trigonometry).
    """
    n = F.shape[0]
    jv = np.empty(n)
    sv = np.empty(n)
    for a in prange(n):
        Fa = F[a]
        jv[a] = J[a] if carry_J else det3(Fa)
        if dim == 2:
            c00 = Fa[0, 0] ** 2 + Fa[1, 0] ** 2
            c11 = Fa[0, 1] ** 2 + Fa[1, 1] ** 2
            c01 = Fa[0, 0] * Fa[0, 1] + Fa[1, 0] * Fa[1, 1]
            m = 0.5 * (c00 + c11)
            r = np.sqrt(0.25 * (c00 - c11) ** 2 + c01 * c01)
            sv[a] = min(np.sqrt(max(m - r, 0.0)), 1.0)
        else:
            sv[a] = min_stretch(Fa)
    k = np.argmin(jv)
    return jv[k], k, sv.min()


@njit(nogil=True, cache=True)
def _axpy(U, dU, dt):
    """``U += dt dU`` in place (no temporary)."""
    for i in range(U.shape[0]):
        U[i] += dt * dU[i]


@njit(nogil=True, cache=True)
def _rk2_final(U, U0, dU, dt):
    """``U = ½ (U0 + U + dt dU)``: the second stage and the TVD-RK2 average in one sweep."""
    for i in range(U.shape[0]):
        U[i] = 0.5 * (U0[i] + U[i] + dt * dU[i])


def rk2_step(sys, dt) -> float:
    """One TVD-RK2 step of size ``dt`` in place; returns the work done on the system (J):
    the trapezoidal external power and the constraints' work (a stage-1 correction reaches
    ``U^{n+1}`` with weight ½)."""
    U, U0, dU = sys.U, sys._U0, sys._dU
    t = sys.t
    U0[:] = U
    w1 = sys.rhs(U, t, dU)
    _axpy(U, dU, dt)  # U*
    work1 = sys.impose(U, t + dt)
    x_hat = sys.midpoint_positions(U0, U, dt)
    w2 = sys.rhs(U, t + dt, dU, x_hat)
    _rk2_final(U, U0, dU, dt)  # ½ (U^n + U* + dt dU*) = ½ (U^n + U**)
    return 0.5 * dt * (w1 + w2) + 0.5 * work1 + sys.impose(U, t + dt)


def euler_step(sys, dt) -> float:
    """One forward-Euler step (tests only: not stable for the undamped scheme)."""
    U, dU = sys.U, sys._dU
    w1 = sys.rhs(U, sys.t, dU)
    U += dt * dU
    return dt * w1 + sys.impose(U, sys.t + dt)


INTEGRATORS = {"rk2": rk2_step, "euler": euler_step}


def run(sim, t_end, callbacks: Sequence[Callback] = ()):
    """Advance ``sim`` to ``t_end`` (s), calling ``callbacks`` on their schedules.

    Steps are shortened (evenly) to land on every callback time. Stops early when a
    callback returns ``False`` or ``sim.stop_requested`` is set. Returns the final time.
    """
    import time as _time

    callbacks = list(callbacks)
    tol = 1e-9 * max(abs(t_end), 1e-30)

    def fire():
        stop = False
        now = _time.perf_counter()
        for cb in callbacks:
            due = False
            if cb.times is not None:
                while cb._next < len(cb.times) and cb.times[cb._next] <= sim.t + tol:
                    cb._next += 1
                    due = True
            if cb.every_steps and sim.step_count % cb.every_steps == 0:
                due = True
            if cb.wall_interval is not None and now - cb._last_wall >= cb.wall_interval:
                due = True
            if due:
                cb._last_wall = now
                if cb.fn(sim) is False:
                    stop = True
        return stop

    if fire():
        return sim.t
    while sim.t < t_end - tol and not sim.stop_requested:
        target = t_end
        for cb in callbacks:
            if cb.times is not None and cb._next < len(cb.times):
                target = min(target, cb.times[cb._next])
        step_towards(sim, target, tol)
        if fire():
            break
    return sim.t


def step_towards(sim, target, tol=None):
    """One step of ``sim`` towards the time ``target``, shortened to land on it exactly.

    When fewer than five CFL steps remain they are evened out, so the last one is not a
    sliver. Returns the step taken (s). The single place that decides output landing,
    shared by `run` and the workbench controller.
    """
    if tol is None:
        tol = 1e-9 * max(abs(target), 1e-30)
    dt = sim.stable_dt()
    remaining = target - sim.t
    if dt >= remaining - tol:
        dt = remaining
    else:
        nsteps = math.ceil(remaining / dt - 1e-9)
        if nsteps <= 4:
            dt = remaining / nsteps
    sim.step(dt)
    if abs(sim.t - target) < tol:
        sim.t = target
    return dt
