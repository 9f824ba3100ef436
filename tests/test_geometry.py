"""Bodies from surface meshes (`solver.geometry`) and the ``mesh_body`` preset.

* a sphere's particle set: its volume converges to the mesh's enclosed volume, the
  outward normals and distances of the particles near the surface match the sphere's;
* the same surface written as STL, OBJ and VTP gives the same particles;
* every refusal (missing, unreadable, open, non-manifold, too coarse) exits with status 2
  through the command line with a one-line message naming the parameter;
* the ``mesh_body`` preset runs a few steps with its momenta and energy as its header says.
"""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv  # a dependency: a missing pyvista must fail, not skip

from solver import observers as O
from solver import presets
from solver.cli import run_cli
from solver.geometry import MeshError, mesh_particles, read_surface
from solver.simulation import Simulation

R = 0.5


@pytest.fixture(scope="module")
def sphere_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("mesh") / "sphere.stl"
    pv.Sphere(radius=R, theta_resolution=64, phi_resolution=64).save(path)
    return path


def test_sphere_volume_converges(sphere_file):
    surf = read_surface(sphere_file)
    errs = []
    for n in (4, 8, 16):  # particles across the radius
        body = mesh_particles(surf, R / n)
        errs.append(abs(body.volume.sum() / body.mesh_volume - 1.0))
    # measured: 4.7e-2, 1.7e-2, 8.0e-3 (cut cells along the surface: first order with
    # cancellation)
    assert errs[2] < errs[1] < errs[0], errs
    assert errs[2] < 0.01, errs
    assert body.mesh_volume == pytest.approx(4 / 3 * np.pi * R**3, rel=3e-3)  # faceting


def test_sphere_normals_and_distances(sphere_file):
    body = mesh_particles(read_surface(sphere_file), R / 8, h_factor=1.3)
    r = np.linalg.norm(body.X, axis=1)
    radial = body.X / r[:, None]
    near = body.near
    assert near.any() and not near.all()
    np.testing.assert_array_equal(near, body.distance < 2 * 1.3 * body.dx)
    # the nearest facet's normal is the radial direction to within the facet angle (~3 deg)
    cos = np.sum(body.normal[near] * radial[near], axis=1)
    assert cos.min() > 0.995, cos.min()
    np.testing.assert_allclose(body.distance, R - r, atol=2e-3 * R)
    assert np.all(body.distance > 0.0)


@pytest.mark.parametrize("ext", ["obj", "vtp"])
def test_formats_give_the_same_particles(sphere_file, tmp_path, ext):
    ref = mesh_particles(read_surface(sphere_file), R / 4)
    path = tmp_path / f"sphere.{ext}"
    pv.read(sphere_file).save(path)
    other = mesh_particles(read_surface(path), R / 4)
    np.testing.assert_allclose(other.X, ref.X, atol=1e-6)


def test_relaxed_particles_stay_inside_and_keep_the_volume(sphere_file):
    surf = read_surface(sphere_file)
    body = mesh_particles(surf, R / 4, relax=10)
    assert body.volume.sum() == pytest.approx(body.mesh_volume, rel=1e-12)
    assert np.all(np.linalg.norm(body.X, axis=1) < R)
    lattice = mesh_particles(surf, R / 4)
    assert body.n == lattice.n and np.abs(body.X - lattice.X).max() > 1e-3 * body.dx


def _bad_meshes(d):
    (d / "garbage.stl").write_text("this is not a mesh\n")
    (d / "garbage.vtp").write_text("<not xml\n")
    s = pv.Sphere(radius=R, theta_resolution=16, phi_resolution=16).triangulate().clean()
    s.remove_cells(np.arange(3)).save(d / "open.stl")
    f = s.faces.reshape(-1, 4)
    pts = np.vstack([s.points, [[0.0, 0.0, 3 * R]]])
    fin = [3, f[0, 1], f[0, 2], len(pts) - 1]  # a third face on one edge
    pv.PolyData(pts, np.hstack([s.faces, fin])).save(d / "nonmanifold.stl")
    pv.Sphere(radius=R).save(d / "sphere.stl")


