"""Bodies from closed surface meshes: particles, volumes and boundary information.

A user brings a shape as a closed, manifold, triangulated surface (STL, OBJ, PLY, VTK/VTP,
anything `pyvista.read` understands). `read_surface` reads and checks it; `mesh_particles`
fills it with particles at the **cell centres** of a lattice of spacing ``Δx`` (the layout of
`solver.reference.box_particles`, ``Ω_a = Δx³``): a centre is kept when its signed distance
to the surface is negative,

    d(X) = ± min_{y ∈ S} |X − y|,   (− inside),

computed by VTK's implicit poly-data distance on the surface after its face normals were
oriented outward (``auto_orient_normals``). The particle set's volume ``N Δx³`` converges
to the enclosed volume at first order in ``Δx`` (the cut cells along the surface), with
errors that partly cancel (``tests/test_geometry.py`` measures it).

For a boundary treatment, `MeshBody` also carries, per particle, the distance to the
surface, the nearest face and its outward unit normal, and the flag ``near`` of the
particles within ``2h`` of the surface (``h = h_factor Δx``): the particles whose kernel
support is cut by the surface.

With ``layer=True`` the body's surface is the mesh itself: the mesh is remeshed to
vertices about ``Δx`` apart (`surface_layer`), the vertices become particles with the
outward area vectors ``A_a`` of their triangles (a third of each, then the least-norm
correction that makes the surface quadrature exact for cubics), the lattice keeps the cell
centres more than ``gap Δx`` inside, and ``MeshBody.area`` goes to
``Scene(surface_area=...)``: `solver.reference.build_reference` then closes the real
surface, ``Σ_b C_ab = −A_a`` (second order on a curved surface, docs/benchmarks.md).

Optionally (``relax > 0``) the lattice is relaxed towards a boundary-conforming,
irregular set (`relax_particles`); the volumes are then ``Δx³`` scaled to the enclosed
volume, and `solver.reference.build_reference` makes volumes and pair vectors of the
irregular set consistent (`solver.reference.consistent_pair_vectors`). This module does not
import `solver.reference` (which re-exports it).

Bad input raises `MeshError` (a `solver.params.ParameterError`: the command line maps it to
exit status 2) naming the parameter that gave the mesh or the resolution, the value and
what is allowed: a missing or unreadable file, an empty, open or non-manifold surface, or a
mesh too small for the spacing.

Reference: VTK ``vtkImplicitPolyDataDistance`` (signed distance from the closest point and
the angle-weighted pseudo-normal); Bærentzen & Aanæs, IEEE TVCG 11 (2005) for signed
distances to triangle meshes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from solver.params import ParameterError

__all__ = ["MeshBody", "MeshError", "mesh_particles", "read_surface", "relax_particles",
           "surface_band", "surface_layer"]

#: Fewest particles a mesh body may have (a corrected gradient needs a full stencil).
MIN_PARTICLES = 8


class MeshError(ParameterError):
    """A surface mesh that cannot become a body (names the parameter, value, what is allowed)."""


def _error(param, value, problem, allowed):
    return MeshError(f"parameter {param!r}: value {str(value)!r} {problem}; allowed: {allowed}",
                     name=param, value=value, allowed=allowed)


def read_surface(path, param="mesh"):
    """Read a closed surface mesh and check that it encloses a volume.

    Parameters
    ----------
    path : str or path-like
        STL, OBJ, PLY, VTK, VTP, ... (anything `pyvista.read` reads); volume meshes are
        reduced to their outer surface.
    param : str
        Name of the parameter that gave ``path`` (for the error messages).

    Returns
    -------
    pyvista.PolyData
        Triangulated, cleaned (duplicate points merged) surface whose cell normals (array
        ``"Normals"``) point outward.

    Raises
    ------
    MeshError
        The file is missing or unreadable, or the surface is empty, not closed (open
        edges) or not manifold (an edge shared by more than two faces).
    """
    import pyvista as pv

    allowed = "a closed, manifold surface mesh file (STL, OBJ, PLY, VTK, VTP)"
    p = Path(str(path)).expanduser()
    if not p.is_file():
        raise _error(param, path, "is not an existing file", allowed)
    mesh, why = _quiet_read(p)
    if why is None and isinstance(mesh, pv.MultiBlock):
        mesh = mesh.combine()
    if why is None and (mesh is None or mesh.n_cells == 0):
        why = "no cells"
    if why is not None:
        raise _error(param, path, f"cannot be read as a surface mesh ({why})", allowed)
    surf = mesh.extract_surface(algorithm="dataset_surface").triangulate().clean()
    if surf.n_cells == 0 or not np.all(np.isfinite(surf.points)):
        raise _error(param, path, "holds no surface faces with finite points", allowed)
    edges = dict(boundary_edges=False, non_manifold_edges=False, feature_edges=False,
                 manifold_edges=False)
    n_nonmanifold = surf.extract_feature_edges(**dict(edges, non_manifold_edges=True)).n_cells
    if n_nonmanifold:
        raise _error(param, path, f"is not manifold ({n_nonmanifold} edges shared by more "
                     "than two faces)", allowed)
    n_open = surf.extract_feature_edges(**dict(edges, boundary_edges=True)).n_cells
    if n_open:
        raise _error(param, path, f"is not closed ({n_open} open edges)", allowed)
    surf = surf.compute_normals(cell_normals=True, point_normals=False,
                                consistent_normals=True, auto_orient_normals=True)
    if not surf.volume > 0.0:
        raise _error(param, path, "encloses no volume", allowed)
    return surf


def _quiet_read(path):
    """``pyvista.read`` without VTK's multi-line reports on stderr: returns ``(mesh, None)``
    or ``(None, the first line of what went wrong)`` (the command line prints one line)."""
    import logging
    import warnings

    import pyvista as pv

    previous = logging.root.manager.disable
    logging.disable(logging.CRITICAL)  # pyvista forwards VTK's output window to logging
    try:
        with warnings.catch_warnings(record=True) as caught, pv.vtk_verbosity("off"):
            warnings.simplefilter("always")
            try:
                mesh = pv.read(path)
            except Exception as e:  # VTK and pyvista raise several kinds; all mean one thing here
                return None, f"{type(e).__name__}: {str(e).strip().splitlines()[0]}"
    finally:
        logging.disable(previous)
    if mesh is None or getattr(mesh, "n_cells", 0) == 0:
        msgs = [str(w.message).strip().splitlines()[0] for w in caught]
        return None, msgs[0] if msgs else "no cells"
    return mesh, None


@dataclass
class MeshBody:
    """Particles filling a closed surface, with what a boundary treatment needs.

    Attributes
    ----------
    X : (N, 3) float64
        Reference positions (m).
    volume : (N,) float64
        Reference volumes (m³); ``Δx³`` each on the lattice.
    dx : float
        Spacing (m).
    distance : (N,) float64
        Distance from each particle to the surface (m, positive: the particles are inside).
    face : (N,) int64
        Index of the nearest surface face (a cell of ``surface``).
    normal : (N, 3) float64
        Outward unit normal of that face.
    near : (N,) bool
        ``distance < 2 h`` (``h = h_factor Δx``): the kernel support is cut by the surface.
    surface : pyvista.PolyData
        The checked surface (`read_surface`); with a surface layer, the remeshed one whose
        vertices are the surface particles (`surface_layer`).
    mesh_volume : float
        The volume the surface encloses (m³).
    area : (N, 3) float64 or None
        With a surface layer: the outward area vectors ``A_a`` of the particles on the
        surface (m², zero inside; `surface_layer`), for ``Scene(surface_area=...)``.
    """

    X: np.ndarray
    volume: np.ndarray
    dx: float
    distance: np.ndarray
    face: np.ndarray
    normal: np.ndarray
    near: np.ndarray
    surface: object
    mesh_volume: float
    area: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.X.shape[0]


def signed_distance(surface, X):
    """Signed distance (m, negative inside) of points ``X`` (N,3) to a checked surface."""
    import pyvista as pv

    pts = pv.PolyData(np.ascontiguousarray(X, dtype=np.float64))
    return np.asarray(pts.compute_implicit_distance(surface)["implicit_distance"], float)


def nearest_faces(surface, X):
    """Nearest face index (N,) and its outward unit normal (N,3) for points ``X`` (N,3)."""
    cells = np.asarray(surface.find_closest_cell(np.ascontiguousarray(X, float)), np.int64)
    cells = np.atleast_1d(cells)
    n = np.asarray(surface.cell_data["Normals"], float)[cells]
    return cells, n / np.linalg.norm(n, axis=1)[:, None]


def surface_layer(surface, dx, param="mesh", resolution_param="resolution", cubic=True):
    """Particles ON a closed surface, about ``Δx`` apart, with their outward area vectors.

    The surface is remeshed so that its vertices are about ``Δx`` apart: triangles with an
    edge longer than ``1.5 Δx`` are split (``subdivide_adaptive``: the polyhedron, hence its
    volume, unchanged); a mesh much finer than ``Δx`` (median edge below ``Δx/2``) is
    decimated first (``decimate``, to about ``2 A_S / (√3/2 Δx²)`` triangles; the volume
    changes by what the decimation moves). The vertices become particles, and vertex ``a``
    gets a third of the area vector of every triangle ``t`` it belongs to,

        A_a = Σ_{t ∋ a} a_t / 3,     a_t = ½ (p1 − p0) × (p2 − p0)   (outward),

    so for the closed polyhedron ``Σ_a A_a = Σ_t a_t = 0`` and, the vertex mean being the
    centroid ``c_t``, ``Σ_a X_a ⊗ A_a = Σ_t c_t ⊗ a_t = ∫_S x ⊗ n dS = V I`` exactly (the
    divergence theorem for the polyhedron; the one-point rule ``∫_t x dS = |a_t| c_t`` is
    exact for linear ``x``): what `solver.reference.build_reference`'s ``surface_area``
    needs. That one-point rule is exact only for linear integrands; with ``cubic`` the area
    vectors get the least-norm correction that makes ``Σ_a A_a f(X_a)`` a divergence
    theorem for cubic ``f`` (`_cubic_area_vectors`), so (G2) can hold on the surface
    particles too (`solver.reference.surface_quadrature_is_cubic`); the correction keeps
    ``Σ A = 0`` and ``Σ X ⊗ A = V I``.

    Parameters
    ----------
    surface : pyvista.PolyData from `read_surface`; dx : float (m)
    param, resolution_param : parameter names for the error messages

    Returns
    -------
    points : (M, 3) float64 (m); area : (M, 3) float64 (m²); remeshed : pyvista.PolyData
    (closed, manifold, its cells the triangles above)

    Raises
    ------
    MeshError
        The remeshed surface is not closed and manifold (a decimation that tore it).
    """
    tri = surface.triangulate()
    edges = tri.extract_all_edges()
    lines = np.asarray(edges.lines).reshape(-1, 3)[:, 1:]
    length = np.linalg.norm(edges.points[lines[:, 0]] - edges.points[lines[:, 1]], axis=1)
    if np.median(length) < 0.5 * dx:
        # far finer than the spacing: fewer triangles, about one vertex per Δx² of surface
        target = 2.0 * tri.area / (0.5 * np.sqrt(3.0) * dx * dx)
        if target < tri.n_cells:
            tri = tri.decimate(1.0 - target / tri.n_cells).triangulate().clean()
    if np.max(length) > 1.5 * dx:
        # split until no edge is longer than 1.5 Δx (then they are about 0.75–1.5 Δx: a
        # bound of Δx would halve an edge of 1.1 Δx into two of 0.55 Δx)
        tri = tri.subdivide_adaptive(max_edge_len=1.5 * dx).clean()
    edges = dict(boundary_edges=False, non_manifold_edges=False, feature_edges=False,
                 manifold_edges=False)
    bad = (tri.extract_feature_edges(**dict(edges, boundary_edges=True)).n_cells
           + tri.extract_feature_edges(**dict(edges, non_manifold_edges=True)).n_cells)
    if bad:
        raise _error(resolution_param, f"dx = {dx:g} m", f"remeshes the surface {param!r} "
                     f"into an open or non-manifold one ({bad} bad edges)",
                     "a spacing nearer the mesh's own edge length")
    P = np.asarray(tri.points, float)
    faces = np.asarray(tri.faces).reshape(-1, 4)[:, 1:]
    a_t = 0.5 * np.cross(P[faces[:, 1]] - P[faces[:, 0]], P[faces[:, 2]] - P[faces[:, 0]])
    c_t = P[faces].mean(axis=1)
    if np.einsum("ti,ti->", a_t, c_t) < 0.0:  # the triangles wind inward: flip them
        a_t = -a_t
    A = np.zeros_like(P)
    for j in range(3):
        np.add.at(A, faces[:, j], a_t / 3.0)
    used = np.zeros(len(P), bool)
    used[faces.ravel()] = True
    if cubic:
        A[used] = _cubic_area_vectors(P[used], A[used])
    return P[used], A[used], tri


def _cubic_area_vectors(X, A):
    """The smallest change ``δ`` of the vertex area vectors ``A`` (M,3) that makes the
    surface quadrature a divergence theorem for cubics: with some volume moments
    ``m_g`` (``|g| ≤ 2``, free),

        Σ_a (A_a + δ_a)_i f(X_a) = Σ_g D_(f,i),g m_g  (= "Σ_a Ω_a ∂_i f(X_a)")

    for every monomial ``f`` of degree ≤ 3 and every ``i`` (``D``: the coefficients of
    ``∂_i f`` in the moments). Degrees 0 and 1 hold already, so ``δ`` keeps ``Σ A = 0`` and
    ``Σ X ⊗ A = V I``. The moments are left free, not set to the polyhedron's: vertices on a
    curved surface (a sphere: ``|X_a| = R``) cannot see the facets, and the volume moments
    the constraints need are those of the body through the vertices. Why: the constraints
    of `solver.reference.consistent_pair_vectors` have a solution only for such a quadrature
    (`solver.reference.surface_quadrature_is_cubic`; degree 2 already without (G2) on the
    surface). Least norm in ``δ`` with ``m`` free: the rows are projected on the
    complement of ``D``'s range, ``δ = (Qᵀ V)⁺ Qᵀ r`` (``V`` the monomials at the vertices,
    centred and scaled)."""
    c = X.mean(axis=0)
    L = np.abs(X - c).max()
    Y = (X - c) / L
    exps = [e for e in np.ndindex(4, 4, 4) if sum(e) <= 3]
    moments = {e: k for k, e in enumerate(x for x in exps if sum(x) <= 2)}
    M = X.shape[0]
    mono = np.stack([Y[:, 0] ** e[0] * Y[:, 1] ** e[1] * Y[:, 2] ** e[2] for e in exps])
    K = np.zeros((3 * len(exps), 3 * M))
    D = np.zeros((3 * len(exps), len(moments)))
    for f, e in enumerate(exps):
        for i in range(3):
            K[3 * f + i, i::3] = mono[f]
            if e[i]:
                D[3 * f + i, moments[tuple(e[j] - (j == i) for j in range(3))]] = e[i]
    scale = np.abs(A).max()
    r = -K @ (A / scale).ravel()
    U, sv, _ = np.linalg.svd(D)
    Q = U[:, int(np.sum(sv > 1e-12 * sv[0])):]
    delta = np.linalg.lstsq(Q.T @ K, Q.T @ r, rcond=None)[0]
    return A + scale * delta.reshape(M, 3)


def mesh_particles(surface, dx, h_factor=1.3, relax=0, origin=None, param="mesh",
                   resolution_param="resolution", layer=False, gap=0.3):
    """Fill a closed surface with particles at lattice cell centres.

    Parameters
    ----------
    surface : pyvista.PolyData or str or path-like
        A surface from `read_surface`, or a file it reads.
    dx : float
        Particle spacing (m).
    h_factor : float
        ``h / Δx`` of the scene (sets the ``near`` band, ``2 h``).
    relax : int
        Relaxation iterations (`relax_particles`); 0 keeps the lattice.
    origin : (3,) float, optional
        A lattice node (cell corner); default the lower corner of the surface's bounds.
    param, resolution_param : str
        Parameter names for the error messages (the mesh, and what set ``dx``).
    layer : bool
        Also put particles ON the surface (`surface_layer`, with their area vectors in
        ``MeshBody.area``) and keep only the cell centres farther than ``gap Δx`` inside;
        the lattice particles keep ``Δx³``, the surface particles share the rest of the
        (remeshed) surface's volume, and `solver.reference.build_reference` makes volumes
        and pair vectors consistent with the closed surface (``Σ_b C_ab = −A_a``). Not with
        ``relax``.
    gap : float
        With ``layer``: the smallest distance, in ``Δx``, of a lattice particle from the
        surface (0.3: the free disc's measured stable layout, docs/benchmarks.md).

    Returns
    -------
    MeshBody

    Raises
    ------
    MeshError
        The mesh encloses fewer than `MIN_PARTICLES` cell centres, or a particle has too
        few neighbours within the kernel support for a corrected gradient (a part of the
        shape thinner than about one spacing).
    """
    if isinstance(surface, (str, Path)):
        surface = read_surface(surface, param)
    dx = float(dx)
    lo = np.array(surface.bounds[0::2], float)
    hi = np.array(surface.bounds[1::2], float)
    o = lo if origin is None else np.asarray(origin, float)
    first = np.floor((lo - o) / dx)
    n = np.ceil((hi - o) / dx).astype(np.int64) - first.astype(np.int64)
    if np.prod(n.astype(float)) > 5e7:
        raise _error(resolution_param, f"dx = {dx:g} m", f"makes a lattice of {int(np.prod(n))} "
                     f"cells over the mesh's bounds {hi - lo} m", "at most 5e7 cells")
    axes = [o[i] + (first[i] + np.arange(n[i]) + 0.5) * dx for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if layer:
        if relax > 0:
            raise _error("relax", relax, "cannot be combined with a surface layer", "0")
        S, area_s, surface = surface_layer(surface, dx, param, resolution_param)
        d = signed_distance(surface, grid)
        X = np.concatenate([grid[d < -gap * dx], S])
    else:
        d = signed_distance(surface, grid)
        X = grid[d < 0.0]
    extent = "x".join(f"{e:.4g}" for e in hi - lo)
    if X.shape[0] < MIN_PARTICLES:
        raise _error(resolution_param, f"dx = {dx:g} m", f"leaves {X.shape[0]} particles inside "
                     f"the mesh (bounds {extent} m)",
                     f"a spacing giving at least {MIN_PARTICLES} particles (a finer resolution)")
    _check_stencils(X, dx, h_factor, resolution_param, extent)
    mesh_volume = float(surface.volume)
    volume = np.full(X.shape[0], dx**3)
    area = None
    if layer:
        m = S.shape[0]
        rest = mesh_volume - (X.shape[0] - m) * dx**3
        if not rest > 0.0:
            raise _error(resolution_param, f"dx = {dx:g} m", "leaves no volume for the surface "
                         "particles", "a finer resolution")
        volume[-m:] = rest / m
        area = np.zeros_like(X)
        area[-m:] = area_s
    if relax > 0:
        # volumes Δx³ scaled to the enclosed volume: solver.reference makes them (and the
        # pair vectors) consistent for the irregular set, keeping their total
        X = relax_particles(X, dx, surface, relax)
        volume *= mesh_volume / volume.sum()
    dist = -signed_distance(surface, X)
    if layer:
        dist[-m:] = 0.0  # on the surface (VTK's distance to the vertices is round-off)
    face, normal = nearest_faces(surface, X)
    near = dist < 2.0 * h_factor * dx
    return MeshBody(X, volume, dx, dist, face, normal, near, surface, mesh_volume, area)


def _check_stencils(X, dx, h_factor, param, extent):
    """Every particle needs neighbours spanning 3-D within the kernel support: the smallest
    eigenvalue of ``Σ_b ΔX ⊗ ΔX / Δx²`` over its neighbours must not vanish (a plane layer,
    a line of particles or a lone one fail)."""
    from scipy.spatial import cKDTree

    from solver.kernels import SUPPORT

    pairs = cKDTree(X).query_pairs(SUPPORT * h_factor * dx, output_type="ndarray")
    d = (X[pairs[:, 1]] - X[pairs[:, 0]]) / dx
    m = np.zeros((X.shape[0], 3, 3))
    outer = np.einsum("ki,kj->kij", d, d)
    np.add.at(m, pairs[:, 0], outer)
    np.add.at(m, pairs[:, 1], outer)
    lam = np.linalg.eigvalsh(m)[:, 0]
    bad = np.flatnonzero(lam < 1e-6)
    if bad.size:
        a = int(bad[0])
        count = int(np.sum(pairs == a))
        raise _error(param, f"dx = {dx:g} m", f"is too coarse for the mesh (bounds {extent} "
                     f"m): the particle at {np.round(X[a], 6).tolist()} has {count} "
                     "neighbours, not spanning 3-D",
                     "a finer resolution (every part of the shape several spacings thick)")


def relax_particles(X, dx, surface, iterations, step=0.05):
    """Move particles to a more uniform, boundary-conforming distribution.

    A few explicit steps of a repulsive packing flow: particle ``a`` moves along
    ``g_a = Σ_b (1 − r_ab/(2Δx))³ (X_a − X_b)/r_ab`` over its neighbours within ``2Δx`` (a
    short-range repulsion, at rest on a uniform set), scaled so that the largest move is
    ``step Δx``; a particle that would come nearer than ``Δx/2`` to the surface is put back
    at ``Δx/2`` inside along the nearest face's normal.

    Parameters
    ----------
    X : (N, 3) float64; dx : float (m); surface : pyvista.PolyData (from `read_surface`)
    iterations : int; step : float

    Returns
    -------
    (N, 3) float64 relaxed positions.
    """
    from scipy.spatial import cKDTree

    X = np.array(X, float)
    for _ in range(int(iterations)):
        pairs = cKDTree(X).query_pairs(2.0 * dx, output_type="ndarray")
        d = X[pairs[:, 0]] - X[pairs[:, 1]]
        r = np.linalg.norm(d, axis=1)
        f = ((1.0 - r / (2.0 * dx)) ** 3 / r)[:, None] * d
        g = np.zeros_like(X)
        np.add.at(g, pairs[:, 0], f)
        np.add.at(g, pairs[:, 1], -f)
        gmax = np.max(np.linalg.norm(g, axis=1), initial=0.0)
        if gmax == 0.0:
            break
        X = X + step * dx * g / gmax
        sd = signed_distance(surface, X)
        out = sd > -0.5 * dx
        if out.any():
            _, n = nearest_faces(surface, X[out])
            X[out] -= (sd[out] + 0.5 * dx)[:, None] * n
    return X


def surface_band(surface, width):
    """Region callable (``X -> bool mask``) of the points within ``width`` inside ``surface``."""

    def sel(X):
        d = signed_distance(surface, X)
        return (d < 0.0) & (d > -width)

    return sel
