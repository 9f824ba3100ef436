"""End-to-end tests of the ``solidsph`` command line (``python -m solver``), by subprocess.

Contract: ``../shared/spec/interfaces.md`` (commands, exit status 0 / 2 / 3, result set).

Bad inputs (`BAD_INPUTS`): each exits with status 2, writes nothing, leaves an existing output
byte-identical, and prints one ``error:`` line on stderr naming the parameter and the value.
The messages, for preset ``low_dispersion_cube`` (abbreviated with ...):

==========================================  ==================================================
input                                       message on stderr
==========================================  ==================================================
--set material.poisson_ratio=0.5            parameter 'material.poisson_ratio': value 0.5 is
                                            out of range; allowed: -1 < value < 0.5
--set cfl=0                                 parameter 'cfl': value 0.0 is out of range;
                                            allowed: 0 < value <= 1
--set resolution=1                          parameter 'resolution': value 1 is out of range;
                                            allowed: integer, 4 <= value <= 512
--set t_end=nan                             parameter 't_end': value 'nan' is not finite;
                                            allowed: value > 0
--set t_end=inf                             parameter 't_end': value 'inf' is not finite; ...
--set material.density=heavy                parameter 'material.density': value 'heavy' is not
                                            a number; allowed: value > 0
--set resolution=3.5                        parameter 'resolution': value '3.5' is not an
                                            integer; allowed: integer, 4 <= value <= 512
--set frames=1                              parameter 'frames': value 1 is out of range;
                                            allowed: integer, 2 <= value <= 100000
--set materal.density=1000                  parameter 'materal.density': value '1000' not
                                            applied: preset 'low_dispersion_cube' has no such
                                            parameter; did you mean: material.density?;
                                            allowed: one of resolution, t_end, ...
--set material.model=rubber                 parameter 'material.model': value 'rubber' is not
                                            one of the choices; allowed: one of:
                                            linear_elastic, neo_hookean, ...
--set dim=4                                 parameter 'dim': value '4' is not one of the
                                            choices; allowed: one of: 2, 3
--set stabilisation.limiter=maybe           parameter 'stabilisation.limiter': value 'maybe'
                                            is not a boolean; allowed: true or false
--set resolution (no '=')                   parameter '--set': value 'resolution' has no '=';
                                            allowed: NAME=VALUE (e.g. ...)
--set =3                                    parameter '--set': value '=3' has an empty
                                            parameter name; allowed: NAME=VALUE ...
PRESET no_such_preset                       parameter 'PRESET': value 'no_such_preset' not
                                            found; allowed: one of bending_column, ...
PRESET lowdispersion_cube                   ... not found; allowed: ...; did you mean:
                                            low_dispersion_cube?
--params broken.toml (bad table header)     parameter '--params': value 'broken.toml': line 2,
                                            column 10: invalid TOML: Expected ']' at the end
                                            of a table declaration; allowed: valid TOML ...
--params unknown.toml (key foo)             parameter 'foo': value 3 not applied: preset
                                            'low_dispersion_cube' has no such parameter (given
                                            in unknown.toml); allowed: one of ...
--params badvalue.toml (density = -3)       parameter 'material.density': value -3.0 is out
                                            of range; allowed: value > 0 (given in
                                            badvalue.toml)
--params missing.toml                       parameter '--params': value 'missing.toml' does
                                            not exist; allowed: an existing TOML file
--out out.nc (exists; no --overwrite)       parameter '--out': value 'out.nc' exists;
                                            allowed: a new path, or add --overwrite
--out out.txt                               parameter '--out': value 'out.txt' does not end in
                                            .nc; allowed: a path ending in .nc
--vtk a_file                                parameter '--vtk': value 'a_file' is a file, not a
                                            directory; allowed: a directory (new or existing)
--overwrite, existing --out, nu=0.5         (as nu=0.5 above; the existing file is untouched)
twisting_column resolution=3                parameter 'resolution': value 3 is out of range;
                                            allowed: integer, 4 <= value <= 64
mesh_body mesh=missing.stl                  parameter 'mesh': value 'missing.stl' is not an
                                            existing file; allowed: a closed, manifold surface
                                            mesh file (STL, OBJ, PLY, VTK, VTP)
==========================================  ==================================================
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = str(Path(__file__).resolve().parent.parent)
PRESET_DIR = Path(ROOT) / "presets"
ENV = {**os.environ, "PYTHONPATH": ROOT}

# Coarse, short settings per preset for `check` (resolution within each preset's bounds).
COARSE = {
    "bending_column": ["resolution=4"],
    "low_dispersion_cube": ["resolution=4"],
    "oscillating_plate": ["resolution=4"],
    "patch_test": ["resolution=4"],
    "spinning_cube": ["resolution=4"],
    "swinging_cube": ["resolution=4"],
    "twisting_column": ["resolution=4"],
    "taylor_bar": ["resolution=2"],
    "taylor_bar_slides": ["resolution=2"],
    "coining": ["resolution=8"],
    "crack_branching": ["resolution=20"],
    "kalthoff_winkler": ["resolution=20"],
    "prescribed_speed_crack": ["resolution=20"],
    "beam_impact_mixed_mode": ["resolution=10"],
    "notched_plate_hole": ["resolution=20"],
    "plate_hole_notch_position": ["resolution=20"],
    "mesh_body": ["resolution=4"],
}


def solidsph(*args, cwd, timeout=300):
    """Run ``python -m solver ARGS`` in ``cwd``; returns the CompletedProcess."""
    return subprocess.run([sys.executable, "-m", "solver", *map(str, args)], cwd=cwd, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def sets(*items):
    out = []
    for it in items:
        out += ["--set", it]
    return out


def tree(path: Path) -> dict[str, bytes]:
    """Every file under ``path`` -> its bytes (to prove that nothing was written)."""
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


# --------------------------------------------------------------------------- presets / show

def test_presets_lists_every_preset_file_with_a_description(tmp_path):
    r = solidsph("presets", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if ln.strip()]
    files = sorted(p.stem for p in PRESET_DIR.glob("*.py") if not p.stem.startswith("_"))
    assert sorted(ln.split()[0] for ln in lines) == files
    for ln in lines:
        name, _, desc = ln.partition(" ")
        assert len(desc.strip()) > 20, f"{name}: no description"


def test_show_twisting_column_prints_parameters_with_units_and_ranges(tmp_path):
    r = solidsph("show", "twisting_column", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert out.startswith("Twisting column:")
    lines = {ln.split(" = ")[0]: ln for ln in out.splitlines() if " = " in ln and "[" in ln}
    for name in ("resolution", "t_end", "cfl", "frames", "material.model", "material.density",
                 "material.youngs_modulus", "material.poisson_ratio", "twist_rate"):
        assert name in lines, f"show lacks {name}"
    assert "0.3 s  [value > 0]" in lines["t_end"]
    assert "kg m-3  [value > 0]" in lines["material.density"]
    assert "Pa  [value > 0]" in lines["material.youngs_modulus"]
    assert "[-1 < value < 0.5]" in lines["material.poisson_ratio"]
    assert "rad s-1  [0 <= value <= 500]" in lines["twist_rate"]
    assert "[integer, 4 <= value <= 64]" in lines["resolution"]  # 3 across is unstable (help)
    assert "one of: linear_elastic, neo_hookean" in lines["material.model"]


@pytest.mark.parametrize("name", sorted(COARSE))
def test_check_succeeds_on_every_preset(tmp_path, name):
    r = solidsph("check", name, *sets(*COARSE[name]), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"ok: preset {name}:")
    assert list(tmp_path.iterdir()) == []  # check writes nothing


def test_check_covers_every_preset_file():
    assert sorted(COARSE) == sorted(p.stem for p in PRESET_DIR.glob("*.py")
                                    if not p.stem.startswith("_"))


def test_python_m_solver_and_main_agree_on_presets(tmp_path, capsys, monkeypatch):
    from solver.cli import main, run_cli

    r = solidsph("presets", cwd=tmp_path)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(["presets"])
    assert exc.value.code == r.returncode == 0
    assert capsys.readouterr().out == r.stdout
    assert run_cli(["presets"]) == 0
    assert capsys.readouterr().out == r.stdout


def test_no_command_is_a_usage_error(tmp_path):
    r = solidsph(cwd=tmp_path)
    assert r.returncode == 2
    assert "usage: solidsph" in r.stderr


# --------------------------------------------------------------------------- successful runs

def _open(path):
    import xarray as xr

    return xr.open_dataset(path)


def test_run_3d_writes_a_complete_result_set(tmp_path):
    from solver import presets
    from solver.export.netcdf import check_schema, read_parameters

    over = ["resolution=4", "t_end=0.005", "frames=3", "material.poisson_ratio=0.3"]
    out = tmp_path / "cube.nc"
    r = solidsph("run", "low_dispersion_cube", *sets(*over), "--quiet", "--out", out,
                 cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout == ""  # --quiet: no summary
    with _open(out) as ds:
        assert check_schema(ds, required_fields=("x", "v", "sigma", "F", "J")) == []
        assert ds.attrs["status"] == "complete"
        assert ds.attrs["preset"] == "low_dispersion_cube"
        assert dict(ds.sizes) == {"time": 3, "particle": 64, "component": 3, "i": 3, "j": 3,
                                  "axis": 3}
        np.testing.assert_allclose(ds["time"].values, [0.0, 0.0025, 0.005], rtol=1e-12, atol=0)
        # parameters: every value used, the overrides included, round-tripped through JSON
        used = presets.load("low_dispersion_cube").resolve(
            dict(o.split("=", 1) for o in over))
        params = read_parameters(ds)
        assert params == dict(used)
        assert params["material.poisson_ratio"] == 0.3 and params["resolution"] == 4
        assert json.loads(ds.attrs["parameters"]) == params
        for name in ("x", "v", "sigma", "F", "J", "pressure", "von_mises", "kinetic_energy",
                     "strain_energy", "ballistic_energy", "external_work", "linear_momentum",
                     "angular_momentum", "dt", "step", "X", "volume", "mass", "body"):
            assert name in ds.variables, name
        for name in ("crack", "plastic_strain", "temperature"):
            assert name not in ds.variables, name
        assert np.all(np.isfinite(ds["x"].values)) and np.all(np.isfinite(ds["sigma"].values))
        assert np.all(np.diff(ds["step"].values) > 0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cube.nc"]


def test_run_without_out_writes_to_results_and_prints_a_summary(tmp_path):
    r = solidsph("run", "patch_test", *sets("dim=2", "resolution=4", "t_end=2e-5", "frames=2"),
                 cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    files = list((tmp_path / "results").glob("patch_test-*.nc"))
    assert len(files) == 1
    summary = r.stdout.strip().splitlines()
    assert summary[0].startswith("patch_test: t = 2e-05 s")
    assert str(Path("results") / files[0].name) in summary[0]
    assert "ballistic energy" in summary[0] and " J m-1 " in summary[0]  # with its unit (2-D)
    # then the probes with their units (the patch test has none) and what the preset expects
    assert summary[1:] == ["  expected: velocities stay at round-off (|v| / (|P| dt / (rho dx)) "
                           "below 1e-9), stress uniform for the whole run."]


def test_run_2d_with_vtk(tmp_path):
    import xml.etree.ElementTree as ET

    import pyvista as pv

    from solver.export.netcdf import check_schema

    out, vtk = tmp_path / "plate.nc", tmp_path / "vtk"
    r = solidsph("run", "oscillating_plate", *sets("resolution=4", "t_end=2e-4", "frames=3"),
                 "--quiet", "--out", out, "--vtk", vtk, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    with _open(out) as ds:
        assert check_schema(ds, required_fields=("x", "v", "sigma", "F", "J")) == []
        assert ds.attrs["status"] == "complete"
        assert ds.sizes["component"] == 2 and ds.sizes["time"] == 3
        n = ds.sizes["particle"]
        assert ds["x"].shape == (3, n, 2) and ds["sigma"].shape == (3, n, 3, 3)
        assert ds["volume"].attrs["units"] == "m2" and ds["kinetic_energy"].attrs["units"] == "J m-1"
        assert "probe_tip_y" in ds.variables  # the preset's PROBES
        times = ds["time"].values
        x_last = ds["x"].values[-1]
    pvd = vtk / "oscillating_plate.pvd"
    entries = ET.parse(pvd).getroot().findall("./Collection/DataSet")
    assert len(entries) == 3
    np.testing.assert_allclose([float(e.get("timestep")) for e in entries], times, rtol=1e-12)
    for e in entries:
        assert (vtk / e.get("file")).is_file()
    mesh = pv.read(vtk / entries[-1].get("file"))
    assert mesh.n_points == n
    np.testing.assert_allclose(mesh.points[:, :2], x_last, rtol=0, atol=1e-12)
    assert np.all(mesh.points[:, 2] == 0.0)
    # a second run into the same --vtk directory is refused without --overwrite ...
    before = tree(tmp_path)
    r = solidsph("run", "oscillating_plate", *sets("resolution=4", "t_end=2e-4", "frames=3"),
                 "--quiet", "--out", tmp_path / "other.nc", "--vtk", vtk, cwd=tmp_path)
    assert r.returncode == 2 and "'--vtk'" in r.stderr and str(vtk) in r.stderr
    assert tree(tmp_path) == before
    # ... and replaces both outputs with it
    r = solidsph("run", "oscillating_plate", *sets("resolution=4", "t_end=1e-4", "frames=2"),
                 "--quiet", "--out", out, "--vtk", vtk, "--overwrite", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert len(ET.parse(pvd).getroot().findall("./Collection/DataSet")) == 2
    assert sorted(p.name for p in vtk.glob("*.vtp")) == ["oscillating_plate_00000.vtp",
                                                         "oscillating_plate_00001.vtp"]
    with _open(out) as ds:
        assert ds.sizes["time"] == 2 and ds.attrs["status"] == "complete"


# --------------------------------------------------------------------------- bad inputs

L = "low_dispersion_cube"
SENTINEL = b"an existing result set: must stay byte-identical\n"

# id -> (argv after 'run' / the command, substrings the message must contain, pre-existing out)
# "{out}" in argv is replaced by the output path; files named in argv are made by _inputs.
BAD_INPUTS = {
    "nu_0.5": ([L, "--set", "material.poisson_ratio=0.5"],
               ["'material.poisson_ratio'", "value 0.5", "out of range", "-1 < value < 0.5"], False),
    "cfl_0": ([L, "--set", "cfl=0"], ["'cfl'", "value 0", "0 < value <= 1"], False),
    "resolution_1": ([L, "--set", "resolution=1"],
                     ["'resolution'", "value 1", "4 <= value <= 512"], False),
    "t_end_nan": ([L, "--set", "t_end=nan"], ["'t_end'", "'nan'", "not finite", "value > 0"], False),
    "t_end_inf": ([L, "--set", "t_end=inf"], ["'t_end'", "'inf'", "not finite"], False),
    "density_string": ([L, "--set", "material.density=heavy"],
                       ["'material.density'", "'heavy'", "not a number", "value > 0"], False),
    "resolution_float": ([L, "--set", "resolution=3.5"],
                         ["'resolution'", "'3.5'", "not an integer", "integer"], False),
    "frames_1": ([L, "--set", "frames=1"], ["'frames'", "value 1", "2 <= value"], False),
    "unknown_name": ([L, "--set", "materal.density=1000"],
                     ["'materal.density'", "'1000'", "did you mean: material.density?"], False),
    "unknown_choice": ([L, "--set", "material.model=rubber"],
                       ["'material.model'", "'rubber'", "neo_hookean", "linear_elastic"], False),
    "choice_dim_4": ([L, "--set", "dim=4"], ["'dim'", "'4'", "one of: 2, 3"], False),
    "bool_maybe": ([L, "--set", "stabilisation.limiter=maybe"],
                   ["'stabilisation.limiter'", "'maybe'", "true or false"], False),
    "set_without_eq": ([L, "--set", "resolution"], ["'--set'", "'resolution'", "NAME=VALUE"], False),
    "set_empty_name": ([L, "--set", "=3"], ["'--set'", "'=3'", "NAME=VALUE"], False),
    "unknown_preset": (["no_such_preset"],
                       ["'PRESET'", "'no_such_preset'", "not found", "low_dispersion_cube"], False),
    "preset_typo": (["lowdispersion_cube"],
                    ["'PRESET'", "'lowdispersion_cube'", "did you mean: low_dispersion_cube?"],
                    False),
    "toml_malformed": ([L, "--params", "broken.toml"],
                       ["'--params'", "broken.toml", "line 2, column 10", "invalid TOML"], False),
    "toml_unknown_key": ([L, "--params", "unknown.toml"],
                         ["'foo'", "value 3", "unknown.toml", "resolution"], False),
    "toml_bad_value": ([L, "--params", "badvalue.toml"],
                       ["'material.density'", "value -3", "value > 0", "badvalue.toml"], False),
    "toml_missing": ([L, "--params", "missing.toml"],
                     ["'--params'", "'missing.toml'", "does not exist"], False),
    "out_exists": ([L, "--set", "resolution=4", "--set", "t_end=1e-4"],
                   ["'--out'", "out.nc", "exists", "--overwrite"], True),
    "out_not_nc": ([L, "--out", "out.txt"], ["'--out'", "'out.txt'", ".nc"], False),
    "vtk_is_file": ([L, "--vtk", "a_file"], ["'--vtk'", "'a_file'", "directory"], False),
    "overwrite_but_invalid": ([L, "--overwrite", "--set", "material.poisson_ratio=0.5"],
                              ["'material.poisson_ratio'", "value 0.5"], True),
    "resolution_too_coarse": (["twisting_column", "--set", "resolution=3"],
                              ["'resolution'", "value 3", "4 <= value <= 64"], False),
    "mesh_missing": (["mesh_body", "--set", "mesh=missing.stl"],
                     ["'mesh'", "'missing.stl'", "not an existing file"], False),
}

TOML_FILES = {
    "broken.toml": "resolution = 4\n[material\ndensity = 3\n",
    "unknown.toml": "resolution = 4\nfoo = 3\n",
    "badvalue.toml": "resolution = 4\n[material]\ndensity = -3\n",
}


def test_bad_input_table_has_at_least_15_cases():
    assert len(BAD_INPUTS) >= 15


@pytest.fixture(scope="module")
def bad_input_runs(tmp_path_factory):
    """Run every case of `BAD_INPUTS` at once (each in its own directory; they take about
    a second each, mostly imports): case -> (CompletedProcess-like, dir, tree before)."""
    procs, running = {}, []
    for case, (argv, _expected, pre_existing) in BAD_INPUTS.items():
        d = tmp_path_factory.mktemp(case)
        for name, text in TOML_FILES.items():
            (d / name).write_text(text)
        (d / "a_file").write_text("not a directory\n")
        if pre_existing:
            (d / "out.nc").write_bytes(SENTINEL)
        if "--out" not in argv:
            argv = [*argv, "--out", "out.nc"]
        before = tree(d)
        while len(running) >= max(2, os.cpu_count() or 1):  # bounded concurrency
            running = [q for q in running if q.poll() is None]
            time.sleep(0.02)
        p = subprocess.Popen([sys.executable, "-m", "solver", "run", *argv, "--quiet"], cwd=d,
                             env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs[case] = (p, d, before)
        running.append(p)
    results = {}
    for case, (p, d, before) in procs.items():
        stdout, stderr = p.communicate(timeout=300)
        results[case] = (subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr), d,
                         before)
    return results


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_exits_2_names_parameter_and_value_and_writes_nothing(bad_input_runs, case):
    _argv, expected, pre_existing = BAD_INPUTS[case]
    r, d, before = bad_input_runs[case]
    assert r.returncode == 2, (r.returncode, r.stderr)
    err = r.stderr.strip()
    assert err.startswith("error: ") and "Traceback" not in err, err
    assert len(err.splitlines()) == 1, err
    for s in expected:
        assert s in err, f"{s!r} not in {err!r}"
    assert "allowed" in err, err
    assert r.stdout == ""
    assert tree(d) == before  # nothing written, nothing overwritten
    out = d / "out.nc"
    if pre_existing:
        assert out.read_bytes() == SENTINEL
    else:
        assert not out.exists()


@pytest.mark.parametrize("command", ["check", "show"])
def test_other_commands_reject_an_unknown_preset(tmp_path, command):
    r = solidsph(command, "no_such_preset", cwd=tmp_path)
    assert r.returncode == 2
    assert "'PRESET'" in r.stderr and "'no_such_preset'" in r.stderr


def test_check_rejects_bad_values(tmp_path):
    r = solidsph("check", L, "--set", "material.poisson_ratio=0.5", cwd=tmp_path)
    assert r.returncode == 2 and "'material.poisson_ratio'" in r.stderr and "0.5" in r.stderr


def test_set_wins_over_params_file(tmp_path):
    (tmp_path / "p.toml").write_text("resolution = 4\nframes = 2\n[material]\npoisson_ratio = 0.7\n")
    r = solidsph("check", L, "--params", "p.toml", "--set", "material.poisson_ratio=0.25",
                 cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = solidsph("check", L, "--params", "p.toml", cwd=tmp_path)
    assert r.returncode == 2 and "value 0.7" in r.stderr and "p.toml" in r.stderr


# --------------------------------------------------------------------------- numerical failure

VIOLENT_PRESET = '''"""Violent box: a small neo-Hookean box crushed by a huge inward velocity (must fail).

