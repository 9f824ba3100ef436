"""Preset discovery, the standard parameters every preset shares, and scene helpers.

A preset is one short runnable Python file in ``presets/`` (or anywhere, given by path):
its module docstring is the header (first line = one-line description; then purpose,
expected behaviour, reference), ``PARAMETERS`` is a list of `solver.params.Param`, and
``build(P) -> Scene`` turns resolved parameters into a scene. Optional: ``PROBES`` (name ->
function of the simulation) for scalar series, and ``exact_solution`` for verification.
Preset files are Python written by the user or shipped with solidsph; parameter values from
TOML files, ``--set`` or the browser are only ever validated data, never evaluated.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from solver import materials as M
from solver.params import Param, ParameterError, ParamSet
from solver.scene import Stabilisation

PRESET_DIR = Path(__file__).resolve().parent.parent / "presets"


def standard_parameters(*, resolution, resolution_help, t_end, frames=21, cfl=0.3,
                        resolution_lo=4, resolution_hi=512, angular_projection=True,
                        reconstruction=True, limiter=False, j_dissipation=False):
    """The parameters every preset accepts (``interfaces.md``), with this preset's defaults."""
    return [
        Param("resolution", resolution, "int", "", resolution_help, lo=resolution_lo, hi=resolution_hi),
        Param("t_end", t_end, "float", "s", "simulated end time", lo=0.0, lo_open=True),
        Param("cfl", cfl, "float", "", "Courant number: dt = cfl h / max(c_p / lambda_min)",
              lo=0.0, hi=1.0, lo_open=True),
        Param("frames", frames, "int", "", "output frames, evenly spaced, t = 0 and t_end included",
              lo=2, hi=100000),
        Param("h_factor", 1.3, "float", "", "smoothing length over particle spacing h/dx (Wendland C2)",
              lo=1.0, hi=2.5),
        Param("stabilisation.kind", "upwind", "choice", "", "upwind (acoustic Riemann) or none",
              choices=("upwind", "none")),
        Param("stabilisation.reconstruction", reconstruction, "bool", "",
              "linear reconstruction of velocities at pair midpoints (second order)"),
        Param("stabilisation.limiter", limiter, "bool", "", "Barth-Jespersen limiter (shocks, impact)"),
        Param("stabilisation.j_dissipation", j_dissipation, "bool", "",
              "J / pressure dissipation for near incompressibility (materials that carry J)"),
        Param("stabilisation.scale", 1.0, "float", "", "multiplier of the upwind dissipation",
              lo=0.0, hi=10.0),
        Param("angular_projection", angular_projection, "bool", "",
              "global angular-momentum projection at every stage"),
        Param("integrator", "rk2", "choice", "", "TVD Runge-Kutta 2 or forward Euler (tests only)",
              choices=("rk2", "euler")),
    ]


def material_parameters(prefix="material", *, model, density, youngs_modulus, poisson_ratio,
                        **model_defaults):
    """The material parameters of one body (``prefix.model``, ``prefix.density``, ...).

    Derived from the material registry (`solver.materials.parameter_list`): ``prefix.model``
    with every registered model as a choice, the shared constants, and each model's own
    parameters with their declared units, ranges and help. ``model_defaults`` overrides a
    declared default by short name (``mooney_beta_fraction=0.5``); a model's opt-in
    parameters (those without a universal default, such as a yield stress) are listed only
    when given here.
    """
    return M.parameter_list(prefix, model=model, density=density, youngs_modulus=youngs_modulus,
                            poisson_ratio=poisson_ratio, **model_defaults)


#: units a probe's docstring may name in its first parenthesis, as written there -> UDUNITS
_DOC_UNITS = {"m": "m", "n": "N", "n per m": "N m-1", "rad": "rad", "deg": "degree",
              "pa": "Pa", "j": "J", "s": "s", "m s-1": "m s-1", "m/s": "m s-1"}


def probe_unit(fn) -> str:
    """The unit of a probe (UDUNITS; ``"1"`` for a dimensionless one or a flag).

    A probe function may carry ``fn.unit``; otherwise the unit is read from the first
    parenthesis of its docstring, the presets' convention ("Mean rotation angle (rad) of
    ...", "x (m, from mid-span) ...", "force ... (N per m)"): its leading words up to a comma
    are looked up in `_DOC_UNITS`; anything else (or no docstring) counts as ``"1"``.
    """
    unit = getattr(fn, "unit", None)
    if isinstance(unit, str):
        return unit
    for group in re.findall(r"\(([^()]*)\)", (getattr(fn, "__doc__", None) or "")):
        head = group.split(",")[0].strip().lower()
        for key in sorted(_DOC_UNITS, key=len, reverse=True):  # "n per m" before "n"
            if head == key or head.startswith(key + " "):
                return _DOC_UNITS[key]
    return "1"


