"""Oscillating plate: 2-D cantilever released with the velocity of its first bending mode.

Purpose: the common SPH solid benchmark (Gray, Monaghan & Swift 2001), to compare period,
amplitude and run time with displacement-based SPH codes. Geometry and material of PySPH's
`solid_mech.oscillating_plate`: plate L = 0.2 m, H = 0.02 m, E = 2 MPa, nu = 0.3975,
rho = 1000, initial transverse velocity Vf c0 f(x) of the first mode (kL = 1.875), Vf = 0.05,
c0 = sqrt(E / (3 (1 - 2 nu) rho)), default dx = H/10, 1 s simulated. Plane strain.
Clamp variants: `pysph` holds a further L/4 = 0.05 m of plate behind x = 0 (PySPH uses wall
particles there; here that part belongs to the body and is held at zero velocity;
rounded to whole spacings at odd resolutions);
`sphinxsys` holds a 0.06 m base region that belongs to the body (SPHinXsys
`test_2d_oscillating_beam`). Particles are cell-centred, so the tip probe averages the last
column (x = L - dx/2) rather than a particle at mid-thickness.
Material: Saint Venant-Kirchhoff by default, geometrically nonlinear like SPHinXsys's
`test_2d_oscillating_beam` (the linear model is exactly linear in the p-F form: no geometric
nonlinearity at any amplitude).
Expected: measured at dx = H/10, sphinxsys clamp, 1 s, Saint Venant-Kirchhoff, Verlet
(`auto`), upwind scale 0.25 with the reference normal, CFL 0.91 (2026-12-24): period 0.2637 s
from the zero crossings (+3.8 % on the thin-plate small-amplitude 0.254 s; SPHinXsys 0.278 s,
whose clamp holds only a frame around its insert), first tip peak 0.1088 m (SPHinXsys
0.1130 m), amplitude kept 0.9982 over 3.5 periods, 34 853 steps (the spatial normal: period
1.0e-7 s shorter, amplitude kept 0.9983, the same steps). The former defaults (scale 1, CFL
0.69, spatial normal) gave a period 7.4e-6 s shorter (0.2637249 s against 0.2637323 s) and
amplitude kept 0.9962 in 45 937 steps: 0.759 of the steps, the time step's error still far
below the spatial one.
Stabilisation: upwind scale 0.25 (`stabilisation.scale`). The upwind term lowers Verlet's
energy-stability edge (`(beta sigma/2)^2 + alpha sigma/2 < 1`, alpha the upwind's rate):
a quarter of it raises the edge by 24-42 % (the most at H/4), keeps the interior stress
field's particle-to-neighbour oscillation at 1 s within 7 % of scale 1's in RMS and 14 % in
the maximum (scale 0 doubles the RMS) and loses 0.17 % of the amplitude over 3.5 periods
instead of 0.38 % (docs/benchmarks.md, "Fewer steps on the plate").
Upwind normal: the reference N_ab (`stabilisation.normal=reference`), not the method's spatial
n ~ H_ab N_ab (`spatial`, what `auto` picks for this finite-strain material): the plate bends
by rotation at small strain, and the two give the same energy-stability edges (H/4-H/40 to
the bisection step), the period to 7 digits (2.4e-7 s apart at most, H/4-H/20; its observed
order under refinement the same to 4 digits), the amplitude kept within 3.6e-4 (the reference
normal loses slightly more), the same interior stress oscillation to 2-3 digits at 1 s and
3 s and B - W never above B(0), at 0.81-0.87 of the stepping's CPU time (no cofactor per
particle, no carriage per pair). RK2 keeps the spatial normal (below). docs/benchmarks.md,
"The plate's upwind normal"; docs/method-decisions.md.
CFL: default 0.91, 7.8 % below the lowest energy-stability edge measured with Verlet at
scale 0.25 (bisection, B - W checked after every step; unstable = B above B(0) by more than
1e-5 within 0.1 s at H/4-H/10, 0.05 s at H/20, 0.03 s at H/40;
`solver.benchmarks.stability.theta_edge`): as the CFL number the edge lies between 1.074 and
1.090 at H/4 (dt_scale 0.745), 0.987 and 1.002 at H/6, 0.988 and 1.003 at H/10 (dt_scale
0.835) and H/20, 1.001 and 1.031 at H/40 (0.8345); 0.91 keeps 15-17 % at H/4, 7.8-9.2 % at
H/6-H/20, 9.1-11.7 % at H/40. H/4 and H/6 stay stable over 1 s at 0.91. H/80 is not measured
at these settings. The edge is set by the free faces, not the clamp or the interior: a free
plate without the clamp has the same edge, a mirror-bounded patch of the same material a
20-34 % higher one. These edges were measured with the spatial normal; the reference normal
(the default) gives the same brackets at H/4, H/6, H/10, H/20 and H/40 (docs/benchmarks.md,
"The plate's upwind normal").
RK2 (`--set integrator=rk2`, and the fallback below) needs the full upwind: at scale 0.25
it is energy-unstable even at CFL 0.48-0.54 (theta 0.4, H/10 and H/4), at scale 0.75 or 2
at CFL 0.69 (H/4); it is run only with `stabilisation.scale=1` and `cfl <= 0.69` (measured
stable over H/4-H/40; its edges 0.74-0.79 at H/4, 0.79-0.84 at H/6 and H/10, "Plate time
step" and "Plate CFL under Verlet"), and other values are refused with that advice; it takes
the spatial normal where `stabilisation.normal` is not given (with the reference normal its
edges are 3-6 % lower, theta 0.5375-0.55625 against 0.55625-0.575 at H/4, 0.63125-0.65
against 0.66875-0.6875 at H/10).
Integrator: `auto`, i.e. Stormer-Verlet with this elastic material (one gradient and one
momentum pass per step against RK2's two of each: 0.52-0.56 of RK2's CPU time at H/10, the
same period to 8 digits and amplitude kept to 5 at CFL 0.6; second order in time in the
conservative part, first order in the upwind term, which at a fixed CFL still converges at
second order in dx: docs/method-decisions.md, docs/benchmarks.md 7.11). A model that carries
H or J falls back to RK2, which then takes the RK2 settings above where they are not given
(`adjust_defaults`; given values outside them are refused).
Reference: ../shared/reference/benchmarks.md section 6; tip series of the peers in
../shared/reference/data/oscillating_plate_tip_*.csv.
"""

