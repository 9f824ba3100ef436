"""Mesh body: a free elastic body read from a surface mesh, spinning and drifting.

Purpose: run a body of the user's own shape. The closed surface mesh `mesh` (STL, OBJ, PLY,
VTK, VTP; default the shipped torus, presets/data/torus.stl, R = 0.3 m, r = 0.1 m, written
by presets/data/make_meshes.py) is filled with particles at lattice cell centres
(`solver.geometry.mesh_particles`; `relax` > 0 relaxes them, and the irregular set gets
consistent pair vectors and volumes; `surface` = mesh adds particles on the mesh with the
triangles' area vectors, so the closure closes the real surface). The
free body starts with v0 = velocity e_x + spin_rate e_z x (X - X_c), X_c the particles'
centroid, and no stress; rubber (neo-Hookean).
Expected: linear momentum constant to round-off (M velocity e_x); angular momentum constant
to about 1e-10 relative with the angular projection; ballistic energy decaying (the upwind
dissipation; 100 steps at resolution 4: -1.8e-4, with single-step rises of about 1e-8 of it,
RK2's known effect on a free spinning body, docs/benchmarks.md); the body breathing
radially under the centrifugal load (mean distance from the spin axis oscillating above its
reference value, by about rho w^2 R^2 / E).
A missing, unreadable, open or non-manifold mesh, or one too small for the resolution, is
refused with a message naming the parameter (exit status 2).
Reference: ../shared/reference/benchmarks.md section 4 (the spinning cube, same checks);
Lee et al., CMAME 343 (2019); Baerentzen & Aanaes, IEEE TVCG 11 (2005) (signed distance).
"""

from pathlib import Path

import numpy as np

from solver import observers as O
from solver.geometry import MeshError, mesh_particles, read_surface
from solver.params import Param
from solver.presets import material_from, material_parameters, scene_options, standard_parameters
from solver.scene import Scene

HERE = Path(__file__).resolve().parent

PARAMETERS = standard_parameters(
    resolution=8, resolution_help="particles across the mesh's thinnest bounding-box extent "
    "(that extent / dx)", t_end=0.02, frames=21, angular_projection=True,
) + material_parameters(model="neo_hookean", density=1100.0, youngs_modulus=17e6,
                        poisson_ratio=0.45) + [
    Param("mesh", "data/torus.stl", "str", "",
          "closed surface mesh file (STL, OBJ, PLY, VTK, VTP), m; a relative path is looked up "
          "in the working directory, then in presets/"),
    Param("relax", 0, "int", "", "relaxation iterations of the lattice (0: cell-centred "
          "lattice, volumes dx^3; > 0: relaxed, then consistent pair vectors and volumes, "
          "solver.reference)", lo=0, hi=500),
    Param("surface", "lattice", "choice", "", "lattice: cell centres inside the mesh, the "
          "staircase closed by the lattice face closure (first order at the surface); "
          "mesh: cell centres more than 0.3 dx inside plus particles on the remeshed mesh's "
          "vertices with the triangles' area vectors, closed by consistent pair vectors "
          "(converges on a curved surface; a sparse solve at set-up, seconds to minutes; "
          "not with relax)", choices=("lattice", "mesh")),
    Param("spin_rate", 20.0, "float", "rad s-1", "initial angular velocity about Z through the "
          "centroid", lo=-1000.0, hi=1000.0),
    Param("velocity", 1.0, "float", "m s-1", "initial uniform velocity along X",
          lo=-1000.0, hi=1000.0),
]


def mesh_path(value):
    """The mesh file a ``mesh`` value names (working directory first, then presets/)."""
    p = Path(value).expanduser()
    if not p.is_absolute() and not p.exists() and (HERE / p).exists():
        return HERE / p
    return p


def body(P):
    """The `solver.geometry.MeshBody` of resolved parameters ``P``."""
    surface = read_surface(mesh_path(P["mesh"]), "mesh")
    b = surface.bounds
    thinnest = min(b[1] - b[0], b[3] - b[2], b[5] - b[4])
    if not thinnest > 0.0:
        raise MeshError(f"parameter 'mesh': value {P['mesh']!r} is flat (bounds {tuple(b)}); "
                        "allowed: a mesh enclosing a volume", name="mesh", value=P["mesh"])
    return mesh_particles(surface, thinnest / P["resolution"], h_factor=P["h_factor"],
                          relax=P["relax"], layer=P["surface"] == "mesh")


def build(P):
    mb = body(P)
    Xc = np.average(mb.X, axis=0, weights=mb.volume)
    w, u = P["spin_rate"], P["velocity"]

    def v0(X):
        r = X - Xc
        return np.stack([u - w * r[:, 1], w * r[:, 0], np.zeros(len(X))], axis=1)

    return Scene(mb.X, mb.volume, mb.dx, 3, material_from(P), [], initial_velocity=v0,
                 surface_area=mb.area, **scene_options(P))


def angular_momentum_z(sim):
    """``L_z`` about the origin (kg m² s-1)."""
    return float(O.angular_momentum(sim)[2])


def linear_momentum_x(sim):
    """``p_x`` (kg m s-1)."""
    return float(O.linear_momentum(sim)[0])


def radial_stretch(sim):
    """Mean distance of the particles from the spin axis (through the current centroid,
    along Z) over its reference value, minus one: the centrifugal breathing."""
    x, X = sim.x, sim.ref.X
    r = np.hypot(*(x[:, :2] - x[:, :2].mean(axis=0)).T)
    R = np.hypot(*(X[:, :2] - X[:, :2].mean(axis=0)).T)
    return float(r.mean() / R.mean() - 1.0)


PROBES = {"angular_momentum_z": angular_momentum_z, "linear_momentum_x": linear_momentum_x,
          "radial_stretch": radial_stretch}


if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
