"""The registry of constitutive models: what each model is, reads, carries and takes.

Every model file in `solver.materials` ends with one `register(Model(...))`. Everything
outside this package that needs to know about a model asks the registry (or calls a
point-wise function of `solver.materials.pointwise`), so adding a model is one new file in
this package and one import line in its ``__init__``:

* ``make_material`` builds a record from engineering constants and the model's own typed
  parameters, validated against their declared ranges;
* `parameter_list` gives the preset parameters of one body (``material.model`` with the
  registered names as choices, the shared constants, every model's own parameters);
* `model_of` answers the build-time facts the scene needs: which of ``H``, ``J`` it evolves
  (``carries_H``, ``carries_J``), whether the model is small-strain (reference upwind
  normal, ``σ = sym P``), whether it has internal variables (``plastic``);
* `shear_modulus`, `bulk_modulus`, `wave_speeds` give the linearised moduli at ``F = I``.

This is Python-level, build-time information only: kernels never look a model up at run
time; they are specialised on the record type, and the point-wise functions read these
facts while numba types them (constant-folded, compiled out where absent).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

from solver.params import Param


class MaterialError(ValueError):
    """Invalid material parameter; the message names parameter, value and allowed range.

    ``name``, ``value``, ``allowed`` repeat them for callers that re-raise (presets).
    """

    def __init__(self, message, name=None, value=None, allowed=None):
        super().__init__(message)
        self.name, self.value, self.allowed = name, value, allowed


class Refused(ValueError):
    """Raised by a `Model.build` for a combination of values that its parameters' ranges
    cannot express: ``Refused(short_name, value, allowed)``; `make_material` turns it into
    a `MaterialError` naming the prefixed parameter."""

    def __init__(self, name, value, allowed):
        super().__init__(name, value, allowed)
        self.name, self.value, self.allowed = name, value, allowed


@dataclasses.dataclass(frozen=True)
class Model:
    """Description of one constitutive model.

    Parameters
    ----------
    name : str
        The name users choose (``material.model=neo_hookean``).
    record : type
        Its parameter record (a ``NamedTuple``: kernels specialise on it).
    build : callable
        ``build(lam, mu, kappa, rho, params) -> record`` from the Lamé constants ``λ``,
        ``μ`` (Pa), the bulk modulus ``κ = λ + 2μ/3`` (Pa), ``ρ0`` (kg m-3) and ``params``,
        a dict of this model's own parameters (short names, validated against their
        ranges); raises `Refused` for combinations the ranges cannot express.
    shear_modulus, bulk_modulus : callable
        ``record -> float``: the small-strain moduli ``μ``, ``κ`` (Pa) at ``F = I``.
    params : tuple of Param
        The model's own parameters with short names (``mooney_beta_fraction``): default,
        unit, range and help. Listed in every preset (the user may switch models).
    opt_in : tuple of Param
        Parameters without a universal default (a yield stress depends on the metal):
        listed only in presets that give them a default, and the model is refused in the
        others.
    carries_H, carries_J : bool
        Whether the scene evolves the cofactor ``H`` / the Jacobian ``J`` for this model.
    small_strain : bool
        Small-strain model: ``σ = sym P`` and the reference upwind normal by default.
    plastic : bool
        Internal variables ``C_p^-1``, ``ε̄_p`` (return map in `stress_with_state`).
    summary : str
        One line: the strain energy or the stress law (docs, ``--help``).
    """

    name: str
    record: type
    build: Callable
    shear_modulus: Callable
    bulk_modulus: Callable
    params: tuple = ()
    opt_in: tuple = ()
    carries_H: bool = False
    carries_J: bool = False
    small_strain: bool = False
    plastic: bool = False
    summary: str = ""


#: The parameters every model takes (short names; the prefix is added per body).
COMMON = (
    Param("density", 1000.0, "float", "kg m-3", "reference density rho0", lo=0.0, lo_open=True),
    Param("youngs_modulus", 1e6, "float", "Pa", "Young's modulus E", lo=0.0, lo_open=True),
    Param("poisson_ratio", 0.3, "float", "", "Poisson's ratio nu",
          lo=-1.0, hi=0.5, lo_open=True, hi_open=True),
)

_BY_NAME: dict[str, Model] = {}
_BY_RECORD: dict[type, Model] = {}


def register(model: Model) -> Model:
    """Add ``model`` to the registry (once per name and record type); returns it."""
    if model.name in _BY_NAME or model.record in _BY_RECORD:
        raise ValueError(f"material model {model.name!r} is registered twice")
    taken = {p.name for m in _BY_NAME.values() for p in m.params + m.opt_in}
    taken |= {p.name for p in COMMON} | {"model"}
    for p in model.params + model.opt_in:
        if p.name in taken:
            raise ValueError(f"material model {model.name!r}: parameter {p.name!r} already declared")
    _BY_NAME[model.name] = model
    _BY_RECORD[model.record] = model
    return model


def names() -> tuple[str, ...]:
    """Registered model names, in registration order."""
    return tuple(_BY_NAME)


def models() -> tuple[Model, ...]:
    """Registered models, in registration order."""
    return tuple(_BY_NAME.values())


def model(name: str) -> Model:
    """The model called ``name`` (`KeyError` if none)."""
    return _BY_NAME[name]


def model_of(mat) -> Model:
    """The model of a record (``mat`` an instance, or a record type). `KeyError` if none."""
    return _BY_RECORD[mat if isinstance(mat, type) else type(mat)]


def model_of_type(numba_type) -> Model | None:
    """The model of a numba type seen while typing an ``@overload`` (None if not a record)."""
    return _BY_RECORD.get(getattr(numba_type, "instance_class", None))


def is_material(mat) -> bool:
    """Whether ``mat`` is a registered material record."""
    return type(mat) in _BY_RECORD


# ----------------------------------------------------------------------------- build


def lame(E: float, nu: float) -> tuple[float, float]:
    """Lamé constants ``(λ, μ)`` from Young's modulus and Poisson's ratio."""
    mu = E / (2.0 * (1.0 + nu))
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    return lam, mu


def _in_range(p: Param, x) -> bool:
    if not (isinstance(x, (int, float)) and math.isfinite(x)):
        return False
    if p.lo is not None and (x <= p.lo if p.lo_open else x < p.lo):
        return False
    if p.hi is not None and (x >= p.hi if p.hi_open else x > p.hi):
        return False
    return True


def _check(p: Param, prefix: str, value) -> None:
    """Refuse ``value`` outside ``p``'s declared range, naming parameter and range."""
    if not _in_range(p, value):
        allowed = p.allowed() + (f" ({p.unit})" if p.unit else "")
        raise MaterialError(
            f"parameter '{prefix}.{p.name}': value {value!r} is not allowed; allowed: {allowed}",
            f"{prefix}.{p.name}", value, allowed)