BAD = {
    "missing.stl": ("mesh", "not an existing file"),
    "garbage.stl": ("mesh", "cannot be read"),
    "garbage.vtp": ("mesh", "cannot be read"),
    "open.stl": ("mesh", "is not closed"),
    "nonmanifold.stl": ("mesh", "is not manifold"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_meshes_exit_2_naming_the_parameter(tmp_path, capsys, name):
    _bad_meshes(tmp_path)
    param, problem = BAD[name]
    status = run_cli(["check", "mesh_body", "--set", f"mesh={tmp_path / name}"])
    err = capsys.readouterr().err.strip()
    assert status == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("error: "), err
    assert f"parameter '{param}'" in err and name in err and problem in err, err
    assert "allowed:" in err


def test_mesh_too_small_for_the_resolution(tmp_path):
    _bad_meshes(tmp_path)
    surf = read_surface(tmp_path / "sphere.stl")
    with pytest.raises(MeshError, match="parameter 'resolution'.*particles inside") as e:
        mesh_particles(surf, 0.6)  # a 1 m sphere at 0.6 m spacing
    assert e.value.name == "resolution"


def test_thin_part_is_refused(tmp_path):
    # a 1 x 1 x 0.1 m plate at dx = 0.1: one layer of cell centres, a planar stencil
    path = tmp_path / "plate.stl"
    pv.Box(bounds=(0, 1, 0, 1, 0.0, 0.1)).triangulate().save(path)
    with pytest.raises(MeshError, match="parameter .resolution.*not spanning 3-D"):
        mesh_particles(read_surface(path), 0.1)


def test_mesh_body_preset_runs_and_conserves_momenta():
    pr = presets.load("mesh_body")
    P = pr.resolve({"resolution": 4})
    sim = Simulation(pr.build(P))
    assert sim.n > 100
    p0, L0, B0 = O.linear_momentum(sim), O.angular_momentum(sim), O.ballistic_energy(sim)
    M = P["material.density"] * sim.volume.sum()
    np.testing.assert_allclose(p0, [M * P["velocity"], 0, 0], atol=1e-12 * M)
    for _ in range(5):
        sim.step()
    np.testing.assert_allclose(O.linear_momentum(sim), p0, atol=1e-11 * np.abs(p0).max())
    np.testing.assert_allclose(O.angular_momentum(sim), L0, atol=1e-10 * np.abs(L0).max())
    assert O.ballistic_energy(sim) <= B0 * (1 + 1e-12)
    probes = pr.module.PROBES
    assert set(probes) == {"angular_momentum_z", "linear_momentum_x", "radial_stretch"}
    assert abs(probes["radial_stretch"](sim)) < 1e-3


def test_workbench_takes_a_mesh_path(tmp_path, sphere_file):
    from app.controller import EditRefused, RunController

    c = RunController("mesh_body", {"resolution": 4, "t_end": 1e-3, "frames": 3},
                      export_dir=tmp_path / "exports").ready(120)
    try:
        spec = {d["name"]: d for d in c.param_specs()}["mesh"]
        assert spec["kind"] == "str" and spec["value"] == "data/torus.stl"
        n_torus = c.status()["particles"]
        c.set_param("mesh", str(sphere_file))
        c.reset().result(120)
        n_sphere = c.status()["particles"]
        assert n_sphere != n_torus and n_sphere == mesh_particles(read_surface(sphere_file),
                                                                  2 * R / 4).n
        c.set_param("mesh", str(tmp_path / "missing.stl"))
        with pytest.raises(EditRefused, match="parameter 'mesh'.*not an existing file"):
            c.reset().result(120)
        assert c.status()["particles"] == n_sphere  # the previous run is kept
    finally:
        c.close()
