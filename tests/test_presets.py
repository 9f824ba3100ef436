"""Every shipped preset: header, standard parameters, and a coarse smoke run in-process.

The smoke run uses the smallest sensible resolution within the preset's bounds and
``t_end = 5`` stable time steps; it checks that the state stays finite and that the ballistic
energy (kinetic + strain) does not grow by more than the external work (the stability
certificate of the upwind scheme, method.md section 4) for presets without prescribed motion.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from solver import observers as O
from solver import presets
from solver.scene import Velocity
from solver.simulation import Simulation

NAMES = sorted(presets.available())

# Standard parameters of interfaces.md: name -> (kind, unit).
STANDARD = {
    "resolution": ("int", ""),
    "t_end": ("float", "s"),
    "cfl": ("float", ""),
    "frames": ("int", ""),
}
MATERIAL = {
    "model": ("choice", ""),
    "density": ("float", "kg m-3"),
    "youngs_modulus": ("float", "Pa"),
    "poisson_ratio": ("float", ""),
}
MODELS = {"linear_elastic", "neo_hookean", "mooney_rivlin", "saint_venant_kirchhoff",
          "hencky_von_mises"}

# Smoke-run resolution: 4 (or the preset's lower bound if higher). With two particles across,
# free bodies gained energy (spinning_cube x27 in 20 steps), so elastic presets start at 4;
# the Taylor bars allow 2 (R0 / dx) and run it here to stay cheap.
RESOLUTION = {"patch_test": 6, "taylor_bar": 2, "taylor_bar_slides": 2}
SMOKE_RESOLUTION = 4


def test_presets_are_found():
    assert NAMES, "no presets in presets/"
    assert {"twisting_column", "low_dispersion_cube", "patch_test"} <= set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_header(name):
    doc = presets.load(name).doc
    first, _, rest = doc.partition("\n")
    assert first.strip() and first.rstrip().endswith("."), f"{name}: one-line description"
    assert len(first) <= 100, f"{name}: description line too long ({len(first)})"
    for key in ("Purpose", "Expected", "Reference"):
        assert re.search(rf"^{key}:", rest, re.M), f"{name}: header lacks '{key}:'"


@pytest.mark.parametrize("name", NAMES)
def test_standard_parameters(name):
    pr = presets.load(name)
    ps = pr.params
    prefixes = [n[: -len(".model")] for n in ps.names() if n.endswith("material.model")]
    assert prefixes, f"{name}: no material.model parameter"
    expected = dict(STANDARD)
    for prefix in prefixes:
        expected.update({f"{prefix}.{k}": v for k, v in MATERIAL.items()})
    for pname, (kind, unit) in expected.items():
        assert pname in ps, f"{name}: lacks parameter {pname}"
        p = ps[pname]
        assert p.kind == kind, f"{name}: {pname} is {p.kind}, expected {kind}"
        assert p.unit == unit, f"{name}: {pname} unit {p.unit!r}, expected {unit!r}"
        assert p.help.strip(), f"{name}: {pname} has no help"
    assert ps["resolution"].lo is not None and ps["resolution"].lo >= 2
    assert ps["frames"].lo is not None and ps["frames"].lo >= 2
    assert ps["t_end"].lo == 0.0 and ps["t_end"].lo_open
    for prefix in prefixes:
        assert MODELS <= set(ps[f"{prefix}.model"].choices)
    P = pr.resolve()  # the defaults are valid
    assert P["t_end"] > 0 and P["frames"] >= 2
    for p in ps:
        assert p.help.strip(), f"{name}: {p.name} has no help"


def _prescribed_motion(scene):
    """Whether a boundary condition prescribes a non-zero velocity (it may do work)."""
    for bc in scene.boundaries:
        if isinstance(bc, Velocity) and np.any(np.asarray(bc.value, float) != 0.0):
            return True
    return False


@pytest.mark.parametrize("name", NAMES)
def test_smoke_run(name):
    pr = presets.load(name)
    res = RESOLUTION.get(name, max(pr.params["resolution"].lo, SMOKE_RESOLUTION))
    P = pr.resolve({"resolution": res})
    scene = pr.build(P)
    sim = Simulation(scene)
    dt = sim.stable_dt()
    assert np.isfinite(dt) and dt > 0
    t_end = 5 * dt
    P = pr.resolve({"resolution": res, "t_end": t_end})
    assert P["t_end"] == t_end
    B0 = O.ballistic_energy(sim)
    assert np.isfinite(B0)
    sim.run(t_end)
    assert sim.t == pytest.approx(t_end, rel=1e-9)
    assert 5 <= sim.step_count <= 50
    assert np.all(np.isfinite(sim.U))
    assert np.all(sim.J > 0)
    fr = O.frame(sim)
    for key, value in fr.items():
        assert np.all(np.isfinite(value)), f"{name}: non-finite {key}"
    uncracked = sim.fracture is not None and not sim.crack.any()
    may_be_nan = getattr(pr.module, "MAY_BE_NAN", ())
    for pname, fn in (scene.probes or {}).items():
        val = fn(sim)
        # crack probes (angle, start position, ...) are nan until a crack exists; a preset
        # names the probes that are nan by definition at some times (MAY_BE_NAN)
        ok = np.isfinite(val) or (np.isnan(val) and (uncracked or pname in may_be_nan))
        assert ok, f"{name}: probe {pname} = {val}"
    B, W = O.ballistic_energy(sim), O.external_work(sim)
    assert np.isfinite(B) and np.isfinite(W)
    if not _prescribed_motion(scene):
        tol = 1e-9 * max(B0, abs(W)) + 1e-300
        assert B <= B0 + W + tol, f"{name}: ballistic energy grew: {B0!r} -> {B!r}, W = {W!r}"


@pytest.mark.parametrize("res", [4, 5, 6, 8, 12])
@pytest.mark.parametrize("dim", [2, 3])
def test_patch_test_is_in_equilibrium(res, dim):
    """The patch test's 'Expected': |v| / (|P| dt / (rho dx)) below 1e-9 (a few steps)."""
    from solver.materials import first_piola_py

    pr = presets.load("patch_test")
    P = pr.resolve({"resolution": res, "dim": dim})
    sim = Simulation(pr.build(P))
    dt = sim.stable_dt()
    sim.run(5 * dt)
    F0 = np.eye(3)
    F0[0, 0] += P["strain_xx"]
    F0[1, 1] += P["strain_yy"]
    F0[0, 1] += P["shear_xy"]
    scale = np.abs(first_piola_py(sim.material, F0)).max() * dt / (sim.material.rho * sim.ref.dx)
    assert np.abs(sim.v).max() / scale < 1e-9


def test_free_face_closure_is_a_parameter_that_switches_it_off():
    """``free_face_closure=false`` builds the body with the kernel's pair vectors (no CFL
    scaling, no closure solve: the escape for very large 3-D bodies, whose one-off closure
    set-up grows steeply); the default closes the free faces (a stiffer operator at edges,
    so ``dt_scale`` < 1)."""
    from solver import presets
    from solver.simulation import Simulation

    pr = presets.load("spinning_cube")
    on = Simulation(pr.build(pr.resolve({"resolution": 4})))
    off = Simulation(pr.build(pr.resolve({"resolution": 4, "free_face_closure": False})))
    assert on.ref.dt_scale < 0.9 and off.ref.dt_scale == 1.0, (on.ref.dt_scale, off.ref.dt_scale)
    assert not np.allclose(on.ref.volume, off.ref.volume)
