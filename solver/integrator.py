"""Time integration, time-step control and the callback schedule (method.md §6).

TVD (SSP) Runge–Kutta 2 on the flat state buffer ``U``:

    U* = U^n + Δt R(U^n),   U** = U* + Δt R(U*),   U^{n+1} = ½(U^n + U**),

with the boundary conditions imposed after each stage, forward Euler for tests, and the
Störmer–Verlet (drift–kick–drift) step of the p–F form with one gradient and one momentum
pass per step (`verlet_step`). The
step is ``Δt = cfl · h / max_a(c_p / λ_min,a)`` (``λ_min`` the smallest principal stretch of
``F``). Nothing here knows a material or a boundary kind: a system offers

``U``, ``_U0``, ``_dU``
    the state buffer and two scratch buffers of its size;
``rhs(U, t, dU, x_hat=None) -> power``
    ``dU/dt`` into ``dU``; the external power (W);
``impose(U, t, strong=True) -> work``
    the constraints after a stage; their work (J); with ``strong=False`` all but the
    strong entries below, which the stage sweep has written already;
``strong_entries(t) -> (idx, val)``
    the entries of ``U`` that constraints set to fixed values after a stage at time ``t``
    (flat indices (E,) int64, values (E,)); their work is accounted by the system, not
    here. The stage sweeps write them (one compiled call per stage instead of a sweep and
    a hook: each call from Python costs microseconds, and a small scene's step is a few
    hundred microseconds);
``midpoint_positions(U0, U, dt)``
    positions at the step's midpoint for the stage-2 right-hand side, or None;
``gradient_rates(U, t, dU)``, ``momentum_rates(U, t, dU)``
    the two halves of ``rhs`` for the Störmer–Verlet step (`verlet_step`, one of each per
    step), with ``_verlet_layout`` (offsets of ``x``, ``p``, ``F``, ``n``, ``1/ρ0``).

``rhs`` reads ``U`` and never writes it (the first sweep saves ``U^n`` after it).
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
    ``coalesce``: an ``every_steps`` callback that may run once after several steps instead
    of after each (a safe point such as the signal check): where the system steps several
    steps per compiled call (`run`), it is called after each call (at most `CHUNK_STEPS`
    steps) when a multiple of ``every_steps`` was passed.
    """

    fn: Callable
    times: Sequence[float] | None = None
    every_steps: int | None = None
    wall_interval: float | None = None
    coalesce: bool = False

    def __post_init__(self):
        self._next = 0
        self._last_wall = -math.inf
        if self.times is not None:
            self.times = np.sort(np.asarray(self.times, float))


@njit(inline="always")
def _eig2_parts(f00, f01, f10, f11):
    """``(m, r)`` of the in-plane block of ``C = FᵀF``: ``m = ½ tr C``,
    ``r = ¼ (C00 − C11)² + C01²``, its eigenvalues ``m ± sqrt(r)`` (`_eig2_min`, `_scan2`)."""
    c00 = f00 ** 2 + f10 ** 2
    c11 = f01 ** 2 + f11 ** 2
    c01 = f00 * f01 + f10 * f11
    return 0.5 * (c00 + c11), 0.25 * (c00 - c11) ** 2 + c01 * c01


@njit(inline="always")
def _eig2_min(Fa):
    """Smaller eigenvalue of the in-plane 2x2 block of ``C = FᵀF`` (plane strain,
    ``F33 = 1``; closed form, no trigonometry)."""
    m, r = _eig2_parts(Fa[0, 0], Fa[0, 1], Fa[1, 0], Fa[1, 1])
    return m - np.sqrt(r)


@njit(inline="always")
def _stretch_of(y):
    """The principal stretch (<= 1) of the eigenvalue ``y`` of ``C`` (negative round-off: 0)."""
    return min(np.sqrt(max(y, 0.0)), 1.0)


@njit(inline="always")
def _stretch2(Fa):
    """Smallest principal stretch (<= 1) of the in-plane block (`_eig2_min`)."""
    return _stretch_of(_eig2_min(Fa))


