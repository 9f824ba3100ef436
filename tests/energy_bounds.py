"""Energy allowances of the time integrator, derived from its order (not measured).

TVD Runge-Kutta 2 (Heun) applied to an undamped oscillation ``u' = iωu`` multiplies it by
``R(iθ) = 1 + iθ − θ²/2`` per step, ``θ = ω Δt``, so ``|R|² = 1 + θ⁴/4``: the energy of an
undamped mode may grow by that factor per step (the O(Δt³) local truncation error shows
up in the energy at fourth order). Where the upwind dissipation acts it must win; where it
does not (a mode it cannot see, a rigid rotation) this is all the scheme may add.
"""

import numpy as np


def rk2_energy_growth(omega, dts):
    """Largest relative energy rise after each step: ``Π_k (1 + (ω Δt_k)⁴ / 4) − 1``.

    ``omega``: angular frequency (rad s-1) of the motion that carries the energy;
    ``dts``: the steps taken (s). Returns an array of ``len(dts)`` bounds.
    """
    th = omega * np.asarray(dts, dtype=float)
    return np.cumprod(1.0 + 0.25 * th**4) - 1.0


def rk2_step_growth(omega, dt):
    """The one-step bound ``(ω Δt)⁴ / 4``."""
    return 0.25 * (omega * dt) ** 4
