"""Human labels of the workbench's fields: a name with its symbol and a display unit.

The stored value (`RunController.P`, the result set, ``--set``) stays SI; a field shows
``value / factor`` in its display unit (MPa for a modulus of tens of MPa, µs for a run of
microseconds) and a typed value is read back as ``text × factor``, composed as a decimal
exponent so that a value shown unchanged is read back as the very same float.
"""

from __future__ import annotations

#: short parameter name (after the last dot) or full dotted name -> label with its symbol
LABELS = {
    "youngs_modulus": "Young's modulus E", "poisson_ratio": "Poisson's ratio ν",
    "density": "density ρ₀", "model": "constitutive model",
    "mooney_beta_fraction": "Mooney–Rivlin split β", "yield_stress": "yield stress σ_y",
    "hardening_modulus": "hardening modulus H", "yeoh_c2": "Yeoh c₂", "yeoh_c3": "Yeoh c₃",
    "sigma_max": "strength σ_max", "fracture_energy": "fracture energy G_f",
    "cohesive": "cohesive crack faces", "resolution": "resolution (particles across)",
    "t_end": "end time t_end", "cfl": "Courant number CFL", "frames": "output frames",
    "h_factor": "smoothing length h/Δx", "integrator": "time integrator",
    "angular_projection": "angular-momentum projection", "stabilisation.kind": "stabilisation",
    "stabilisation.reconstruction": "linear reconstruction", "stabilisation.limiter": "limiter",
    "stabilisation.j_dissipation": "J dissipation", "stabilisation.scale": "upwind scale",
    "stabilisation.normal": "upwind normal",
    "ramp_time": "ramp time t₀", "free_face_closure": "free-face closure (SBP)",
}

#: SI unit -> readable form (no prefix)
PRETTY = {"kg m-3": "kg/m³", "J m-2": "J/m²", "m s-1": "m/s", "rad s-1": "rad/s",
          "N m-1": "N/m", "m-1": "1/m"}


def label(name: str) -> str:
    """``"Young's modulus E"`` for ``material.youngs_modulus``; a humanised name otherwise."""
    if name in LABELS:
        return LABELS[name]
    short = name.rsplit(".", 1)[-1]
    return LABELS.get(short, short.replace("_", " "))


def display_unit(unit: str, default) -> tuple[str, int]:
    """``(display unit, decimal exponent)`` for a parameter of SI ``unit`` whose default
    is ``default``: Pa as kPa / MPa / GPa, s as µs / ms, short lengths in mm."""
    try:
        mag = abs(float(default))
    except (TypeError, ValueError):
        mag = 0.0
    if unit == "Pa":
        if mag >= 1e9:
            return "GPa", 9
        if mag >= 1e6 or mag == 0.0:
            return "MPa", 6
        return ("kPa", 3) if mag >= 1e3 else ("Pa", 0)
    if unit == "s":
        if mag == 0.0 or mag >= 1.0:
            return ("ms", -3) if mag == 0.0 else ("s", 0)
        return ("µs", -6) if mag < 1e-3 else ("ms", -3)
    if unit == "m" and 0.0 < mag < 0.1:
        return "mm", -3
    return PRETTY.get(unit, unit), 0


def to_display(value: float, exp: int) -> str:
    """The text of ``value`` (SI) in a unit of decimal exponent ``exp`` (12 digits)."""
    if exp == 0:
        v = float(value)
        g = f"{v:g}"
        return g if float(g) == v else repr(v)
    return f"{float(value) / 10.0 ** exp:.12g}"


def from_display(text: str, exp: int) -> str:
    """The SI value of ``text`` typed in a unit of decimal exponent ``exp``, as text for
    validation (``"68"`` in MPa -> ``"68.0e6"``); text that is not a number passes as it is
    (validation names it)."""
    if exp == 0:
        return text
    try:
        x = float(text)
    except ValueError:
        return text
    return f"{x!r}e{exp}"
