"""Constitutive models: one file per model, each a parameter record, its point-wise
functions and a registration.

A model file (``neo_hookean.py``, ...) holds

* its ``NamedTuple`` parameter record (kernels specialise on its type, so the pair loops
  contain only that model's code);
* its point-wise numba functions, registered as ``@overload`` of the generic functions of
  `solver.materials.pointwise`: `first_piola` ``P(F, H, J)`` (Pa), `strain_energy`
  ``W(F, H, J)`` (J m-3), `volumetric_stress` ``Σ_J = ∂W/∂J`` if it carries ``J``,
  `stress_with_state` / `energy_with_state` if it has internal variables;
* its typed parameters (`solver.params.Param`: unit, range, help) and a
  `registry.register` call with the build-time facts: which of ``H``, ``J`` it carries,
  small strain or not, plastic or not, its small-strain moduli.

Derived from the registry, not written per model: `make_material`, `MODELS`, the preset
parameter lists (`registry.parameter_list`), `needs_H` / `needs_J` / `is_plastic` /
`is_small_strain`, `shear_modulus` / `bulk_modulus` / `wave_speeds` and `cauchy_stress`.
Nothing outside this package names a model or tests a record's type.

``H`` and ``J`` are the *carried* cofactor and Jacobian of the mixed formulation
(Bonet, Gil et al. 2015); the scene evolves only those its material carries. Where a model
needs the cofactor but does not carry it (neo-Hookean) it is formed from ``F`` point-wise.
Kernels receive a one-row dummy for arrays a material does not read.

Models (``../shared/reference/method.md`` §2), in registration order (= the order of the
``material.model`` choices): `linear_elastic`, `neo_hookean`, `mooney_rivlin`,
`saint_venant_kirchhoff`, `hencky_von_mises`, `yeoh`. Adding one: a new file here modelled on
``neo_hookean.py`` and an import line below.
"""

from __future__ import annotations

# the model files, imported in registration order (= the order of the choices users see)
# isort: off
from solver.materials import linear_elastic as _linear_elastic  # noqa: F401
from solver.materials import neo_hookean as _neo_hookean  # noqa: F401
from solver.materials import mooney_rivlin as _mooney_rivlin  # noqa: F401
from solver.materials import saint_venant_kirchhoff as _saint_venant_kirchhoff  # noqa: F401
from solver.materials import hencky_von_mises as _hencky_von_mises  # noqa: F401
from solver.materials import yeoh as _yeoh  # noqa: F401
# isort: on
from solver.materials.linear_elastic import LinearElastic
from solver.materials.mooney_rivlin import MooneyRivlin
from solver.materials.neo_hookean import NeoHookean
from solver.materials.plasticity import HenckyVonMises
from solver.materials.pointwise import (
    carries_H,
    cauchy_stress,
    energy_with_state,
    first_piola,
    first_piola_py,
    strain_energy,
    strain_energy_py,
    stress_with_state,
    volumetric_stress,
    volumetric_stress_py,
)
from solver.materials.registry import (
    MaterialError,
    bulk_modulus,
    is_material,
    is_plastic,
    is_small_strain,
    lame,
    make_material,
    material_from_values,
    model,
    model_of,
    needs_H,
    needs_J,
    parameter_list,
    shear_modulus,
    wave_speeds,
)
from solver.materials.registry import models as _models
from solver.materials.saint_venant_kirchhoff import SaintVenantKirchhoff
from solver.materials.yeoh import Yeoh

#: registered model names (the ``material.model`` choices)
MODELS = tuple(m.name for m in _models())
#: record type -> whether the scene evolves ``H`` / ``J``; record type -> name
NEEDS_H = {m.record: m.carries_H for m in _models()}
NEEDS_J = {m.record: m.carries_J for m in _models()}
MODEL_NAME = {m.record: m.name for m in _models()}

__all__ = [
    "MODELS", "NEEDS_H", "NEEDS_J", "MODEL_NAME", "MaterialError", "make_material", "lame",
    "model", "model_of", "is_material", "needs_H", "needs_J", "is_plastic", "is_small_strain",
    "shear_modulus", "bulk_modulus", "wave_speeds", "parameter_list", "material_from_values",
    "first_piola", "strain_energy", "volumetric_stress", "stress_with_state", "energy_with_state",
    "cauchy_stress", "carries_H", "first_piola_py", "strain_energy_py", "volumetric_stress_py",
    "LinearElastic", "NeoHookean", "MooneyRivlin", "SaintVenantKirchhoff", "HenckyVonMises", "Yeoh",
]