@njit(parallel=True, nogil=True, cache=True)
def scan_parallel(F, J, carry_J, dim):
    """`scan` over threads (large scenes): ``(min J, its particle, min stretch)``.

    ``F`` (N,3,3), ``J`` (N,) or a one-entry dummy unless ``carry_J``; ``dim`` 2 or 3.
    """
    n = F.shape[0]
    jv = np.empty(n)
    sv = np.empty(n)
    for a in prange(n):
        Fa = F[a]
        jv[a] = J[a] if carry_J else det3(Fa)
        sv[a] = _stretch2(Fa) if dim == 2 else min_stretch(Fa)
    k = np.argmin(jv)
    return jv[k], k, sv.min()


@njit(inline="always")
def _jmin_det3(F):
    """``(min_a det F_a, the first minimising particle)``, a NaN winning as in ``np.argmin``
    (`det3` of each (3,3) ``F_a``; ``F`` (N,3,3))."""
    jmin = np.inf
    k = 0
    for a in range(F.shape[0]):
        j = det3(F[a])
        if j < jmin or (j != j and jmin == jmin):
            jmin = j
            k = a
    return jmin, k


#: the plane-strain scan's margin on the skipped square roots (`_scan2`): far above the
#: rounding of ``d²`` and of the square root (a few 1e-16), far below any stretch change
_SKIP_MARGIN = 1.0 - 1e-12
#: the bits of 1.0 and the mask of a float64's bits without its sign (`_scan2`)
_ONE_BITS = np.float64(1.0).view(np.uint64)
_MAGNITUDE = np.uint64(0x7FFFFFFFFFFFFFFF)


@njit(inline="always")
def _scan2(F, J, carry_J):
    """The plane-strain half of `scan`: ``(min J, its particle, min λ_min)`` of ``F``
    (N,3,3) in one sweep, bit for bit the 3-D sweep's ``J`` and `_stretch2`'s stretch.

    ``J_a = F00 F11 − F01 F10`` (2 products instead of `det3`'s 9): for a plane ``F_a``
    (``F_a2 = F_2a = 0`` off the diagonal, ``F22 = 1``, exactly) with a finite, non-zero
    ``J_a`` it is `det3`'s value exactly (det3 adds products with the exact zeros, of
    either sign, which leave a non-zero finite sum as it is). Where any ``F_a`` is not plane, a ``J_a`` is not
    finite or the minimum is not positive (zero: det3's signed zero may differ; a failure
    anyway), the ``J`` part is done again with `det3` (`_jmin_det3`), so the result is the
    3-D sweep's for every input.

    The stretch: ``y_a = m_a − sqrt(r_a)`` (`_eig2_min`, ``m = ½ tr C``,
    ``r = ¼ (C00 − C11)² + C01²``); its square root is skipped where ``y_a`` cannot be below
    the smallest ``y`` so far: ``d = m_a − y_min > 0`` and ``d² · (1 − 1e-12) > r_a``
    (``d`` within 1e-150..1e150: no overflow or subnormal rounding of ``d²``) give
    ``sqrt(r_a) · (1 + 2^-53) < m_a − y_min``, hence the rounded ``y_a >= y_min``: the
    minimum is the one of every ``y_a`` bit for bit, and such a ``y_a`` is finite (counted
    as seen). Measured on the plate (1300 particles, one core, 2026-12-24, load ~7):
    the whole `scan` 5.38 µs against 6.13 µs with the two sweeps of `det3` and `_eig2_min`
    (medians of 7 alternating rounds in one process, ratio 0.79–0.89 round by round).
    """
    jmin = np.inf
    k = 0
    ymin = np.inf
    seen = 0
    # F plane: the out-of-plane entries' bits (sign aside: a signed zero is a zero there)
    # and F22's bits xor those of 1.0 OR to 0; integer ORs, 1.1 µs cheaper a sweep on the
    # plate than five float comparisons
    off = np.uint64(0)
    Fb = F.view(np.uint64)
    odd = False  # a non-finite J_a
    for a in range(F.shape[0]):
        f00 = F[a, 0, 0]
        f01 = F[a, 0, 1]
        f10 = F[a, 1, 0]
        f11 = F[a, 1, 1]
        if carry_J:
            j = J[a]
        else:
            j = f00 * f11 - f01 * f10
            odd |= (j - j) != 0.0
            off |= (((Fb[a, 0, 2] | Fb[a, 1, 2] | Fb[a, 2, 0] | Fb[a, 2, 1]) & _MAGNITUDE)
                    | (Fb[a, 2, 2] ^ _ONE_BITS))
        if j < jmin or (j != j and jmin == jmin):
            jmin = j
            k = a
        # `_eig2_min`'s parts of the same values (the same roundings)
        m, r = _eig2_parts(f00, f01, f10, f11)
        d = m - ymin
        if 1e-150 < d < 1e150 and d * d * _SKIP_MARGIN > r:
            seen += 1
            continue
        y = m - np.sqrt(r)
        if y < ymin:
            ymin = y
        seen += y == y
    if not carry_J and (odd or off != 0 or not jmin > 0.0):
        jmin, k = _jmin_det3(F)
    smin = _stretch_of(ymin) if seen else np.inf
    return jmin, k, smin


