"""Probes beside their expected ranges: the presets' ``EXPECTED`` records
(`solver.presets.ExpectedRange`), the CLI summary's verdicts and the result set's attributes.

The range check must be able to fail: the prescribed-speed crack's wedge-error ranges are
those measured at its default resolution (100, dx = 1 mm: 6.2 / 7.0 % with the crack line
between two rows, rounded up to 6.5 / 7.5 %); at resolution 80 the errors are larger
(7.4 / 12.0 %, measured 2026-12-15) and the
summary must say "OUT of range".
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from solver import presets
from solver.params import ParameterError

ROOT = Path(__file__).resolve().parent.parent
ENV_PATH = str(ROOT)

#: the presets that declare expected ranges, and the probes they cover
WITH_RANGES = {
    "taylor_bar": {"final_length", "impact_radius", "peak_plastic_strain"},
    "kalthoff_winkler": {"crack_angle"},
    "prescribed_speed_crack": {"mach_v_error", "mach_sigma_error"},
    "notched_plate_hole": {"cracked_into_hole", "cracked_to_edge"},
}

LINE = re.compile(r"^  (\w+) = (\S+)(?: (\S+))?   expected \[(\S+), (\S+)\](?: \S+)? \((.*)\): "
                  r"(in range|OUT of range|not available|not compared: .*)$")


def _solidsph(*args, cwd):
    import os

    return subprocess.run([sys.executable, "-m", "solver", *map(str, args)], cwd=cwd,
                          env={**os.environ, "PYTHONPATH": ENV_PATH}, capture_output=True,
                          text=True, timeout=600)


def test_every_declared_range_is_well_formed_and_matches_its_probe_unit():
    for name in presets.available():
        pr = presets.load(name)
        exp = pr.expected
        assert set(exp) == WITH_RANGES.get(name, set()), name
        if not exp:
            continue
        units = presets.probe_units(pr.module.PROBES)
        for probe, e in exp.items():
            assert e.lo <= e.hi and e.source, (name, probe)
            if probe in units:  # the others are added by build() and checked there
                assert units[probe] == e.unit, (name, probe)


def test_range_verdicts():
    e = presets.ExpectedRange("x", 1.0, 2.0, "m", "here")
    got = presets.compare_expected({"x": e}, {"x": 2.5})
    assert got == {"x": "OUT of range"}
    assert presets.compare_expected({"x": e}, {"x": 1.0}) == {"x": "in range"}
    assert presets.compare_expected({"x": e}, {"x": math.nan}) == {"x": "not available"}
    assert not e.contains(math.nan)


def _preset_file(tmp_path, expected):
    p = tmp_path / "ranged.py"
    p.write_text(textwrap.dedent(f'''\
        """A two-particle stand-in."""
        import numpy as np
        from solver.presets import material_from, material_parameters, scene_options, standard_parameters
        from solver.reference import box_particles
        from solver.scene import Scene
        nan = float("nan")

        PARAMETERS = standard_parameters(resolution=4, resolution_help="n", t_end=1e-6) + \\
            material_parameters(model="linear_elastic", density=1000.0, youngs_modulus=1e6,
                                poisson_ratio=0.3)

        def length(sim):
            """Length (m) of the box."""
            return 1.0

        PROBES = {{"length": length}}
        EXPECTED = {expected!r}

        def build(P):
            X, vol = box_particles([0, 0], [1, 1], 1 / P["resolution"], 2)
            return Scene(X, vol, 1 / P["resolution"], 2, material_from(P), [], **scene_options(P))
        '''))
    return p


@pytest.mark.parametrize("record, needle", [
    ({"length": {"range": (2.0, 1.0), "unit": "m", "source": "s"}}, "lo <= hi"),
    ({"length": {"range": (float("nan"), 1.0), "unit": "m", "source": "s"}}, "lo <= hi"),
    ({"length": {"range": (0.0, 1.0), "unit": "m"}}, "keys range, unit, source"),
    ({"length": {"range": (0.0, 1.0), "unit": "m", "source": ""}}, "non-empty"),
    ({"length": {"range": "0..1", "unit": "m", "source": "s"}}, "two numbers"),
])
def test_a_malformed_record_is_refused_at_load(tmp_path, record, needle):
    with pytest.raises(ParameterError, match=re.escape(needle)):
        presets.load(str(_preset_file(tmp_path, record)))


def test_a_range_in_the_wrong_unit_or_for_no_probe_is_refused_at_build(tmp_path):
    pr = presets.load(str(_preset_file(
        tmp_path, {"length": {"range": (0.0, 2.0), "unit": "mm", "source": "s"}})))
    with pytest.raises(ParameterError, match="has unit 'mm' but the probe is in 'm'"):
        pr.build(pr.resolve())
    pr = presets.load(str(_preset_file(
        tmp_path, {"width": {"range": (0.0, 2.0), "unit": "m", "source": "s"}})))
    with pytest.raises(ParameterError, match="names probe 'width'"):
        pr.build(pr.resolve())
    r = _solidsph("check", pr.path, cwd=tmp_path)  # the CLI: a clear error, exit status 2
    assert r.returncode == 2 and "names probe 'width'" in r.stderr, (r.returncode, r.stderr)


def test_cli_summary_puts_each_probe_beside_its_range_and_says_when_it_is_out(tmp_path):
    import xarray as xr

    out = tmp_path / "psc.nc"
    r = _solidsph("run", "prescribed_speed_crack", "--set", "resolution=80", "--out", out,
                  cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = {m.group(1): m for m in map(LINE.match, r.stdout.splitlines()) if m}
    assert set(lines) == WITH_RANGES["prescribed_speed_crack"], r.stdout
    for m in lines.values():
        v, lo, hi, verdict = float(m.group(2)), float(m.group(4)), float(m.group(5)), m.group(7)
        assert verdict == ("in range" if lo <= v <= hi else "OUT of range"), m.group(0)
        assert "docs/benchmarks.md section 6" in m.group(6)
    # at resolution 80 the velocity error (7.4 %) is outside the 6.5 % of resolution 100
    assert lines["mach_v_error"].group(7) == "OUT of range", r.stdout
    assert float(lines["mach_v_error"].group(2)) > 0.065
    with xr.open_dataset(out) as ds:
        a = ds["probe_mach_v_error"].attrs
        assert list(a["expected_range"]) == [0.0, 0.065]
        assert a["expected_applies"] == "yes" and "6.2 %" in a["expected_source"]
        assert a["expected_at"] == "resolution 100 or finer"
        assert "expected_range" not in ds["probe_mach_angle_exact"].attrs


def test_cli_summary_does_not_compare_when_physical_parameters_changed(tmp_path):
    r = _solidsph("run", "prescribed_speed_crack", "--set", "resolution=20", "--set",
                  "prestress=6e6", "--set", "frames=2", "--out", tmp_path / "a.nc",
                  cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    got = [m.group(7) for m in map(LINE.match, r.stdout.splitlines()) if m]
    assert got == ["not compared: prestress differ from the defaults the range is for"] * 2, \
        r.stdout


def test_workbench_draws_the_band_in_the_display_unit_with_a_legend_entry():
    from bokeh.plotting import figure

    from app.expected import add_expected_bands

    pr = presets.load("taylor_bar")
    fig = figure()
    names = ["final_length", "impact_radius", "wall_force"]
    for p in names:
        fig.line("t", f"plot_probe_{p}", source={"t": [], **{f"plot_probe_{q}": [] for q in names}},
                 legend_label=p)
    attrs = presets.expected_attributes(pr, pr.resolve({"material.yield_stress": 5e8}))
    boxes = add_expected_bands(fig, names, pr.expected, 1e3, "mm", ["red", "green", "blue"],
                               attrs)
    assert [b.name for b in boxes] == ["expected_final_length", "expected_impact_radius"]
    assert (boxes[0].bottom, boxes[0].top) == pytest.approx((21.4, 21.5))  # mm
    labels = [it.label["value"] for it in fig.legend[0].items]
    assert labels[3] == ("final_length: expected [21.4, 21.5] mm (benchmarks.md section 7 "
                         "[2nd], for the default parameters)")
    assert boxes[0].hatch_pattern == "/"  # the yield stress differs: hatched
    boxes = add_expected_bands(figure(), names, pr.expected, 1e3, "mm", ["red", "green", "blue"],
                               presets.expected_attributes(pr, pr.resolve()))
    assert boxes[0].hatch_pattern is None


def test_show_lists_the_expected_ranges(tmp_path):
    r = _solidsph("show", "kalthoff_winkler", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "expected final probe values (for the default physical parameters):" in r.stdout
    assert "  crack_angle in [65, 75] degree  (../shared/reference/benchmarks.md section 9" \
        in r.stdout
    r = _solidsph("show", "twisting_column", cwd=tmp_path)
    assert "expected final probe values" not in r.stdout
