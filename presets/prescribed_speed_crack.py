"""Prescribed-speed crack: a crack driven open at a chosen speed through a pre-stressed plate.

Purpose: the teaching and verification case for the slides' analytical transonic and
intersonic cracks (Bonet & Gil, Int J Fract 2021): a crack forced open along a line at speed
V through a uniformly pre-stressed plate produces Mach fronts at sin(alpha) = c / V (c = c_s
for V > c_s, and c = c_p as well for V > c_p) with piecewise-constant states between them,
which the jump conditions fix (`solver.fracture.mach_solution`).
Plate 100 x 50 mm (plane strain), linear elastic E = 32 GPa, nu = 0.2, rho = 2450 kg m-3
(c_p = 3810, c_s = 2333, c_R = 2119 m s-1). The plate holds a uniform stress, sigma_yy =
`prestress` (`mode=I`) or sigma_xy = `prestress` (`mode=II`), kept by the matching tractions
on all four edges. From t = 0 the pairs crossing the mid-height line are cut when the front
x = V t reaches them (no stress criterion: `fracture.sigma_max` is inf), up to 80 % of the
width. The plate has an even number of rows, so the line lies between two rows, one on each
face, and the two faces are alike (mode I stays symmetric about the line to round-off; the
faces are traction-free, released by the waves, `solver.fracture.crack.open_path`).
Expected: with the defaults (mode II, V = 6000 m/s: supersonic; the tip at 75 mm at the end) S
and P fronts at asin(c_s/V) = 22.9 and asin(c_p/V) = 39.4 deg from the crack line; region II
between them, region III between the S front and the crack face, each at the exact state
(measured at dx = 1 / 0.5 / 0.25 mm: velocity within 6.3 / 3.2 / 2.0 %, stress within
7.0 / 3.4 / 2.5 %; mode I faces traction-free within 1.5-1.6 % of the pre-stress, mirror
images: docs/benchmarks.md section 6). Piecewise-constant exact states exist for every supersonic V
(mode I or II), for mode I at V = sqrt(2) c_s = 3299 m/s (intersonic, the S front alone), and
not for other intersonic speeds (the two face conditions cannot both hold with one front).
At V = 4041 m/s (cos alpha_s = c_p / 2 c_s) mode II gives the slides' state III.
Probes: `mach_angle_exact` asin(c_s/V), `mach_angle_p_exact` asin(c_p/V), and
`mach_v_error` / `mach_sigma_error`: the worst relative error of the measured mean velocity
/ stress in the regions II and III of both halves against the exact states
(`solver.observers.mach_states`: outside the starting circle of radius c_p t, a margin of
max(3 dx, 1 mm) from the fronts; nan while the regions are empty or where no exact
piecewise-constant solution exists). Measured by `solidsph bench fracture`
(docs/benchmarks.md section 6), which also runs the intersonic 3000 m/s (S front only).
Reference: ../shared/reference/benchmarks.md section 9; the talk, slides 19-21.
"""

import math

import numpy as np

from solver.observers import mach_states
from solver.params import Param
from solver.presets import material_from, material_parameters, scene_options, standard_parameters
from solver.reference import box_particles
from solver.scene import Fracture, PrescribedCrack, Scene, Traction

WIDTH, HEIGHT = 0.1, 0.05

PARAMETERS = standard_parameters(
    resolution=100, resolution_help="particles across the 100 mm width (0.1 m / dx)",
    t_end=12.5e-6, frames=26, resolution_lo=20, resolution_hi=2000, angular_projection=False,
) + material_parameters(model="linear_elastic", density=2450.0, youngs_modulus=32e9,
                        poisson_ratio=0.2) + [
    Param("mode", "II", "choice", "", "pre-stress: I = sigma_yy (opening), II = sigma_xy (shear)",
          choices=("I", "II")),
    Param("prestress", 5e6, "float", "Pa", "uniform pre-stress released by the crack",
          lo=0.0, lo_open=True, hi=1e9),
    Param("crack_speed", 6000.0, "float", "m s-1", "speed V of the prescribed crack front",
          lo=0.0, lo_open=True, hi=1e5),
]