def make_material(model: str, density: float, youngs_modulus: float, poisson_ratio: float, *,
                  prefix: str = "material", **params):
    """Build a material record from engineering constants, validating them.

    Parameters
    ----------
    model : str
        A registered name (`names`): ``linear_elastic``, ``neo_hookean``, ...
    density : float
        ``ρ0 > 0`` (kg m-3).
    youngs_modulus : float
        ``E > 0`` (Pa).
    poisson_ratio : float
        ``−1 < ν < 0.5``.
    prefix : str
        Parameter-name prefix used in error messages (``bar.material`` in multi-body scenes).
    **params
        Model parameters by short name (``mooney_beta_fraction``, ``yield_stress``, ...):
        those of ``model`` are validated and used (declared defaults for the missing ones);
        those of other registered models are ignored, so one set of preset values serves
        every choice of model. Unknown names are a `TypeError`.
    """
    if model not in _BY_NAME:
        allowed = ", ".join(_BY_NAME)
        raise MaterialError(
            f"parameter '{prefix}.model': value {model!r} is not allowed; allowed: {allowed}",
            f"{prefix}.model", model, allowed)
    known = {p.name for m in _BY_NAME.values() for p in m.params + m.opt_in}
    unknown = sorted(set(params) - known)
    if unknown:
        raise TypeError(f"make_material: unknown material parameter(s) {', '.join(unknown)}")
    for p, v in zip(COMMON, (density, youngs_modulus, poisson_ratio), strict=True):
        _check(p, prefix, v)
    m = _BY_NAME[model]
    own = {}
    for p in m.params + m.opt_in:
        v = params.get(p.name, p.default)
        _check(p, prefix, v)
        own[p.name] = float(v)
    lam, mu = lame(youngs_modulus, poisson_ratio)
    kappa = lam + 2.0 * mu / 3.0
    try:
        return m.build(lam, mu, kappa, float(density), own)
    except Refused as e:
        name = f"{prefix}.{e.name}"
        raise MaterialError(f"parameter '{name}': value {e.value!r} is not allowed; allowed: {e.allowed}",
                            name, e.value, e.allowed) from None


# ----------------------------------------------------------------------------- moduli