@njit(nogil=True, cache=True)
def scan(U, F, J, carry_J, dim):
    """Per-step scan of a small scene: ``(all U finite, min J, its particle, min stretch)``.

    ``J_a`` is ``det F_a`` unless carried; ``λ_min,a`` the smallest principal stretch of
    ``F_a`` (at most 1; in plane strain of the in-plane block, `_stretch2`). ``U`` the flat
    state (size,), ``F`` (N,3,3), ``J`` (N,) or a one-entry dummy. One serial sweep without
    temporaries: the parallel `scan_parallel` costs about 9 µs per call on the 2-D plate
    (1300 particles, one thread: the parallel region's start and two allocations), and the
    finiteness test here replaces ``np.all(np.isfinite(U))`` (4 µs and a temporary). In
    2-D the ``J`` and stretch sweeps are one (`_scan2`: 0.75 µs less a step on the plate).

    The results are `scan_parallel`'s bit for bit: a minimum does not depend on the order;
    the first minimising particle, as ``np.argmin``, and a NaN ``J`` wins there as in
    ``np.argmin``; a NaN stretch is passed over, as the parallel ``min`` reduction does
    (``+inf`` when every one is NaN). In 2-D the stretch's ``f(y) = min(sqrt(max(y, 0)), 1)``
    of ``y = m − r`` is monotone (a correctly rounded square root is), so the minimum of
    ``f(y_a)`` is ``f(min y_a)``: one square root per particle instead of two.
    """
    bad = False
    for i in range(U.shape[0]):
        bad |= (U[i] - U[i]) != 0.0  # NaN for NaN and ±inf (no fast-math here)
    if dim == 2:
        jmin, k, smin = _scan2(F, J, carry_J)
        return not bad, jmin, k, smin
    if carry_J:
        jmin = np.inf
        k = 0
        for a in range(F.shape[0]):
            j = J[a]
            if j < jmin or (j != j and jmin == jmin):
                jmin = j
                k = a
    else:
        jmin, k = _jmin_det3(F)
    smin = np.inf
    for a in range(F.shape[0]):
        s = min_stretch(F[a])
        if s < smin:
            smin = s
    return not bad, jmin, k, smin


@njit(nogil=True, cache=True)
def _axpy(U, dU, dt, U0, idx, val):
    """The first stage: ``U0 = U``, ``U += dt dU`` in place (no temporary), then the strong
    entries ``U[idx] = val`` (flat indices (E,), values (E,))."""
    for i in range(U.shape[0]):
        U0[i] = U[i]
        U[i] += dt * dU[i]
    for e in range(idx.shape[0]):
        U[idx[e]] = val[e]


