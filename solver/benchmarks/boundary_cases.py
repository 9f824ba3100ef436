"""Boundary accuracy measures (issue 13, items 1 and 2): a free strip and a driven wave.

Both are 1-D problems on a 2-D (plane strain) or 3-D strip ``0 <= x <= L`` a few particles
across, with symmetry planes on the sides, so that the exact solution is uniaxial strain
(P-wave modulus ``M = λ + 2μ``, speed ``c_p = sqrt(M/ρ0)``). Linear elastic material
(ρ0 = 1000 kg m-3, E = 1 MPa, ν = 0.3).

`free_strip`
    Free at both ends, in its first standing P mode ``v_x = V cos(kx) cos(ωt)``,
    ``σ_xx = −(M V/c_p) sin(kx) sin(ωt)``, ``k = π/L``, ``ω = c_p k``; errors RMS over 21
    frames across half a period, against the exact standing wave, over the whole body and
    over the outer two particle layers at each end.
`driven_wave`
    A `Velocity` face (the first particle column, ``v_x = V``) drives a uniaxial-strain
    step into the strip at rest (free far end, reached by no wave): behind the front
    ``v_x = V``, ``σ_xx = −ρ0 c_p V``. Measured: the plateau (mean ``σ_xx`` over the middle
    third of the loaded part), the stress of the prescribed layer and of the next one, the
    overshoot of ``v_x`` and the largest transverse velocity.

Used by ``solidsph bench convergence`` and `tests/test_boundary_accuracy.py`.
"""

from __future__ import annotations

import math

import numpy as np

from solver import observers as O
from solver.materials import make_material, wave_speeds
from solver.reference import box_particles
from solver.scene import Scene, Stabilisation, Symmetry, Velocity
from solver.simulation import Callback, Simulation

RHO, E, NU = 1000.0, 1e6, 0.3


def _material():
    return make_material("linear_elastic", density=RHO, youngs_modulus=E, poisson_ratio=NU)


def _sides(dim, w):
    """Symmetry planes on the strip's sides (its width ``w`` in y and z)."""
    bcs = [Symmetry(point=(0, 0, 0), normal=(0, -1, 0)), Symmetry(point=(0, w, 0), normal=(0, 1, 0))]
    if dim == 3:
        bcs += [Symmetry(point=(0, 0, 0), normal=(0, 0, -1)), Symmetry(point=(0, 0, w), normal=(0, 0, 1))]
    return bcs


def free_strip_scene(n, dim=2, across=4, length=1.0, amplitude=1e-3, limiter=False):
    """The free strip at ``1/Δx = n`` (per unit ``length``) in its first standing P mode."""
    dx = length / n
    w = across * dx
    X, vol = box_particles([0.0, 0.0, 0.0][:dim], [length, w, w][:dim], dx, dim)
    k = math.pi / length

    def v0(X):
        v = np.zeros((X.shape[0], 3))
        v[:, 0] = amplitude * np.cos(k * X[:, 0])
        return v

    return Scene(X, vol, dx, dim, _material(), _sides(dim, w), initial_velocity=v0,
                 stabilisation=Stabilisation(limiter=limiter), angular_projection=False,
                 name="free_strip")


def free_strip(n, dim=2, across=4, length=1.0, amplitude=1e-3, frames=21, layers=2):
    """Errors of the free strip at ``1/Δx = n`` over half a period.

    Returns
    -------
    dict with ``velocity``, ``stress`` (whole body: volume-weighted L2 error of ``v_x``,
    ``σ_xx`` relative to the L2 norm of the exact amplitude field, RMS over the frames),
    ``stress_layers``, ``velocity_layers`` (the same over the outer ``layers`` particle
    layers at both ends), ``stress_first`` (RMS ``σ_xx`` error of the first layer relative
    to the stress amplitude ``M V / c_p``), ``energy_ratio`` (ballistic energy at the end
    over the start; the scheme dissipates, so it must be <= 1), ``particles``, ``steps``.
    """
    sim = Simulation(free_strip_scene(n, dim, across, length, amplitude))
    cp = wave_speeds(sim.material)[0]
    M = RHO * cp * cp
    k = math.pi / length
    omega = cp * k
    dx = length / n
    X = sim.X[:, 0]
    w = sim.volume / sim.volume.sum()
    depth = np.minimum(X, length - X)
    outer = depth < layers * dx
    first = depth < dx
    s_amp = M * amplitude / cp
    # L2 norms of the amplitude fields (cos, sin profiles over the body)
    v_norm = amplitude * math.sqrt(np.sum(w * np.cos(k * X) ** 2))
    s_norm = s_amp * math.sqrt(np.sum(w * np.sin(k * X) ** 2))
    acc = {key: [] for key in ("v", "s", "vl", "sl", "s1")}

    def sample(s):
        v_ex = amplitude * np.cos(k * X) * math.cos(omega * s.t)
        s_ex = -s_amp * np.sin(k * X) * math.sin(omega * s.t)
        dv = s.v[:, 0] - v_ex
        ds = O.cauchy_stress(s)[:, 0, 0] - s_ex
        acc["v"].append(np.sum(w * dv * dv))
        acc["s"].append(np.sum(w * ds * ds))
        acc["vl"].append(np.sum(w[outer] * dv[outer] ** 2) / np.sum(w[outer]))
        acc["sl"].append(np.sum(w[outer] * ds[outer] ** 2) / np.sum(w[outer]))
        acc["s1"].append(np.mean(ds[first] ** 2))

    e0 = O.ballistic_energy(sim)
    sim.run(math.pi / omega, [Callback(sample, times=np.linspace(0.0, math.pi / omega, frames))])
    e1 = O.ballistic_energy(sim)
    rms = {key: math.sqrt(np.mean(val)) for key, val in acc.items()}
    return dict(resolution=n, dim=dim, particles=sim.n, steps=sim.step_count,
                velocity=rms["v"] / v_norm, stress=rms["s"] / s_norm,
                velocity_layers=rms["vl"] / amplitude, stress_layers=rms["sl"] / s_amp,
                stress_first=rms["s1"] / s_amp,
                energy_ratio=e1 / e0)


