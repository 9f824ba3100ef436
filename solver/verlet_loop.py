"""The Störmer–Verlet step of a small serial scene as one compiled call (issue 16).

`solver.integrator.verlet_step` called from Python costs about 40 µs per step on the 2-D
plate (1300 particles, ~196 µs a step) in Python between the kernels and in numba's
dispatch of each call (4–5 µs for a call with the `solver.rhs.Pairs`/`StageFields`
bundles). `verlet_chunk` does the same steps — the CFL step and the landing rule of
`solver.integrator.step_towards`, the drift–kick–drift of `verlet_step`, the prescribed
velocities' ``advance`` (`solver.boundary.velocity.imposed_work`), the bookkeeping of
`Simulation._step` and the per-step scan of `Simulation.check` — inside one compiled
function, for as many steps as nothing in Python needs to see (`solver.integrator.run`
gives it the steps up to the next callback). It calls the very kernels the Python path
calls (`particle_pass`, `upwind_pass`, `momentum_pass`, `gradient_pass`,
`assemble_rates`, ...), in the same order with the same arguments, so the results are the
Python path's bit for bit (tests/test_verlet_loop.py) and any change to the kernels'
arithmetic reaches both paths. The ``parallel=True`` kernels called from compiled code at
one thread cost what they cost from Python less the dispatch (upwind_pass 54.0-54.9 µs in a
compiled loop against 55 µs from Python, measured 2026-12-24); their serial twins
(``njit(parallel=False)`` of the ``.py_func``) were no faster (momentum_pass 38.3-38.9 µs
against 38.0-38.4) or much slower (upwind_pass 910 µs), so the kernels are called as they are.

What it covers (`serial_obstacles` names what it does not): Verlet, one thread, no ghost
particles, no loads, no Dirichlet faces or other boundary gradients, no limiter, and
constraints that are at most the prescribed velocities' strong entries with values constant
in time (the plate's clamp) — every other scene steps through the Python path.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from numba import njit

from solver.boundary.velocity import imposed_work
from solver.discretisation import assemble_rates, velocities_into
from solver.integrator import _drift, _end_power, _kick, landing_dt, scan
from solver.rhs import gradient_pass, momentum_pass, particle_pass, upwind_pass

#: `solver.integrator.landing_dt` compiled into `verlet_chunk` (one rule for both paths)
_landing_dt = njit(inline="always")(landing_dt)

#: `verlet_chunk`'s float state: t, external work, last dt, smallest stretch, FSAL time
T, WORK, DT, SMIN, FSAL_T = range(5)
#: `verlet_chunk`'s integer state: step count, FSAL step (-1: none), failed (0/1)
STEPS, FSAL_STEP, FAILED = range(3)


@njit(nogil=True, cache=True)
def _gradient(p, rho, space, pairs, fields, dF):
    """`solver.discretisation.Discretisation.gradient_rates` without ghosts, boundary
    gradients or limiter: ``v = p/ρ0`` into ``v_ext``, ``G``, ``dF = G``."""
    velocities_into(p, rho, fields.v)
    gradient_pass(space, pairs, fields.v, fields.G, dF)


@njit(nogil=True, cache=True)
def verlet_chunk(U, dU, p, F, dp, dx, dF, mat, stab, recon, normal, space, pairs, fields,
                 paired, fext, force, fdiss, no_rates, Hd, Jd, Cp_inv, eps_p, rho, layout,
                 idx, val, ridx, rcomp, R, adv, pidx, pcomp, p_start, Jv, carry_J, dim,
                 dt_rule, fs, ist, dt_fixed, target, tol, t_due, t_stop, max_steps):
    """Up to ``max_steps`` Störmer–Verlet steps of a serial scene, exactly as the Python
    path takes them (`solver.integrator.verlet_step` inside `Simulation.step`, landing on
    ``target`` as `solver.integrator.step_towards`, then `Simulation.check`'s scan).

    Each step (``Δt`` below, ``h = Δt/2``):

        Δt = cfl h_sml λ_min / c_p · dt_scale, shortened to land on ``target``,
        F += h G(v^n), x += h v^n;  p += Δt f(F^{n+½}, v^n) (strong entries set);
        F += h G(v^{n+1}), x += h v^{n+1};  W += imposed work + step work.

    Parameters
    ----------
    U, dU : (size,) the state and rate buffers; ``p``, ``F`` (N,3), (N,3,3) views of ``U``;
        ``dp``, ``dx``, ``dF`` views of ``dU``.
    mat, stab, recon, normal, space, pairs, fields, fext, force, fdiss, no_rates
        the `solver.discretisation.Discretisation`'s records and arrays (``paired``: whether
        `upwind_pass` forms the pair terms); ``Hd``, ``Jd``, ``Cp_inv``, ``eps_p`` the
        dummies of fields the material does not carry.
    rho : float, ρ0 (kg m-3); ``layout`` (ox, op, oF, n, 1/ρ0) of `_drift`.
    idx, val : (E,) the strong entries' flat indices and (constant) values; ``ridx``,
        ``rcomp`` (E,) the entries whose internal force the constraint takes, ``R`` (E,) a
        scratch for it; ``adv`` whether the prescribed velocities advance (their work over
        the step, `imposed_work` on ``pidx``, ``pcomp``, ``p_start``).
    Jv, carry_J, dim : the scan's arguments (`solver.integrator.scan`).
    dt_rule : (cfl, h, c_p, dt_scale) of `Simulation.stable_dt`.
    fs : (5,) float64 in/out: t (s), external work (J), last Δt (s), λ_min of the present
        state, the FSAL time (`verlet_step`'s ``_fsal[1]``).
    ist : (3,) int64 in/out: step count, the FSAL step (-1: none), failed (1 when the last
        step's scan found a non-finite state, ``J <= 0`` or ``λ_min < 1e-3``: the caller
        raises through `Simulation.check`).
    dt_fixed : float, > 0 the step to take (one step, no landing), else the CFL rule.
    target, tol : the landing time (s) and tolerance of `step_towards`.
    t_due, t_stop : stop after a step that reaches ``t_due − tol`` (a callback time is due)
        or ``t_stop`` (`solver.integrator.run`'s end, ``t_end − tol``).
    max_steps : int, at most this many steps.

    Returns
    -------
    int, the steps taken.

    References: docs/method-decisions.md, "Störmer–Verlet"; docs/benchmarks.md (issue 16).
    """
    cfl, hsml, cp, dt_scale = dt_rule
    ox, op, oF, n, rinv = layout
    taken = 0
    while taken < max_steps:
        t = fs[T]
        # Simulation.stable_dt: max(λ_min, 1e-12) as Python's max (NaN kept)
        smin = fs[SMIN]
        if smin < 1e-12:
            smin = 1e-12
        if dt_fixed > 0.0:
            dt = dt_fixed
        else:  # step_towards: shorten to land on target, even out the last few steps
            dt = _landing_dt(cfl * hsml * smin / cp * dt_scale, target - t, tol)
        # verlet_step: G(v^n) kept by the last step unless the clock or count moved
        m = abs(t)
        if dt > m:
            m = dt
        if ist[FSAL_STEP] != ist[STEPS] or abs(fs[FSAL_T] - t) > 1e-9 * m:
            _gradient(p, rho, space, pairs, fields, dF)
        h = 0.5 * dt
        _drift(U, dU, h, ox, op, oF, n, rinv)
        # Discretisation.momentum_rates (no ghosts, loads, faces or other reactors)
        particle_pass(mat, normal, space, p, F, Hd, Jd, Cp_inv, eps_p, fields.v, fields.P,
                      fields.Hn)
        if paired:
            upwind_pass(stab, recon, normal, space, pairs, fields)
        momentum_pass(stab, recon, normal, space, pairs, fields, fext, force, fdiss, no_rates)
        pt = 0.0
        for e in range(ridx.shape[0]):
            R[e] = force[ridx[e], rcomp[e]]
        pv = 0.0 + assemble_rates(force, pairs.vol, fields.v, dp, dx, ridx, rcomp)
        _kick(U, dU, dt, op, n, idx, val)
        work = 0.0  # no imposers besides the strong entries
        _gradient(p, rho, space, pairs, fields, dF)
        pv1 = _end_power(fields.v, fext, False, R, ridx, rcomp)
        _drift(U, dU, h, ox, op, oF, n, rinv)
        ist[FSAL_STEP] = ist[STEPS] + 1
        fs[FSAL_T] = t + dt
        work = h * (pv + pv1) + dt * pt + work
        # Simulation._step: the advancers, then the clock and the step's work
        if adv:
            fs[WORK] += imposed_work(p, p_start, pidx, pcomp, pairs.vol, rho)
        t = t + dt
        ist[STEPS] += 1
        fs[DT] = dt
        fs[WORK] += work
        taken += 1
        # Simulation.check's scan (the caller raises with its diagnosis; as on the Python
        # path the clock of a failed step is not snapped onto the target)
        finite, jmin, k, sm = scan(U, F, Jv, carry_J, dim)
        fs[SMIN] = sm
        if not finite or jmin <= 0.0 or sm < 1e-3:
            fs[T] = t
            ist[FAILED] = 1
            break
        if dt_fixed <= 0.0 and abs(t - target) < tol:
            t = target
        fs[T] = t
        if t >= t_stop or t_due <= t + tol:
            break
    return taken


def _constant_in_time(fn):
    """Whether the `solver.boundary.base.TimeFunction` ``fn`` has one value at every time
    (piecewise linear and constant beyond its table: all table values equal)."""
    values = np.asarray(fn.values, float)
    return bool(np.all(values == values[0]))


def one_thread(sim):
    """Whether ``sim`` steps on one thread now: its own count (`Simulation.threads`, the
    small-scene rule) is 1, or it has none and numba's count in force is 1."""
    import numba

    return sim.threads == 1 or (sim.threads is None and numba.get_num_threads() == 1)


def serial_obstacles(sim):
    """What keeps ``sim`` off the compiled step (`verlet_chunk`); an empty list: nothing.

    The compiled step is the Python path's `solver.integrator.verlet_step` for scenes
    whose stage hooks are at most the prescribed velocities' strong entries (values
    constant in time: they are taken once per call) with their reaction and ``advance``:
    Verlet, the small-scene serial scan, one thread (`one_thread`: checked again at every
    call of `Simulation.compiled_ok`), no ghosts, loads, boundary gradients (Dirichlet faces), other imposers or
    reactors, limiter, angular projection or J dissipation.
    """
    from solver.boundary.velocity import Velocities

    why = []
    if sim.integrator != "verlet":
        why.append(f"integrator {sim.integrator}")
    if not one_thread(sim):
        why.append("more than one thread")
    if not sim._small:
        why.append("large scene (parallel scan)")
    if sim.ref.ghost_src.shape[0] > 0:
        why.append("ghost particles")
    if sim._has_fext:
        why.append("loads")
    if sim._graders:
        why.append("boundary gradients")
    if sim._imposers_rest or sim._reactors_head:
        why.append("imposers or reactors besides the strong entries")
    disc = sim.disc
    if disc.phi.shape[0] > 1:
        why.append("limiter")
    if disc.angular or disc.sJ is not None:
        why.append("angular projection or J dissipation")
    vel = [b for b in sim.boundaries if isinstance(b, Velocities)]
    kinds = set(map(id, sim._imposers + sim._reactors + sim._advancers))
    if kinds - set(map(id, vel)):
        why.append("boundary kinds other than prescribed velocities")
    for b in vel:
        if b.faces is not None:
            why.append("Dirichlet faces")
        if not all(_constant_in_time(r.time) for r in b.records):
            why.append("prescribed velocities varying in time")
    if sim._strong_kind is None and sim._imposers:
        why.append("unfused stage hooks")
    if sim._reactors and sim._reaction_kind is None:
        why.append("unfused reactions")
    return why


def chunk_arguments(sim):
    """`verlet_chunk`'s arguments up to ``dt_rule`` for ``sim`` (its persistent arrays, the
    strong entries' values at the present time: constant for a covered scene)."""
    disc = sim.disc
    S, Rv = sim._views, sim._rate_views
    idx, val = sim.strong_entries(sim.t)
    ridx, rcomp = sim._reaction_idx
    adv = bool(sim._advancers)
    if adv:
        b = sim._advancers[0]
        pidx, pcomp, p_start = b.pidx, b.pcomp, b.p_start
    else:
        pidx = pcomp = ridx
        p_start = disc._no_reaction
    R = getattr(sim, "_R_scratch", None)
    if R is None or R.shape[0] != ridx.shape[0]:
        R = sim._R_scratch = np.zeros(ridx.shape[0])
    ox, op, oF, n, rinv = sim._verlet_layout
    dt_rule = (float(sim.scene.cfl), float(sim.ref.h), float(sim.cp), float(sim.ref.dt_scale))
    return (sim.U, sim._dU, S["p"], S["F"], Rv["p"], Rv["x"], Rv["F"], sim.material, disc.stab,
            disc.recon, disc.normal, disc.space, disc.pairs, disc.fields, bool(disc.paired),
            disc.fext, disc.force, disc.fdiss, disc._no_rates, sim._dummy3x3, sim._dummy1,
            sim.Cp_inv, sim.eps_p, float(sim.material.rho),
            (int(ox), int(op), int(oF), int(n), float(rinv)), idx, val, ridx, rcomp, R, adv,
            pidx, pcomp, p_start, sim._Jv, bool(sim.carry_J), int(sim.dim), dt_rule)


#: the sources whose numba functions `verlet_chunk` compiles into itself (the kernels it calls
#: and what they call): numba's cache checks only the caller's own file
_DEPENDS = ("rhs.py", "discretisation.py", "integrator.py", "tensor.py", "verlet_loop.py",
            "boundary/velocity.py", "boundary/base.py", "materials")


_SOLVER_DIR = Path(__file__).resolve().parent


def _sources_digest(root=_SOLVER_DIR):
    """SHA-1 of the `_DEPENDS` sources (their bytes, in a fixed order)."""
    h = hashlib.sha1()
    for name in _DEPENDS:
        p = root / name
        for f in sorted(p.glob("*.py")) if p.is_dir() else [p]:
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def drop_stale_cache(functions=None):
    """Empty numba's on-disk cache of `verlet_chunk` (and `_gradient`) when a source it
    compiles in has changed since the cache was written, so that it is compiled again.

    Numba keys a cached function by its own file's time stamp alone: a change to a kernel in
    `solver.rhs` or `solver.materials` (compiled into `verlet_chunk`, which calls them) would
    otherwise leave the compiled step running the old kernels while the Python path runs
    the new ones. The digest of `_DEPENDS` is kept beside the cache
    (``verlet_loop.deps``); returns whether the cache was emptied. A cache that cannot be
    read or written is left to numba."""
    functions = (verlet_chunk, _gradient) if functions is None else functions
    try:
        stamp = Path(functions[0]._cache._cache_path) / "verlet_loop.deps"
        digest = _sources_digest()
        if stamp.exists() and stamp.read_text() == digest:
            return False
        for fn in functions:
            fn._cache.flush()
        stamp.write_text(digest)
        return True
    except (AttributeError, OSError):
        return False


drop_stale_cache()