@njit(nogil=True, cache=True)
def _rk2_final(U, U0, dU, dt, idx, val):
    """``U = ½ (U0 + U + dt dU)``: the second stage and the TVD-RK2 average in one sweep,
    then the strong entries ``U[idx] = val``."""
    for i in range(U.shape[0]):
        U[i] = 0.5 * (U0[i] + U[i] + dt * dU[i])
    for e in range(idx.shape[0]):
        U[idx[e]] = val[e]


def rk2_step(sys, dt) -> float:
    """One TVD-RK2 step of size ``dt`` in place; returns the work done on the system (J):
    the trapezoidal external power and the constraints' work (a stage-1 correction reaches
    ``U^{n+1}`` with weight ½). Both stages impose at ``t + dt``: the strong entries are
    taken once and written by the stage sweeps."""
    U, U0, dU = sys.U, sys._U0, sys._dU
    t = sys.t
    w1 = sys.rhs(U, t, dU)
    idx, val = sys.strong_entries(t + dt)
    _axpy(U, dU, dt, U0, idx, val)  # U0 = U^n; U* with its strong entries
    work1 = sys.impose(U, t + dt, False)
    x_hat = sys.midpoint_positions(U0, U, dt)
    w2 = sys.rhs(U, t + dt, dU, x_hat)
    _rk2_final(U, U0, dU, dt, idx, val)  # ½ (U^n + U* + dt dU*) = ½ (U^n + U**)
    return 0.5 * dt * (w1 + w2) + 0.5 * work1 + sys.impose(U, t + dt, False)


def euler_step(sys, dt) -> float:
    """One forward-Euler step (tests only: not stable for the undamped scheme)."""
    U, dU = sys.U, sys._dU
    w1 = sys.rhs(U, sys.t, dU)
    U += dt * dU
    return dt * w1 + sys.impose(U, sys.t + dt)


@njit(nogil=True, cache=True)
def _drift(U, dU, h, ox, op, oF, n, rinv):
    """Half a Verlet drift in place: ``x += h p/ρ0`` and ``F += h dF`` (``dF`` the rate
    `gradient_rates` left in ``dU``); ``ox``, ``op``, ``oF`` the fields' offsets in the
    flat buffers, ``n`` particles, ``rinv = 1/ρ0``."""
    # through slices: indexing ``U[ox + i]`` kept LLVM from vectorising (the signed offset
    # is wrapped per access and the aliasing of ``U`` with itself is unknown), 6.4 µs a
    # call on the 2-D plate against 1.6 µs this way, the same operations bit for bit
    x = U[ox:ox + 3 * n]
    p = U[op:op + 3 * n]
    F = U[oF:oF + 9 * n]
    dF = dU[oF:oF + 9 * n]
    for i in range(3 * n):
        x[i] += h * (p[i] * rinv)
    for i in range(9 * n):
        F[i] += h * dF[i]


@njit(nogil=True, cache=True)
def _kick(U, dU, dt, op, n, idx, val):
    """The Verlet kick ``p += dt dp`` in place, then the strong entries ``U[idx] = val``."""
    p = U[op:op + 3 * n]  # slices, as in `_drift`
    dp = dU[op:op + 3 * n]
    for i in range(3 * n):
        p[i] += dt * dp[i]
    for e in range(idx.shape[0]):
        U[idx[e]] = val[e]


@njit(nogil=True, cache=True)
def _end_power(v, fext, has_fext, R, ridx, rcomp):
    """The power (W) of the loads ``fext`` (N,3) and of the strong entries' reactions ``R``
    (E,) at the velocities ``v`` (N+G,3): ``Σ fext·v − Σ_e v[ridx_e, rcomp_e] R_e``."""
    power = 0.0
    if has_fext:
        for a in range(fext.shape[0]):
            for c in range(3):
                power += fext[a, c] * v[a, c]
    for e in range(ridx.shape[0]):
        power -= v[ridx[e], rcomp[e]] * R[e]
    return power


