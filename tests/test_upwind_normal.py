"""The ``stabilisation.normal`` parameter: the upwind's pair normal, spatial (``n ∝ H̄_ab N_ab``,
method.md "Upwind") or reference (``N_ab``), or chosen by the material (``auto``).

Contract (interfaces.md, "Command line"): a bad value exits 2 naming the parameter, the value
and what is allowed, writes nothing; the result set's ``parameters`` records the value used.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solver import presets
from solver.presets import NORMALS
from solver.rhs import ReferenceNormal, SpatialNormal
from solver.simulation import Simulation

ROOT = str(Path(__file__).resolve().parent.parent)
ENV = {**os.environ, "PYTHONPATH": ROOT}


def _solidsph(*args, cwd):
    return subprocess.run([sys.executable, "-m", "solver", *map(str, args)], cwd=cwd, env=ENV,
                          capture_output=True, text=True, timeout=300)


def _sim(**over):
    pr = presets.load("oscillating_plate")
    return pr, Simulation(pr.build(pr.resolve(dict(over, resolution=4))))


def test_every_preset_offers_the_three_normals_with_auto_as_the_standard_default():
    assert NORMALS == {"auto": None, "spatial": True, "reference": False}
    for name in presets.available():
        p = presets.load(name).params
        if "stabilisation.kind" not in p:  # a preset without the standard parameters
            continue
        q = p["stabilisation.normal"]
        assert q.kind == "choice" and set(q.choices) == set(NORMALS), name
        assert "spatial" in q.help and "reference" in q.help and "auto" in q.help


@pytest.mark.parametrize("model,auto_kind", [("saint_venant_kirchhoff", SpatialNormal),
                                             ("linear_elastic", ReferenceNormal)])
def test_the_choice_reaches_the_scene_and_the_kernels(model, auto_kind):
    # auto: spatial for a finite-strain material, reference for a small-strain one (as before
    # the parameter existed); spatial / reference force it either way
    for choice, kind in (("auto", auto_kind), ("spatial", SpatialNormal),
                         ("reference", ReferenceNormal)):
        _, sim = _sim(**{"material.model": model, "stabilisation.normal": choice})
        assert sim.scene.stabilisation.spatial_normal is NORMALS[choice]
        assert type(sim.disc.normal) is kind, (model, choice, type(sim.disc.normal))


def test_reference_normal_changes_the_forces_and_auto_is_spatial_bit_for_bit():
    # the plate's default material is finite-strain: auto must be the spatial normal exactly;
    # the reference normal differs once the plate has bent (the cofactor is no longer I)
    runs = {}
    for choice in ("auto", "spatial", "reference"):
        _, sim = _sim(**{"stabilisation.normal": choice, "clamp": "sphinxsys"})
        sim.run(0.02)
        runs[choice] = (sim.step_count, sim.x.copy(), sim.p.copy())
    assert runs["auto"][0] == runs["spatial"][0]
    assert np.array_equal(runs["auto"][1], runs["spatial"][1])
    assert np.array_equal(runs["auto"][2], runs["spatial"][2])
    dp = np.abs(runs["reference"][2] - runs["spatial"][2]).max()
    assert 0.0 < dp < 1e-2 * np.abs(runs["spatial"][2]).max(), dp


def test_bad_normal_exits_2_names_the_parameter_value_and_choices(tmp_path):
    r = _solidsph("run", "oscillating_plate", "--set", "stabilisation.normal=cofactor",
                  "--out", tmp_path / "out.nc", "--quiet", cwd=tmp_path)
    assert r.returncode == 2, (r.returncode, r.stderr)
    err = r.stderr.strip()
    assert err.startswith("error: ") and len(err.splitlines()) == 1 and "Traceback" not in err
    for s in ("'stabilisation.normal'", "'cofactor'", "allowed", "auto, spatial, reference"):
        assert s in err, (s, err)
    assert list(tmp_path.iterdir()) == []


def test_result_set_records_the_normal_used(tmp_path):
    import xarray as xr

    out = tmp_path / "plate.nc"
    r = _solidsph("run", "oscillating_plate", "--set", "resolution=4", "--set", "t_end=2e-4",
                  "--set", "frames=2", "--set", "stabilisation.normal=spatial", "--out", out,
                  "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"].startswith("complete")
        assert json.loads(ds.attrs["parameters"])["stabilisation.normal"] == "spatial"