def shear_modulus(mat) -> float:
    """Small-strain shear modulus ``μ`` (Pa) of any registered record."""
    return model_of(mat).shear_modulus(mat)


def bulk_modulus(mat) -> float:
    """Small-strain bulk modulus ``κ`` (Pa) of any registered record."""
    return model_of(mat).bulk_modulus(mat)


def wave_speeds(mat) -> tuple[float, float]:
    """Referential pressure and shear wave speeds ``(c_p, c_s)`` (m s-1) at ``F = I``:
    ``c_p = sqrt((κ + 4μ/3)/ρ0)``, ``c_s = sqrt(μ/ρ0)``."""
    mu = shear_modulus(mat)
    kappa = bulk_modulus(mat)
    return math.sqrt((kappa + 4.0 * mu / 3.0) / mat.rho), math.sqrt(mu / mat.rho)


def needs_H(mat) -> bool:
    """Whether the scene must evolve the cofactor ``H`` for this material."""
    return model_of(mat).carries_H


def needs_J(mat) -> bool:
    """Whether the scene must evolve the Jacobian ``J`` for this material."""
    return model_of(mat).carries_J


def is_plastic(mat) -> bool:
    """Whether the material has internal variables (``C_p^-1``, ``ε̄_p``)."""
    return model_of(mat).plastic


def is_small_strain(mat) -> bool:
    """Whether the material is small-strain (``σ = sym P``, reference upwind normal)."""
    return model_of(mat).small_strain


# ----------------------------------------------------------------------------- parameters


def parameter_list(prefix: str = "material", *, model: str, density: float, youngs_modulus: float,
                   poisson_ratio: float, **defaults) -> list[Param]:
    """The preset parameters of one body, named ``prefix.*``, derived from the registry.

    Order: the opt-in parameters the preset gives (`Model.opt_in`, e.g. ``yield_stress``;
    a model's missing opt-in parameters take their declared defaults), then ``model``
    (choices: every registered name), the `COMMON` constants, and every model's own
    `Model.params` in registration order. ``defaults`` overrides any declared default by
    short name; unknown names are a `TypeError`.
    """
    if model not in _BY_NAME:
        raise ValueError(f"unknown material model {model!r}; registered: {', '.join(_BY_NAME)}")
    own = [p for m in _BY_NAME.values() for p in m.params]
    opt = {m.name: m.opt_in for m in _BY_NAME.values() if m.opt_in}
    known = {p.name for p in own} | {p.name for ps in opt.values() for p in ps}
    unknown = sorted(set(defaults) - known)
    if unknown:
        raise TypeError(f"material parameters: unknown name(s) {', '.join(unknown)}")

    # every constant of every model is live: a running simulation takes a new record of
    # the same model between two steps (`Simulation.replace_material`); the model is not
    def named(p, value=None):
        return dataclasses.replace(p, name=f"{prefix}.{p.name}", live=True, rebuild=False,
                                   default=p.default if value is None else value)

    out = []
    for ps in opt.values():
        if any(p.name in defaults for p in ps):
            out += [named(p, defaults.get(p.name)) for p in ps]
    out.append(Param(f"{prefix}.model", model, "choice", "", "constitutive model", choices=names()))
    out += [named(p, v) for p, v in zip(COMMON, (density, youngs_modulus, poisson_ratio), strict=True)]
    out += [named(p, defaults.get(p.name)) for p in own]
    return out


def material_from_values(P, prefix: str = "material"):
    """Material record from resolved parameters ``P`` (a mapping with ``prefix.*`` names).

    Raises `MaterialError` for a model whose opt-in parameters the preset does not declare,
    or for values outside their ranges.
    """
    name = P[f"{prefix}.model"]
    m = _BY_NAME.get(name)
    if m is not None:
        missing = [p.name for p in m.opt_in if f"{prefix}.{p.name}" not in P]
        if missing:
            ok = [k.name for k in _BY_NAME.values()
                  if all(f"{prefix}.{p.name}" in P for p in k.opt_in)]
            allowed = ", ".join(ok)
            raise MaterialError(
                f"parameter '{prefix}.model': value {name!r} is not allowed in this preset "
                f"(it declares no {', '.join(missing)}); allowed: {allowed}",
                f"{prefix}.model", name, allowed)
    params = {p.name: P[f"{prefix}.{p.name}"]
              for k in _BY_NAME.values() for p in k.params + k.opt_in if f"{prefix}.{p.name}" in P}
    return make_material(name, P[f"{prefix}.density"], P[f"{prefix}.youngs_modulus"],
                         P[f"{prefix}.poisson_ratio"], prefix=prefix, **params)