def verlet_step(sys, dt) -> float:
    """One Störmer–Verlet step of size ``dt`` in the p–F form (drift–kick–drift, the
    deformation ``F`` and the positions ``x`` as the "positions"); returns the work done on
    the system (J). With ``G(v) = ∇₀v`` (`gradient_rates`) and the momentum rate ``f``
    (`momentum_rates`: stress of ``F``, upwind of ``v``):

        F^{n+½} = F^n + ½Δt G(v^n),               x^{n+½} = x^n + ½Δt v^n,
        p^{n+1} = p^n + Δt f(F^{n+½}, v^n; t^{n+½})  (strong entries at t^{n+1}),
        F^{n+1} = F^{n+½} + ½Δt G(v^{n+1}),       x^{n+1} = x^{n+½} + ½Δt v^{n+1}.

    One stress/momentum pass and one gradient pass per step: ``G(v^{n+1})`` is the next
    step's ``G(v^n)`` (first same as last), kept in ``sys._dU``'s ``F`` rows and
    ``sys.disc.G_ext`` and marked with ``sys._fsal = (step_count + 1, t + dt, dt)``; any other
    change to the state between steps must clear ``sys._fsal`` (the step then forms it
    again). Second order in time for the conservative part; the upwind term reads ``v^n``
    (what keeps one momentum pass and an exact energy identity), first order in that term
    (tests/test_verlet.py). The energy argument (a quadratic shadow energy that decays
    exactly for the linear scheme, and bounds the motion below a Δt bound) is in
    docs/method-decisions.md, "Störmer–Verlet", and ``solver.session.EnergyCertificate``.

    The work: the loads' and strong reactions' power with the trapezoidal average of the
    velocities ``½(v^n + v^{n+1})`` at the mid-step forces (the discrete energy identity's
    weights); the Dirichlet faces' traction power at ``t^{n+½}`` (midpoint rule); the
    constraints' own work as in `rk2_step`.
    """
    U, dU = sys.U, sys._dU
    t = sys.t
    fsal = getattr(sys, "_fsal", None)
    # the clock may have been snapped onto an output time after the last step (`step_towards`)
    if fsal is None or fsal[0] != sys.step_count or abs(fsal[1] - t) > 1e-9 * max(abs(t), dt):
        sys.gradient_rates(U, t, dU)
    ox, op, oF, n, rinv = sys._verlet_layout
    h = 0.5 * dt
    _drift(U, dU, h, ox, op, oF, n, rinv)
    tm = t + h
    pv, pt, fext, R = sys.momentum_rates(U, tm, dU)
    idx, val = sys.strong_entries(t + dt)
    _kick(U, dU, dt, op, n, idx, val)
    work = sys.impose(U, t + dt, False)
    sys.gradient_rates(U, t + dt, dU)  # v_ext now holds v^{n+1}
    ridx, rcomp = sys._reaction_idx
    pv1 = _end_power(sys._v_ext, fext, sys._has_fext, R, ridx, rcomp)
    _drift(U, dU, h, ox, op, oF, n, rinv)
    sys._fsal = (sys.step_count + 1, t + dt, dt)
    return h * (pv + pv1) + dt * pt + work


INTEGRATORS = {"rk2": rk2_step, "euler": euler_step, "verlet": verlet_step}


#: at most this many steps per compiled call of `run` (``sim.steps_towards``): the latency
#: of a stop request, a coalesced callback (the signal check) or a wall-interval callback
#: (about 50 ms on the 2-D plate, whose step is ~0.2 ms)
CHUNK_STEPS = 256