def probe_units(probes) -> dict[str, str]:
    """``name -> unit`` of a preset's probes (`probe_unit`)."""
    return {name: probe_unit(fn) for name, fn in dict(probes or {}).items()}


def material_from(P, prefix="material"):
    """Material record from resolved parameters."""
    try:
        return M.material_from_values(P, prefix)
    except M.MaterialError as e:
        raise ParameterError(str(e), name=e.name, value=e.value, allowed=e.allowed) from None


def fracture_parameters(*, sigma_max, fracture_energy, cohesive=True, prefix="fracture"):
    """The fracture parameters (strength and energy live: they may be edited while a run
    goes on; the cohesive rule is chosen before the run, on by default: it ties the
    dissipation to G_f times the crack length, docs/method-decisions.md)."""
    return [
        Param(f"{prefix}.sigma_max", sigma_max, "float", "Pa",
              "strength: maximum principal stress at which a particle cracks", lo=0.0,
              lo_open=True, live=True, rebuild=False),
        Param(f"{prefix}.fracture_energy", fracture_energy, "float", "J m-2",
              "fracture energy G_f: the tip also needs G = pi dx sigma1^2 / E' >= G_f, and G_f dx "
              "is dissipated per cracked particle (0: strength criterion only)", lo=0.0,
              live=True, rebuild=False),
        Param(f"{prefix}.cohesive", cohesive, "bool", "",
              "cohesive rule: what an insertion's release leaves of G_f dx is paid from the "
              "opening of the crack faces (traction at most the critical stress), so the "
              "dissipation approaches G_f times the crack length; off: only the release"),
    ]


def fracture_from(P, prefix="fracture", **kw):
    """`solver.scene.Fracture` from resolved parameters (``kw``: geometry, region, origin...)."""
    from solver.scene import Fracture

    return Fracture(sigma_max=P[f"{prefix}.sigma_max"],
                    fracture_energy=P[f"{prefix}.fracture_energy"],
                    cohesive=bool(P.get(f"{prefix}.cohesive", False)), **kw)


def scene_options(P):
    """Keyword arguments of `solver.scene.Scene` from the standard parameters."""
    return dict(
        h_factor=P["h_factor"],
        cfl=P["cfl"],
        stabilisation=Stabilisation(
            kind=P["stabilisation.kind"], reconstruction=P["stabilisation.reconstruction"],
            limiter=P["stabilisation.limiter"], j_dissipation=P["stabilisation.j_dissipation"],
            scale=P["stabilisation.scale"]),
        angular_projection=P["angular_projection"],
        integrator=P["integrator"],
    )


@dataclass
class Preset:
    """A loaded preset file."""

    name: str
    path: Path
    module: ModuleType
    params: ParamSet

    @property
    def description(self) -> str:
        doc = (self.module.__doc__ or "").strip()
        return doc.splitlines()[0] if doc else ""

    @property
    def doc(self) -> str:
        return (self.module.__doc__ or "").strip()

    def resolve(self, overrides=None):
        """Validated parameter values (every parameter), overrides applied."""
        return self.params.resolve(overrides or {})

    def build(self, P):
        """The `Scene` for resolved parameters ``P``."""
        scene = self.module.build(P)
        scene.name = self.name
        probes = getattr(self.module, "PROBES", None)
        if probes and not scene.probes:
            scene.probes = dict(probes)
        return scene


def available() -> dict[str, Path]:
    """Preset name -> file, for the presets shipped in ``presets/``."""
    return {p.stem: p for p in sorted(PRESET_DIR.glob("*.py")) if not p.stem.startswith("_")}


def load(name_or_path: str) -> Preset:
    """Load a preset by name (a file in ``presets/``) or by path to a preset file."""
    presets = available()
    if name_or_path in presets:
        path = presets[name_or_path]
    else:
        path = Path(name_or_path)
        if path.suffix != ".py" or not path.is_file():
            import difflib

            close = difflib.get_close_matches(name_or_path, list(presets), n=3)
            hint = f"; did you mean: {', '.join(close)}?" if close else ""
            raise ParameterError(
                f"preset {name_or_path!r} not found; allowed: one of {', '.join(presets)} "
                f"or a path to a preset .py file{hint}", name="PRESET", value=name_or_path)
    modname = f"solidsph_preset_{path.stem}"
    spec = importlib.util.spec_from_file_location(modname, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[modname] = module
    spec.loader.exec_module(module)
    for attr in ("PARAMETERS", "build"):
        if not hasattr(module, attr):
            raise ParameterError(f"preset file {str(path)!r} defines no {attr}", name="PRESET",
                                 value=str(path))
    return Preset(path.stem, path, module, ParamSet(module.PARAMETERS))