import dataclasses

import numpy as np

from solver.materials import is_plastic, needs_H, needs_J
from solver.params import Param, ParameterError
from solver.presets import material_from, material_parameters, scene_options, standard_parameters
from solver.reference import box_particles
from solver.scene import Scene, Velocity

LENGTH = 0.2
THICKNESS = 0.02
KL = 1.875

#: the upwind's strength under Verlet (the default integrator): the edge rises 24-42 % from scale 1
UPWIND_SCALE = 0.25
#: the upwind's pair normal: the reference N_ab, not the method's spatial H_ab N_ab (the same
#: energy edges (H/4-H/40), period and amplitude to 4-7 digits (H/4-H/20), 0.83 of the step's CPU:
#: docs/benchmarks.md, "The plate's upwind normal")
UPWIND_NORMAL = "reference"
#: 7.8 % below Verlet's lowest measured edge at that scale (CFL 0.987-0.988, H/6-H/20)
CFL = 0.91
#: the only RK2 settings measured energy-stable over H/4-H/40 (RK2 needs the full upwind)
RK2_SCALE = 1.0
RK2_CFL = 0.69
#: RK2 keeps the method's spatial normal: with the reference one its edges are 3-6 % lower
#: (H/4 theta 0.5375-0.55625 against 0.55625-0.575), leaving CFL 0.69 a 4.4 % margin at H/4
RK2_NORMAL = "spatial"


def _with_default(params, name, value):
    """``params`` with the default of ``name`` replaced (re-validated by `Param`)."""
    return [dataclasses.replace(p, default=value) if p.name == name else p for p in params]


PARAMETERS = _with_default(standard_parameters(
    resolution=10, resolution_help="particles across the plate thickness H = 0.02 m (H / dx)",
    t_end=1.0, frames=201, cfl=CFL, resolution_lo=4, resolution_hi=80, angular_projection=False,
    integrator="auto", normal=UPWIND_NORMAL,
), "stabilisation.scale", UPWIND_SCALE) + material_parameters(
    model="saint_venant_kirchhoff", density=1000.0, youngs_modulus=2e6, poisson_ratio=0.3975) + [
    Param("clamp", "pysph", "choice", "", "held region: L/4 behind x = 0 (pysph) or 0.06 m (sphinxsys)",
          choices=("pysph", "sphinxsys")),
    Param("vf", 0.05, "float", "", "initial tip speed over c0 (Vf)", lo=0.0, hi=1.0),
]