def _geometry(P):
    dx = WIDTH / P["resolution"]
    ny = max(5, round(HEIGHT / dx))
    if ny % 2:
        ny += 1  # even: the mid-height line (the crack) lies between two rows, one per face
    return dx, ny * dx


def build(P):
    dx, H = _geometry(P)
    X, vol = box_particles([0.0, 0.0], [WIDTH, H], dx, 2)
    E, nu = P["material.youngs_modulus"], P["material.poisson_ratio"]
    mu = E / (2 * (1 + nu))
    s = P["prestress"]
    eps = np.zeros((3, 3))
    if P["mode"] == "I":
        sxx, syy, sxy = 0.0, s, 0.0
        eps[0, 0] = (-nu * (1 + nu) * syy) / E
        eps[1, 1] = ((1 - nu * nu) * syy) / E
    else:
        sxx, syy, sxy = 0.0, 0.0, s
        eps[0, 1] = eps[1, 0] = sxy / (2 * mu)
    bcs = [Traction(point=(0, H, 0), normal=(0, 1, 0), value=(sxy, syy, 0), name="top"),
           Traction(point=(0, 0, 0), normal=(0, -1, 0), value=(-sxy, -syy, 0), name="bottom"),
           Traction(point=(0, 0, 0), normal=(-1, 0, 0), value=(-sxx, -sxy, 0), name="left"),
           Traction(point=(WIDTH, 0, 0), normal=(1, 0, 0), value=(sxx, sxy, 0), name="right")]
    fr = Fracture(sigma_max=math.inf, origin=(0.0, H / 2),
                  prescribed=PrescribedCrack(start=(0.0, H / 2, 0.0), direction=(1, 0, 0),
                                             speed=P["crack_speed"], length=0.8 * WIDTH,
                                             normal=(0, 1, 0)))
    S0 = np.array([[sxx, sxy], [sxy, syy]])
    probes = dict(PROBES)
    probes["mach_v_error"] = lambda sim: _state_error(sim, S0, "v_error")
    probes["mach_sigma_error"] = lambda sim: _state_error(sim, S0, "sigma_error")
    return Scene(X, vol, dx, 2, material_from(P), bcs, initial_displacement=lambda X: X @ eps.T,
                 fracture=fr, probes=probes, **scene_options(P))


def _state_error(sim, prestress, key):
    r = mach_states(sim, prestress)
    return math.nan if r is None else float(r[key])


def mach_angle_exact(sim):
    """asin(c_s / V) (deg) for the shear Mach front, nan for a subsonic crack (V <= c_s)."""
    mat = sim.material
    cs = math.sqrt(mat.mu / mat.rho)
    V = sim.fracture.prescribed.speed
    return math.degrees(math.asin(cs / V)) if V > cs else math.nan


def mach_angle_p_exact(sim):
    """asin(c_p / V) (deg) for the pressure Mach front, nan unless supersonic (V > c_p)."""
    V = sim.fracture.prescribed.speed
    return math.degrees(math.asin(sim.cp / V)) if V > sim.cp else math.nan


PROBES = {"mach_angle_exact": mach_angle_exact, "mach_angle_p_exact": mach_angle_p_exact}
#: probes that are nan by definition at some times (tests/test_presets.py reads this): the
#: state errors while the wedges hold no particle (early, or at a coarse dx), and always
#: where no exact piecewise-constant solution exists
MAY_BE_NAN = ("mach_v_error", "mach_sigma_error", "mach_angle_p_exact")

#: expected final wedge errors (`solver.presets.ExpectedRange`): measured at dx = 1 mm
#: (the default resolution 100) as 6.2 % (velocity) and 7.0 % (stress), 3.2 / 3.4 % at
#: dx = 0.5 mm (the plate with the crack line between two rows, docs/benchmarks.md 6.1);
#: the ranges round those up to 6.5 / 7.5 %: a coarser run falls outside
EXPECTED = {
    "mach_v_error": {"range": (0.0, 0.065), "unit": "1", "at": "resolution 100 or finer",
                     "source": "docs/benchmarks.md section 6 (6.2 % measured at dx = 1 mm)"},
    "mach_sigma_error": {"range": (0.0, 0.075), "unit": "1", "at": "resolution 100 or finer",
                         "source": "docs/benchmarks.md section 6 (7.0 % measured at dx = 1 mm)"},
}


if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
