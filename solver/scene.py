"""Declarative scene description: particles, material, boundary conditions, initial state.

A preset builds a `Scene`; `solver.simulation.Simulation` lowers it to arrays and kernels.
Regions are chosen geometrically by callables ``X (N,3) -> bool mask``; time dependence is
a `TimeFunction`. The boundary-condition records (`Traction`, `Velocity`, `Symmetry`,
`SkewSymmetry`, `RigidWall`, `BodyForce`) are defined with their kinds in `solver.boundary`
and re-exported here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

# the boundary-condition records live with their kinds (solver/boundary/); presets import
# them from here
from solver.boundary import (  # noqa: E402
    BodyForce,
    RigidWall,
    SkewSymmetry,
    Symmetry,
    TimeFunction,
    Traction,
    Velocity,
)
from solver.boundary.base import Region  # noqa: E402
from solver.errors import SceneError  # noqa: E402

__all__ = ["BodyForce", "Fracture", "PrescribedCrack", "Region", "RigidWall", "Scene",
           "SkewSymmetry", "Stabilisation", "Symmetry", "TimeFunction", "Traction", "Velocity",
           "region_all", "region_band", "region_box", "validate"]


@dataclass
class Stabilisation:
    """Stabilisation options.

    kind : 'upwind' (acoustic Riemann, default) or 'none'
    reconstruction : linear reconstruction of velocities at pair midpoints (second order)
    limiter : Barth–Jespersen limiter on the reconstruction (shocks, impact)
    j_dissipation : the ``J``/pressure dissipation for near incompressibility. Experimental:
        it smooths the pressure (swinging cube, nu = 0.499: smoothness 0.04 against 0.19)
        but lets the carried ``J`` drift from ``det F`` (twisting column, nu = 0.45, 1/dx = 4:
        ``|J - det F|`` reached 2.7 and the column collapsed at t = 0.18 s), so it is off by
        default; see ``bench stability``
    spatial_normal : upwind normal from the current cofactor; None = automatic (on for
        finite-strain materials, off for small-strain ones: `solver.materials.is_small_strain`)
    scale : multiplier of the upwind dissipation (1 = the acoustic Riemann value)
    """

    kind: str = "upwind"
    reconstruction: bool = True
    limiter: bool = False
    j_dissipation: bool = False
    spatial_normal: bool | None = None
    scale: float = 1.0


@dataclass
class PrescribedCrack:
    """A crack driven open along a line at a chosen speed (the slides' transonic and
    intersonic teaching case): particles within ``dx/2`` of the segment from ``start``
    along ``direction`` (length ``length``) are cracked, with reference crack normal
    ``normal``, when the front ``start + V (t − t_start) direction`` passes them. No
    stress criterion is used for them. In 2-D the pairs crossing the segment are cut as
    the front passes and the faces are released by the waves (a line between two particle
    rows gives two alike faces; `solver.fracture.crack.open_path`); in 3-D each particle
    gets the jump state of a stress-driven crack.
    """

    start: Sequence[float]
    direction: Sequence[float]
    speed: float
    length: float
    normal: Sequence[float]
    t_start: float = 0.0


@dataclass
class Fracture:
    """Dynamic fracture by crack insertion (method.md §7; `solver.fracture`).

    A particle cracks when its maximum principal Cauchy stress reaches the strength
    ``sigma_max`` and, with ``fracture_energy`` ``G_f > 0``, the energy-release estimate
    ``G ≈ π (Δx/2) σ1² / E'`` of a crack tip resolved by one particle reaches ``G_f`` (so
    the critical tip stress grows like ``Δx^-1/2``, as the singular field does, and
    propagation does not hinge on the spacing). The crack runs between the particle and
    its mate across it and only pairs are cut, both faces alike (with ``cohesive`` the
    opening then pays ``G_f`` times the share of crack area ``Δx^(d-1)``); with
    ``fracture_energy > 0`` and ``cohesive`` off, the particle gets the traction-free jump
    state instead, whose release pays ``G_f Δx^(d-1)`` and whose rest becomes the face's
    velocity jump (`solver.fracture`). ``sigma_max`` and ``fracture_energy`` may be edited
    while a run is paused between two steps.

    Parameters
    ----------
    sigma_max : strength, Pa (``inf``: no stress-driven insertion, e.g. a prescribed crack).
    fracture_energy : ``G_f`` (J m-2); 0 = strength criterion only.
    precracks : 2-D segments ``((x0, y0), (x1, y1))`` (m): pairs crossing them are cut at
        the start (notches and initial cracks); no particle is flagged for them.
    region : where insertion is allowed (default: every particle without a prescribed
        velocity).
    origin : reference point (m) the crack-tip observers measure from (a notch tip);
        default the first precrack's end.
    reference_direction : direction (reference) crack angles are measured from.
    prescribed : an optional `PrescribedCrack`.
    face_extent : half-size, in ``Δx``, of the square (cube) of the crack plane a particle's
        crack covers; 0.75 makes neighbouring crack faces overlap so no pair bridges a gap.
    tip_tracking : 2-D: a crack grows from its tip along the cracking particle's plane (the
        crack is a polyline of any direction), instead of a plane through each cracked
        particle (which snaps paths to the lattice's 0/45/90 degrees).
    cohesive : the part of ``G_f Δx^(d-1)`` an insertion's release does not cover is owed
        and paid from the opening of the new crack faces, held by a traction of at most the
        critical stress (`solver.fracture.pay_cohesive_debts`): the dissipated energy then
        approaches ``G_f`` times the crack area. Off: only the release is dissipated.
    """

    sigma_max: float
    fracture_energy: float = 0.0
    precracks: Sequence = ()
    region: Region | None = None
    origin: Sequence[float] | None = None
    reference_direction: Sequence[float] = (1.0, 0.0, 0.0)
    prescribed: PrescribedCrack | None = None
    face_extent: float = 0.75
    tip_tracking: bool = True
    cohesive: bool = False
    name: str = "fracture"


@dataclass
class Scene:
    """Everything needed to build a simulation.

    Parameters
    ----------
    X : (N, 3) reference positions (m); z = 0 in 2-D.
    volume : (N,) reference volumes (m³, or m² per unit thickness in 2-D).
    dx : particle spacing (m), sets ``h = h_factor · dx``.
    dim : 2 (plane strain) or 3.
    material : a record from `solver.materials`.
    boundaries : list of `Traction`, `Velocity`, `Symmetry`, `SkewSymmetry`, `RigidWall`,
        `BodyForce`.
    initial_velocity : callable ``X -> (N,3)`` or array, default zero.
    initial_displacement : callable ``X -> (N,3)`` or array, default zero. ``F`` then starts
        as the discrete gradient of ``x`` (so the involution ``F = F̂`` holds exactly).
    initial_F : optional callable ``X -> (N,3,3)`` overriding that.
    body : (N,) int body index, default 0.
    probes : name -> callable(sim) -> float, scalar series a preset wants recorded.
    fracture : optional `Fracture`; absent, the scene carries no crack state and pays
        nothing for it.
    close_faces : the summation-by-parts closure of free faces on lattice bodies
        (`solver.boundary.faces`, issue 13; not with fracture); False keeps the kernel's pair
        vectors (first order in stress at free surfaces, a cheaper set-up and step).
    surface_area : optional (N, 3) outward area vectors ``A_a = N_a dS_a`` (m², or m per
        unit thickness in 2-D) of the particles that lie on the body's surface, zero
        elsewhere: closes the free surface of an irregular (off-lattice) set
        (`solver.reference.consistent_pair_vectors`; second order on a curved surface).
    """

    X: np.ndarray
    volume: np.ndarray
    dx: float
    dim: int
    material: object
    boundaries: list = field(default_factory=list)
    initial_velocity: Callable | np.ndarray | None = None
    initial_displacement: Callable | np.ndarray | None = None
    initial_F: Callable | None = None
    h_factor: float = 1.3
    cfl: float = 0.3
    stabilisation: Stabilisation = field(default_factory=Stabilisation)
    angular_projection: bool = True
    integrator: str = "rk2"
    body: np.ndarray | None = None
    probes: dict = field(default_factory=dict)
    name: str = "scene"
    fracture: Fracture | None = None
    close_faces: bool = True
    surface_area: np.ndarray | None = None


def region_all(X):
    """Every particle."""
    return np.ones(X.shape[0], bool)


def region_box(lo, hi):
    """Particles with ``lo <= X <= hi`` component-wise (use ±inf for open sides)."""
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)

    def sel(X):
        d = len(lo)
        return np.all((X[:, :d] >= lo) & (X[:, :d] <= hi), axis=1)

    return sel


def region_band(point, normal, width):
    """Particles within ``width`` inside a plane (``0 <= (p − X)·n <= width``, n outward)."""
    p0 = np.asarray(point, float)
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)

    def sel(X):
        d = (p0[: len(n)] - X[:, : len(n)]) @ n
        return (d >= -1e-12) & (d <= width)

    return sel


def validate(scene: Scene) -> None:
    """Refuse a scene that cannot be built (`solver.errors.SceneError`, naming the
    parameter, the value and what is allowed)."""
    from solver import materials as M  # numba-compiled models: only when a scene is built
    from solver.integrator import INTEGRATORS

    def bad(name, value, allowed):
        raise SceneError(f"parameter '{name}': value {value!r} is not allowed; allowed: {allowed}")

    if scene.dim not in (2, 3):
        bad("dim", scene.dim, "2 or 3")
    if not (math.isfinite(scene.cfl) and 0 < scene.cfl <= 1.0):
        bad("cfl", scene.cfl, "0 < value <= 1")
    if not (math.isfinite(scene.h_factor) and 1.0 <= scene.h_factor <= 2.5):
        bad("h_factor", scene.h_factor, "1.0 <= value <= 2.5")
    if not (math.isfinite(scene.dx) and scene.dx > 0):
        bad("dx", scene.dx, "value > 0")
    if scene.integrator not in INTEGRATORS and scene.integrator != "auto":
        bad("integrator", scene.integrator, "'rk2', 'verlet', 'auto' or 'euler'")
    if scene.stabilisation.kind not in ("upwind", "none"):
        bad("stabilisation.kind", scene.stabilisation.kind, "'upwind' or 'none'")
    if not M.is_material(scene.material):
        bad("material", scene.material, "a record from solver.materials")
    X = np.asarray(scene.X)
    if X.ndim != 2 or X.shape[1] != 3 or X.shape[0] < 2:
        bad("X", X.shape, "an (N, 3) array with N >= 2")
    if not np.all(np.isfinite(X)):
        bad("X", "non-finite", "finite positions")
