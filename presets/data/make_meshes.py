"""Write the small surface meshes shipped with the presets (run from anywhere):

    python presets/data/make_meshes.py

``torus.stl``: a closed, manifold triangulated torus about Z, ring radius ``R = 0.3 m``, tube
radius ``r = 0.1 m`` (bounds 0.8 x 0.8 x 0.2 m), 48 segments around the ring and 16 around
the tube (1536 triangles, binary STL, 77 kB). The vertices lie on the exact torus; the
faceted surface encloses 0.05754 m³ against ``2π² R r² = 0.05922 m³`` of the smooth torus
(pyvista's ``volume`` gives the faceted value, which `solver.geometry` converges to).
Used by ``presets/mesh_body.py``.
"""

from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def torus(R=0.3, r=0.1, nu=48, nv=16):
    """Closed triangulated torus as a `pyvista.PolyData` (outward-facing triangles)."""
    import pyvista as pv

    u = 2 * np.pi * np.arange(nu) / nu
    v = 2 * np.pi * np.arange(nv) / nv
    U, V = np.meshgrid(u, v, indexing="ij")
    pts = np.stack([(R + r * np.cos(V)) * np.cos(U), (R + r * np.cos(V)) * np.sin(U),
                    r * np.sin(V)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = (i * nv + j).ravel()
    b = (((i + 1) % nu) * nv + j).ravel()
    c = (((i + 1) % nu) * nv + (j + 1) % nv).ravel()
    d = (i * nv + (j + 1) % nv).ravel()
    tri = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    faces = np.hstack([np.full((tri.shape[0], 1), 3), tri]).ravel()
    return pv.PolyData(pts, faces)


def main():
    path = HERE / "torus.stl"
    torus().save(path, binary=True)
    print(f"written: {path}")


if __name__ == "__main__":
    main()
