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
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from solver import materials as M
from solver.params import Param, ParameterError, ParamSet
from solver.scene import Stabilisation

PRESET_DIR = Path(__file__).resolve().parent.parent / "presets"

#: ``stabilisation.normal`` -> `solver.scene.Stabilisation.spatial_normal` (None: chosen by the
#: material, `solver.materials.is_small_strain`)
NORMALS = {"auto": None, "spatial": True, "reference": False}


def standard_parameters(*, resolution, resolution_help, t_end, frames=21, cfl=0.3,
                        resolution_lo=4, resolution_hi=512, angular_projection=True,
                        reconstruction=True, limiter=False, j_dissipation=False, integrator="rk2",
                        normal="auto"):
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
        Param("stabilisation.normal", normal, "choice", "",
              "the upwind's pair normal: spatial (n ~ H_ab N_ab, the current cofactor's image "
              "of the reference normal, method.md 'Upwind': follows large rotations and "
              "stretches, costs a cofactor per particle and its carriage per pair), reference "
              "(N_ab, fixed: cheaper, the dissipation S_ab = c_p n n + c_s (I - n n) stays "
              "positive semi-definite; for small strain, or where measured, e.g. the plate) or "
              "auto (spatial for finite-strain materials, reference for small-strain ones)",
              choices=tuple(NORMALS)),
        Param("angular_projection", angular_projection, "bool", "",
              "global angular-momentum projection at every stage"),
        Param("free_face_closure", True, "bool", "",
              "summation-by-parts closure of free faces on lattice bodies without fracture "
              "(second order in stress up to the face); its one-off set-up solve grows "
              "steeply with a 3-D body's size (cached on disk): off for very large bodies"),
        Param("integrator", integrator, "choice", "",
              "TVD Runge-Kutta 2, Stormer-Verlet (one force evaluation per step; elastic "
              "scenes without carried H/J, plasticity, fracture, angular projection or walls), "
              "auto (Verlet where it is supported, else RK2) or forward Euler (tests only)",
              choices=("rk2", "verlet", "auto", "euler")),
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


#: the standard parameters that are numerical, not physical: an expected range of a probe
#: (`ExpectedRange`) is compared whatever their values (the range is a property of the
#: physical problem, or says in ``at`` which resolution it was measured at)
NUMERICAL_PARAMETERS = frozenset(
    p.name for p in standard_parameters(resolution=8, resolution_help="", t_end=1.0)
    if p.name != "t_end")


@dataclass(frozen=True)
class ExpectedRange:
    """What a preset expects of one probe's final value: ``lo <= value <= hi`` (``unit``).

    Declared as data in a preset's ``EXPECTED`` (probe name -> ``{"range": (lo, hi),
    "unit": ..., "source": ..., "at": ...}``) and read by `expected_ranges`; nothing in it is
    evaluated. ``source`` names where the range comes from (a section of
    ``../shared/reference/benchmarks.md``, ``docs/benchmarks.md`` or the preset's
    reference); ``at`` the conditions it was stated or measured at ("" when it holds at
    any resolution). The range applies to the preset's default physical parameters
    (every parameter but `NUMERICAL_PARAMETERS`): `Preset.expected_changed` names those that
    differ, where a comparison would not mean anything.
    """

    probe: str
    lo: float
    hi: float
    unit: str
    source: str
    at: str = ""

    def contains(self, value) -> bool:
        """``lo <= value <= hi``; NaN is never in range."""
        v = float(value)
        return self.lo <= v <= self.hi  # False for NaN

    def text(self) -> str:
        """``[lo, hi] unit``, with ``-inf`` / ``inf`` for an open side."""
        u = "" if self.unit == "1" else " " + self.unit
        return f"[{self.lo:.4g}, {self.hi:.4g}]{u}"

    def attributes(self) -> dict:
        """The result set's attributes of the probe variable."""
        return {"expected_range": [self.lo, self.hi], "expected_source": self.source,
                **({"expected_at": self.at} if self.at else {})}


_EXPECTED_KEYS = {"range", "unit", "source", "at"}


