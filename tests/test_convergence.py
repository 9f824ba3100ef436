"""Convergence of the low-dispersion cube against its exact solution (benchmarks.md §1).

Error measure: the volume-weighted L2 error of v and of the Cauchy stress, relative to the
amplitude of the exact field, root mean square over 21 frames across half a shear period.
Required: observed order >= 1.8 between the two finest resolutions with reconstruction
(1/dx = 4, 8, 16 here; 32 in the slow test); about first order without it.
Measured on this machine (3-D, h/dx = 1.3): velocity 1.90, 1.98; stress 2.14, 2.15;
2-D: velocity 1.93, 1.98; stress 2.16, 2.13; without reconstruction 0.8-0.9.
"""

import pytest

from solver.analysis import cube_convergence, observed_orders


@pytest.mark.parametrize("dim", [2, 3])
def test_second_order_with_reconstruction(dim):
    rows = cube_convergence([4, 8, 16], dim=dim)
    ov = observed_orders([4, 8, 16], [r["velocity"] for r in rows])
    os_ = observed_orders([4, 8, 16], [r["stress"] for r in rows])
    assert ov[-1] >= 1.8, (ov, rows)
    assert os_[-1] >= 1.8, (os_, rows)
    # and the errors are small in absolute terms at 1/dx = 16
    assert rows[-1]["velocity"] < 0.02 and rows[-1]["stress"] < 0.02


def test_first_order_without_reconstruction():
    rows = cube_convergence([4, 8, 16], dim=2, reconstruction=False)
    ov = observed_orders([4, 8, 16], [r["velocity"] for r in rows])
    os_ = observed_orders([4, 8, 16], [r["stress"] for r in rows])
    assert 0.6 < ov[-1] < 1.3, ov
    assert 0.6 < os_[-1] < 1.3, os_


def test_order_does_not_hinge_on_h_factor():
    rows = cube_convergence([8, 16], dim=2, h_factor=1.6)
    ov = observed_orders([8, 16], [r["velocity"] for r in rows])
    os_ = observed_orders([8, 16], [r["stress"] for r in rows])
    assert ov[-1] >= 1.8 and os_[-1] >= 1.8, (ov, os_)


@pytest.mark.slow
@pytest.mark.parametrize("dim", [2, 3])
def test_second_order_fine(dim):
    rows = cube_convergence([8, 16, 32], dim=dim)
    ov = observed_orders([8, 16, 32], [r["velocity"] for r in rows])
    os_ = observed_orders([8, 16, 32], [r["stress"] for r in rows])
    assert ov[-1] >= 1.8 and os_[-1] >= 1.8, (ov, os_)