def mode_velocity(x, P):
    """Transverse initial velocity of the first cantilever mode (m/s), zero for x <= 0."""
    E, nu, rho = P["material.youngs_modulus"], P["material.poisson_ratio"], P["material.density"]
    c0 = np.sqrt(E / (3.0 * (1.0 - 2.0 * nu) * rho))
    k = KL / LENGTH
    M = np.sin(KL) + np.sinh(KL)
    N = np.cos(KL) + np.cosh(KL)
    Q = 2.0 * (np.cos(KL) * np.sinh(KL) - np.sin(KL) * np.cosh(KL))
    f = (M * (np.cos(k * x) - np.cosh(k * x)) - N * (np.sin(k * x) - np.sinh(k * x))) / Q
    return np.where(x > 0, P["vf"] * c0 * f, 0.0)


def rk2_reason(P, mat):
    """Why this plate steps with RK2 (``""``: it steps with Verlet, or forward Euler): asked
    for, or `auto` falling back for a material that carries H or J or is plastic, or the
    angular projection (`solver.simulation._verlet_obstacles`, which tests compare with)."""
    if P["integrator"] == "rk2":
        return "integrator rk2"
    if P["integrator"] != "auto":
        return ""
    if needs_H(mat) or needs_J(mat):
        return f"integrator auto falls back to RK2: material model {P['material.model']} carries H or J"
    if is_plastic(mat):
        return f"integrator auto falls back to RK2: material model {P['material.model']} is plastic"
    if P["angular_projection"] and P["stabilisation.kind"] == "upwind":
        return "integrator auto falls back to RK2: angular_projection on"
    return ""


def _check_rk2_settings(P, mat):
    # the defaults are Verlet's; RK2 with them is energy-unstable (measured): refuse, naming
    # the fix, rather than let the run blow up or fail its energy certificate
    why = rk2_reason(P, mat)
    if not why or P["stabilisation.kind"] != "upwind":
        return
    for name, ok, allowed in (
            ("stabilisation.scale", P["stabilisation.scale"] == RK2_SCALE, f"{RK2_SCALE:g}"),
            ("cfl", P["cfl"] <= RK2_CFL, f"value <= {RK2_CFL:g}")):
        if not ok:
            raise ParameterError(
                f"parameter '{name}': value {P[name]!r} is not allowed when the plate steps "
                f"with RK2 ({why}); allowed: {allowed} (RK2 is energy-stable here only with "
                f"stabilisation.scale={RK2_SCALE:g} and cfl <= {RK2_CFL:g}; the defaults "
                f"{UPWIND_SCALE:g} and {CFL:g} are Verlet's): add --set stabilisation.scale="
                f"{RK2_SCALE:g} --set cfl={RK2_CFL:g}", name=name, value=P[name], allowed=allowed)


def adjust_defaults(P, given):
    """The RK2 settings where the plate steps with RK2 (asked for, or `auto` falling back
    for a material that carries H or J), for those of them not given (scale, CFL, and the
    spatial upwind normal): the defaults are
    Verlet's and RK2 is energy-unstable with them (`Preset.resolve`; values given are kept
    and checked by `_check_rk2_settings`)."""
    if P["stabilisation.kind"] != "upwind" or not rk2_reason(P, material_from(P)):
        return
    if "stabilisation.scale" not in given:
        P["stabilisation.scale"] = RK2_SCALE
    if "cfl" not in given:
        P["cfl"] = min(P["cfl"], RK2_CFL)
    if "stabilisation.normal" not in given:
        P["stabilisation.normal"] = RK2_NORMAL


def build(P):
    mat = material_from(P)
    _check_rk2_settings(P, mat)
    dx = THICKNESS / P["resolution"]
    clamp = LENGTH / 4.0 if P["clamp"] == "pysph" else 0.06
    clamp = max(1, round(clamp / dx)) * dx  # whole spacings (odd resolutions round it)
    X, vol = box_particles([-clamp, -THICKNESS / 2], [LENGTH, THICKNESS / 2], dx, 2)

    def v0(X):
        v = np.zeros((len(X), 3))
        v[:, 1] = mode_velocity(X[:, 0], P)
        return v

    held = Velocity(region=lambda X: X[:, 0] < 0.0, name="clamp")
    return Scene(X, vol, dx, 2, mat, [held], initial_velocity=v0, **scene_options(P))


def tip_y(sim):
    """Mean y displacement (m) of the last column of particles (x = L - dx/2)."""
    tip = sim.X[:, 0] > LENGTH - sim.ref.dx
    return float(np.mean(sim.x[tip, 1] - sim.X[tip, 1]))


PROBES = {"tip_y": tip_y}

if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