def driven_wave_scene(n, dim=2, across=4, length=1.0, speed=1.0, limiter=False):
    """The strip at ``1/Δx = n`` at rest, its first particle column driven at ``v_x = speed``
    by a `Velocity` face (``v_y``, ``v_z`` free)."""
    dx = length / n
    w = across * dx
    X, vol = box_particles([0.0, 0.0, 0.0][:dim], [length, w, w][:dim], dx, dim)
    bcs = _sides(dim, w) + [Velocity(region=lambda X: X[:, 0] < dx, value=(speed, 0.0, 0.0),
                                     components=(0,))]
    return Scene(X, vol, dx, dim, _material(), bcs, stabilisation=Stabilisation(limiter=limiter),
                 angular_projection=False, name="driven_wave")


def driven_wave(n, dim=2, across=4, length=1.0, speed=1.0, travel=0.6, limiter=False):
    """The driven uniaxial wave at ``1/Δx = n`` once its front has travelled ``travel``.

    Returns
    -------
    dict with, relative to the exact ``σ_xx = −ρ0 c_p V`` behind the front: ``plateau``
    (mean ``σ_xx`` over ``x`` in ``[travel/6, travel/2]``), ``layer`` (mean ``σ_xx`` of the
    prescribed column), ``next_layer`` (of the column after it); ``overshoot`` (largest
    ``v_x/V − 1`` over the second half of the run) and ``transverse`` (largest ``|v_y|,
    |v_z|`` over the run, m/s); ``particles``, ``steps``.
    """
    sim = Simulation(driven_wave_scene(n, dim, across, length, speed, limiter))
    cp = wave_speeds(sim.material)[0]
    t_end = travel / cp
    dx = length / n
    transverse = overshoot = 0.0
    while sim.t < t_end * (1 - 1e-12):
        sim.step_towards(t_end)
        v = sim.v
        transverse = max(transverse, float(np.abs(v[:, 1:dim]).max()))
        if sim.t > 0.5 * t_end:
            overshoot = max(overshoot, float(v[:, 0].max()) / speed - 1.0)
    exact = -RHO * cp * speed
    sxx = O.cauchy_stress(sim)[:, 0, 0] / exact
    X = sim.X[:, 0]
    mid = (X > travel / 6) & (X < travel / 2)
    return dict(resolution=n, dim=dim, particles=sim.n, steps=sim.step_count,
                plateau=float(sxx[mid].mean()), layer=float(sxx[X < dx].mean()),
                next_layer=float(sxx[(X > dx) & (X < 2 * dx)].mean()), overshoot=overshoot,
                transverse=transverse)


def report(strip_resolutions=(16, 32, 64), wave_resolutions=(25, 50, 100)):
    """The free strip and the driven wave by resolution, as markdown and data (for
    ``solidsph bench convergence``)."""
    from solver.analysis import observed_orders
    from solver.benchmarks.common import fmt, log, md_table

    log(f"convergence: free strip, 1/dx {list(strip_resolutions)}")
    strip = [free_strip(n) for n in strip_resolutions]
    keys = ("velocity", "stress", "velocity_layers", "stress_layers", "stress_first")
    orders = {key: (list(observed_orders(strip_resolutions, [r[key] for r in strip]))
                    if len(strip) > 1 else []) for key in keys}
    rows = [[str(r["resolution"])] + [fmt(r[key]) for key in keys] + [fmt(r["energy_ratio"])]
            for r in strip]
    rows.append(["orders"] + [", ".join(f"{o:.2f}" for o in orders[key]) for key in keys] + [""])
    md = ("Free strip (2-D, free ends, symmetry sides, first standing P mode, RMS over half a "
          "period; whole body relative to the amplitude field's L2 norm, outer two layers and "
          "first layer relative to the amplitude):\n\n"
          + md_table(["1/dx", "v", "sigma_xx", "v outer 2", "sigma_xx outer 2", "sigma_xx first",
                      "energy end/start"], rows) + "\n")
    log(f"convergence: driven wave, 1/dx {list(wave_resolutions)}")
    wave = [dict(driven_wave(n, limiter=lim), limiter=lim) for lim in (False, True)
            for n in wave_resolutions]
    rows = [["yes" if r["limiter"] else "no", str(r["resolution"]), fmt(r["plateau"]), fmt(r["layer"]),
             fmt(r["next_layer"]), fmt(r["overshoot"]), fmt(r["transverse"])] for r in wave]
    md += ("\nDriven uniaxial wave (2-D, `Velocity` face v_x = 1 m/s, front at 0.6 m; stresses "
           "relative to the exact -rho0 c_p V):\n\n"
           + md_table(["limiter", "1/dx", "plateau", "prescribed layer", "next layer",
                       "overshoot", "max |v_y| m/s"], rows) + "\n")
    return md, {"free_strip": strip, "free_strip_orders": orders, "driven_wave": wave}
