"""Error measures and convergence studies against exact solutions.

Used by the convergence tests and by ``solidsph bench``; errors are computed the same way in
both.
"""

from __future__ import annotations

import math
import time

import numpy as np

from solver import observers as O
from solver.simulation import Callback, Simulation


def rms_errors_against(sim: Simulation, exact, t_end: float, frames: int = 21, regions=None):
    """Run ``sim`` to ``t_end`` and return RMS-over-frames relative L2 errors of v and σ.

    Parameters
    ----------
    exact : callable ``(X, t) -> (u, v, sigma)`` at the reference positions.
    frames : number of evenly spaced sample times in ``[0, t_end]`` (at least 20 recommended:
        a single instant can hide the error where phase and damping errors cancel).
    regions : optional mapping name -> (N,) bool mask: the stress error on each region alone
        (volume-weighted L2 over the region, relative to the whole body's amplitude).

    Returns
    -------
    dict with ``velocity`` and ``stress`` (volume-weighted L2 error over the body, relative
    to the L2 norm of the exact field's amplitude, then root-mean-square over the frames),
    plus ``steps``, ``wall`` (s) and ``<name>_stress`` per region.
    """
    X = sim.X
    w = sim.volume / sim.volume.sum()
    times = np.linspace(0.0, t_end, frames)
    # amplitudes: the largest L2 norm of the exact field over the sample times
    vs, ss = [], []
    for t in np.linspace(0.0, t_end, 4 * frames):
        _, v, s = exact(X, t)
        vs.append(np.sqrt(np.einsum("a,ai,ai->", w, v, v)))
        ss.append(np.sqrt(np.einsum("a,aij,aij->", w, s, s)))
    vamp, samp = max(vs), max(ss)
    ev, es = [], []
    regions = dict(regions or {})
    er = {name: [] for name in regions}

    def sample(s):
        _, v, sig = exact(X, s.t)
        dv = s.v - v
        ds = O.cauchy_stress(s) - sig
        ev.append(np.einsum("a,ai,ai->", w, dv, dv))
        es.append(np.einsum("a,aij,aij->", w, ds, ds))
        for name, m in regions.items():
            er[name].append(np.einsum("a,aij,aij->", w[m], ds[m], ds[m]) / w[m].sum())

    t0 = time.perf_counter()
    sim.run(t_end, [Callback(sample, times=times)])
    wall = time.perf_counter() - t0
    return {
        "velocity": math.sqrt(np.mean(ev)) / vamp,
        "stress": math.sqrt(np.mean(es)) / samp,
        "steps": sim.step_count,
        "wall": wall,
        **{f"{name}_stress": math.sqrt(np.mean(e)) / samp for name, e in er.items()},
    }


def observed_orders(resolutions, errors):
    """Orders ``log(e_i/e_{i+1}) / log(n_{i+1}/n_i)`` between consecutive resolutions."""
    r = np.asarray(resolutions, float)
    e = np.asarray(errors, float)
    return np.log(e[:-1] / e[1:]) / np.log(r[1:] / r[:-1])


def cube_convergence(resolutions, dim=3, reconstruction=True, h_factor=1.3, overrides=None):
    """Errors of the low-dispersion cube over half a shear period, for each resolution."""
    from solver import presets

    pr = presets.load("low_dispersion_cube")
    rows = []
    for n in resolutions:
        ov = {"resolution": n, "dim": dim, "stabilisation.reconstruction": reconstruction,
              "h_factor": h_factor}
        if dim == 2:
            ov["mode_b"] = -1.0  # the 2-D shear mode A = -B (benchmarks.md §1)
        ov.update(overrides or {})
        P = pr.resolve(ov)
        from solver.materials import lame

        _, mu = lame(P["material.youngs_modulus"], P["material.poisson_ratio"])
        omega = math.sqrt(dim) * (math.pi / 2) * math.sqrt(mu / P["material.density"])
        sim = Simulation(pr.build(P))
        res = rms_errors_against(sim, lambda X, t, P=P: pr.module.exact_solution(X, t, P),
                                 t_end=math.pi / omega, frames=21)
        res.update(resolution=n, particles=sim.n)
        rows.append(res)
    return rows