def expected_ranges(module, where="preset") -> dict[str, ExpectedRange]:
    """A preset module's ``EXPECTED`` record as `ExpectedRange` s (``{}`` without one).

    Checked as data: a dict of probe name -> dict with ``range`` (two numbers, lo <= hi,
    neither NaN; an infinite side for a one-sided range), ``unit`` and ``source`` (strings,
    ``source`` not empty) and an optional ``at`` (string); anything else is a
    `ParameterError` naming the entry, the value and what is allowed.
    """
    raw = getattr(module, "EXPECTED", None)
    if raw is None:
        return {}

    def bad(what, value, allowed):
        raise ParameterError(f"{where}: EXPECTED{what} is {value!r}; allowed: {allowed}",
                             name="EXPECTED", value=value, allowed=allowed)

    if not isinstance(raw, dict):
        bad("", raw, "a dict of probe name -> {'range': (lo, hi), 'unit': ..., 'source': ...}")
    out = {}
    for name, rec in raw.items():
        if not isinstance(name, str) or not isinstance(rec, dict):
            bad(f"[{name!r}]", rec, "a probe name mapped to a dict")
        extra = set(rec) - _EXPECTED_KEYS
        if extra or not {"range", "unit", "source"} <= set(rec):
            bad(f"[{name!r}]", rec, "keys range, unit, source and optionally at")
        rng = rec["range"]
        ok = (isinstance(rng, (tuple, list)) and len(rng) == 2
              and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in rng))
        if not ok or not float(rng[0]) <= float(rng[1]):  # also refuses NaN
            bad(f"[{name!r}]['range']", rng, "two numbers lo <= hi (inf for an open side)")
        for key in ("unit", "source", "at"):
            if not isinstance(rec.get(key, ""), str) or (key == "source" and not rec[key]):
                bad(f"[{name!r}][{key!r}]", rec.get(key), "a (non-empty for source) string")
        out[name] = ExpectedRange(name, float(rng[0]), float(rng[1]), rec["unit"],
                                  rec["source"], rec.get("at", ""))
    return out


def check_expected_units(expected, probes, where="preset"):
    """Each expected range's probe exists among ``probes`` and has the range's unit."""
    units = probe_units(probes)
    for name, e in expected.items():
        if name not in units:
            raise ParameterError(f"{where}: EXPECTED names probe {name!r}, which the scene does "
                                 f"not have; allowed: one of {', '.join(units) or 'none'}",
                                 name="EXPECTED", value=name, allowed=list(units))
        if units[name] != e.unit:
            raise ParameterError(f"{where}: EXPECTED[{name!r}] has unit {e.unit!r} but the probe "
                                 f"is in {units[name]!r}", name="EXPECTED", value=e.unit,
                                 allowed=[units[name]])


def expected_attributes(preset, P) -> dict[str, dict]:
    """Per probe with an expected range, the attributes of its result-set variable:
    ``expected_range`` [lo, hi], ``expected_source``, ``expected_at`` (if stated) and
    ``expected_applies`` ("yes", or "no: <parameters> differ from the defaults")."""
    changed = preset.expected_changed(P) if preset.expected else []
    applies = "yes" if not changed else f"no: {', '.join(changed)} differ from the defaults"
    return {name: {**e.attributes(), "expected_applies": applies}
            for name, e in preset.expected.items()}


def compare_expected(expected, values) -> dict[str, str]:
    """``name -> "in range" | "OUT of range" | "not available"`` for the probes with a range
    (``values``: name -> final value; a NaN or missing one is "not available")."""
    out = {}
    for name, e in expected.items():
        v = values.get(name)
        if v is None or not math.isfinite(float(v)):
            out[name] = "not available"
        else:
            out[name] = "in range" if e.contains(v) else "OUT of range"
    return out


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
            scale=P["stabilisation.scale"],
            # presets built before the parameter existed (or by hand) keep the automatic choice
            spatial_normal=NORMALS[P.get("stabilisation.normal", "auto")]),
        angular_projection=P["angular_projection"],
        integrator=P["integrator"],
        close_faces=P["free_face_closure"],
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

    @property
    def expected(self) -> dict[str, ExpectedRange]:
        """The preset's expected probe ranges (its ``EXPECTED`` record, `expected_ranges`)."""
        return expected_ranges(self.module, f"preset {self.name!r}")

    def expected_changed(self, P) -> list[str]:
        """The physical parameters of ``P`` that differ from the preset's defaults (the
        expected ranges are stated for the defaults: with any of these changed, a range says
        nothing about the run)."""
        d = self.resolve({})
        return [k for k in d if k not in NUMERICAL_PARAMETERS and P.get(k) != d[k]]

    def resolve(self, overrides=None):
        """Validated parameter values (every parameter), overrides applied.

        A preset may define ``adjust_defaults(P, given)``: it may change, in place, the
        values of parameters the caller did not give (``given``: the names in
        ``overrides``), e.g. numerical defaults that depend on the integrator a material
        gets (`presets/oscillating_plate.py`). The values returned are the ones that run and
        that the result set records; a given value is never changed.
        """
        overrides = overrides or {}
        P = self.params.resolve(overrides)
        adjust = getattr(self.module, "adjust_defaults", None)
        if adjust is not None:
            given = frozenset(overrides)
            before = {k: P[k] for k in given}
            adjust(P, given)
            assert all(P[k] == before[k] for k in given), "adjust_defaults changed a given value"
        return P

    def build(self, P):
        """The `Scene` for resolved parameters ``P``."""
        scene = self.module.build(P)
        scene.name = self.name
        probes = getattr(self.module, "PROBES", None)
        if probes and not scene.probes:
            scene.probes = dict(probes)
        check_expected_units(self.expected, scene.probes, f"preset {self.name!r}")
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
    preset = Preset(path.stem, path, module, ParamSet(module.PARAMETERS))
    preset.expected  # noqa: B018 - a malformed EXPECTED record is refused at load
    return preset