def run(sim, t_end, callbacks: Sequence[Callback] = ()):
    """Advance ``sim`` to ``t_end`` (s), calling ``callbacks`` on their schedules.

    Steps are shortened (evenly) to land on every callback time. Stops early when a
    callback returns ``False`` or ``sim.stop_requested`` is set. Returns the final time.

    A system with ``steps_towards(target, tol, t_due, t_stop, max_steps)`` (returning the
    steps taken, or None where it cannot) takes the steps between two callbacks in one
    call: up to the next callback time (``t_due``), the end, the next ``every_steps``
    multiple of a callback that is not ``coalesce``, and at most `CHUNK_STEPS` steps; each
    step as `step_towards` takes it. Callbacks then see the same states at the same steps;
    a coalesced one runs after the call, a wall-interval one is checked after the call
    (so at most one call late), and ``stop_requested`` is read between calls.

    The schedule costs little per step (a small scene's step is a few hundred µs): the
    callback times are read as Python floats (numpy scalars made every step's arithmetic
    slower, with the same values) and the clock is read only when a callback has a wall
    interval.
    """
    import time as _time

    perf = _time.perf_counter
    callbacks = list(callbacks)
    tol = 1e-9 * max(abs(t_end), 1e-30)
    # per callback: the callback, its times as floats (or None), every N steps (0: none)
    sched = [(cb, None if cb.times is None else [float(x) for x in cb.times], cb.every_steps or 0)
             for cb in callbacks]
    walled = any(cb.wall_interval is not None for cb in callbacks)
    chunked = getattr(sim, "steps_towards", None)
    last_count = [sim.step_count]  # the step count at the last fire (coalesced callbacks)

    def fire():
        stop = False
        now = perf() if walled else 0.0
        count, prev = sim.step_count, last_count[0]
        last_count[0] = count
        for cb, times, every in sched:
            due = False
            if times is not None:
                k = cb._next
                while k < len(times) and times[k] <= sim.t + tol:
                    k += 1
                    due = True
                cb._next = k
            if every and (count % every == 0 or (cb.coalesce and count // every > prev // every)):
                due = True
            if cb.wall_interval is not None and now - cb._last_wall >= cb.wall_interval:
                due = True
            if due:
                cb._last_wall = now
                if cb.fn(sim) is False:
                    stop = True
        return stop

    def landing():
        target = t_end
        for cb, times, _ in sched:
            if times is not None and cb._next < len(times):
                target = min(target, times[cb._next])
        return target

    def chunk():
        # steps until a callback that is not coalesced is due by its step count
        n = CHUNK_STEPS
        for cb, _, every in sched:
            if every and not cb.coalesce:
                n = min(n, every - sim.step_count % every)
        return n

    if fire():
        return sim.t
    while sim.t < t_end - tol and not sim.stop_requested:
        target = landing()
        # a landing target before t_end is a callback time: due once reached
        if chunked is None or chunked(target, tol, target if target < t_end else math.inf,
                                      t_end - tol, chunk()) is None:
            step_towards(sim, target, tol)
        if fire():
            break
    return sim.t


def landing_dt(dt, remaining, tol):
    """The step to take with CFL step ``dt`` (s) when ``remaining`` (s) is left to the
    landing time: all of it when ``dt`` reaches it (within ``tol``), else ``dt`` unless fewer
    than five steps remain, which are then evened out (``remaining / n``) so that the last
    one is not a sliver. Plain Python, shared by `step_towards` and, compiled,
    `solver.verlet_loop.verlet_chunk`, so that both land alike bit for bit."""
    if dt >= remaining - tol:
        return remaining
    nsteps = math.ceil(remaining / dt - 1e-9)
    if nsteps <= 4:
        return remaining / nsteps
    return dt


def step_towards(sim, target, tol=None):
    """One step of ``sim`` towards the time ``target``, shortened to land on it exactly.

    When fewer than five CFL steps remain they are evened out, so the last one is not a
    sliver. Returns the step taken (s). The single place that decides output landing,
    shared by `run` and the workbench controller.
    """
    if tol is None:
        tol = 1e-9 * max(abs(target), 1e-30)
    compiled = getattr(sim, "steps_towards", None)
    if compiled is not None and compiled(target, tol) is not None:
        return sim.dt  # one compiled step, taken and landed as below
    dt = landing_dt(sim.stable_dt(), target - sim.t, tol)
    sim.step(dt)
    if abs(sim.t - target) < tol:
        sim.t = target
    return dt