Purpose: exercise the numerical-failure path of `solidsph run` (exit status 3).
Expected: J <= 0 or a non-finite value within a few steps.
Reference: none (test fixture).
"""

import numpy as np

from solver.presets import material_from, material_parameters, scene_options, standard_parameters
from solver.reference import box_particles
from solver.scene import Scene

PARAMETERS = standard_parameters(
    resolution=4, resolution_help="particles across the unit box (1/dx)", t_end=0.01, frames=3,
    angular_projection=False,
) + material_parameters(model="neo_hookean", density=1100.0, youngs_modulus=17e6,
                        poisson_ratio=0.45)


def build(P):
    dx = 1.0 / P["resolution"]
    X, vol = box_particles([0.0] * 3, [1.0] * 3, dx, 3)
    centre = np.array([0.5, 0.5, 0.5])
    return Scene(X, vol, dx, 3, material_from(P), [],
                 initial_velocity=lambda X: -1e4 * (X - centre), **scene_options(P))
'''


def test_numerical_failure_exits_3_and_keeps_the_frames_so_far(tmp_path):
    import re

    from solver.export.netcdf import check_schema

    preset = tmp_path / "violent_box.py"
    preset.write_text(VIOLENT_PRESET)
    out = tmp_path / "violent.nc"
    r = solidsph("run", preset, "--quiet", "--out", out, cwd=tmp_path)
    assert r.returncode == 3, (r.returncode, r.stderr)
    err = r.stderr
    assert "Traceback" not in err
    assert err.startswith("numerical failure: ")
    m = re.search(r"(non-finite (\w+)|J = \S+ <= 0) at particle (\d+) \(X = [^)]*\) "
                  r"at t = (\S+) s, step (\d+)", err)
    assert m, err
    t_fail = float(m.group(4))
    assert 0.0 < t_fail < 0.01 and int(m.group(5)) >= 1
    assert str(out) in err
    with _open(out) as ds:
        assert check_schema(ds, required_fields=("x", "v")) == []
        status = ds.attrs["status"]
        assert status.startswith("failed: ")
        assert f"at particle {m.group(3)}" in status
        assert ds.sizes["time"] >= 1
        assert ds["time"].values[0] == 0.0
        assert np.all(ds["time"].values <= t_fail)
        assert np.all(np.isfinite(ds["x"].values[0]))
        assert ds.attrs["preset"] == "violent_box"


def test_presets_into_a_closed_pipe_ends_without_a_traceback():
    """`solidsph presets | head`: the reader has gone; no BrokenPipeError traceback."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    p = subprocess.Popen([sys.executable, "-m", "solver", "presets"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env=env)
    p.stdout.close()  # before the first line is written
    err = p.stderr.read().decode()
    assert p.wait(60) == 141, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err
