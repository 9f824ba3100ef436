"""Smoke tests of every ``solidsph bench`` command at tiny sizes (``--tiny``).

Each benchmark must write ``NAME.md`` (a Markdown table with numbers), ``NAME.json`` (raw
numbers) and at least one PNG into ``--out``, print the table and exit 0; ``throughput``
keeps its fixed last line. Peers are not installed here (``--no-peers``): the full runs are
for people (docs/benchmarks.md).
"""

import json
import re

import pytest

from solver.cli import run_cli

NUMBER = re.compile(r"\|\s*[-+]?\d+(\.\d+)?(e[-+]?\d+)?\s*\|")


def _numbers_in(obj):
    if isinstance(obj, dict):
        return sum(_numbers_in(v) for v in obj.values())
    if isinstance(obj, list):
        return sum(_numbers_in(v) for v in obj)
    return int(isinstance(obj, (int, float)) and not isinstance(obj, bool))


@pytest.mark.parametrize("name,extra", [
    ("convergence", []),
    ("work-precision", ["--no-peers"]),
    ("stability", ["--threads", "1"]),
    ("scaling", []),
    ("features", ["--threads", "1"]),
    ("fracture", ["--threads", "1"]),
])
def test_bench_writes_table_json_png(tmp_path, capsys, name, extra):
    out = tmp_path / name
    assert run_cli(["bench", name, "--tiny", "--out", str(out)] + extra) == 0
    printed = capsys.readouterr().out
    md = (out / f"{name}.md").read_text()
    assert "|---|" in md and NUMBER.search(md), md[:500]
    assert "|---|" in printed and "written:" in printed
    assert f"solidsph bench {name}" in md and "--tiny" in md  # the command is recorded
    data = json.loads((out / f"{name}.json").read_text())
    assert data["machine"]["cores"] >= 1
    assert _numbers_in(data) > 10
    pngs = list(out.glob("*.png"))
    assert pngs and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)


def test_convergence_orders_are_numbers(tmp_path, capsys):
    out = tmp_path / "c"
    assert run_cli(["bench", "convergence", "--resolutions", "4,8", "--resolutions-3d", "",
                    "--h-factors", "1.3", "--box-resolutions", "", "--out", str(out)]) == 0
    data = json.loads((out / "convergence.json").read_text())
    cases = data["cases"]
    assert {c["dim"] for c in cases} == {2}
    rec = [c for c in cases if c["reconstruction"]][0]
    # second order with reconstruction: 1.93 measured; a 10 % weaker reconstruction gives
    # 1.74, so the band must exclude it
    assert 1.85 <= rec["velocity_order"][0] <= 2.3
    norec = [c for c in cases if not c["reconstruction"]]
    assert norec and norec[0]["velocity_order"][0] < 1.5  # first order without it (0.83)


def test_plate_metrics_on_stored_series():
    """The peers' stored series (../shared/reference/data). Skipped only where the folder is
    absent (a clone without shared/); where it is there (CI), an unreadable or empty set
    fails."""
    from solver.benchmarks.work_precision import REFERENCE_DATA, plate_metrics, stored_series

    if not REFERENCE_DATA.is_dir():
        pytest.skip(f"{REFERENCE_DATA} is absent (no shared/ beside the clone)")
    series = stored_series()
    assert {"sphinxsys", "pysph", "lammps_machdyn"} <= set(series), sorted(series)
    m = plate_metrics(*series["sphinxsys"][:2])
    assert m["period_zero"] == pytest.approx(0.278, abs=0.002)  # benchmarks.md §6
    m = plate_metrics(*series["pysph"][:2])
    assert m["period_zero"] == pytest.approx(0.290, abs=0.002)
    assert 0.78 < m["amp_kept"] < 0.86  # "about 18 %" lost


def test_throughput_last_line(capsys):
    assert run_cli(["bench", "throughput", "--tiny"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert re.fullmatch(r"throughput: particle_steps_per_s=\S+ pairs_per_s=\S+ particles=\d+ dim=3 "
                        r"threads=\d+", last), last


def test_bench_rejects_bad_out(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert run_cli(["bench", "convergence", "--tiny", "--out", str(f)]) == 2
    assert "--out" in capsys.readouterr().err


FAKE_SPHINXSYS = r"""#!/bin/sh
# stands in for SPHinXsys's test_2d_oscillating_beam: a tip series of period 0.278 s
mkdir -p output
awk 'BEGIN { print "run_time   Position[0]"; for (i = 0; i <= 100; i++) { t = i * 0.01;
  printf "%.4f 0.2 %.6f\n", t, 0.1 * sin(2 * 3.14159265358979 * t / 0.278) } }' > output/BeamObserver_Position.dat
echo "N=100 Time: 0.01	dt: 1e-4"
echo "Total wall time for computation: 0.25 seconds."
"""


def test_work_precision_beside_a_sphinxsys_executable(tmp_path, capsys):
    fake = tmp_path / "test_2d_oscillating_beam"
    fake.write_text(FAKE_SPHINXSYS)
    fake.chmod(0o755)
    out = tmp_path / "wp"
    assert run_cli(["bench", "work-precision", "--tiny", "--no-peers", "--resolutions", "",
                    "--resolutions-3d", "", "--plate-resolutions", "", "--rounds", "2",
                    "--sphinxsys", str(fake), "--out", str(out)]) == 0
    data = json.loads((out / "work-precision.json").read_text())
    recs = data["sphinxsys_rounds"]
    assert [r["order"] for r in recs] == [["ours", "sphinxsys"], ["sphinxsys", "ours"]]  # alternating
    for r in recs:
        assert r["ours"]["exit"] == 0 and r["sphinxsys"]["exit"] == 0
        assert r["ratio"] == pytest.approx(r["ours"]["wall_s"] / r["sphinxsys"]["wall_s"])
        # CPU of the whole process (children included): ours runs Python and its kernels
        assert 0.0 < r["ours"]["cpu_s"] <= 1.05 * r["ours"]["wall_s"] * 2
        if r["sphinxsys"]["cpu_s"] > 0:  # a shell script may finish within one clock tick
            assert r["cpu_ratio"] == pytest.approx(r["ours"]["cpu_s"] / r["sphinxsys"]["cpu_s"])
        assert r["sphinxsys"]["solver_s"] == 0.25 and r["sphinxsys"]["steps"] == 100
        assert r["sphinxsys"]["period_zero"] == pytest.approx(0.278, rel=0.02)  # read back
        assert len(r["ours"]["tip_y"]) >= 2 and r["ours"]["t"][-1] == pytest.approx(0.01)
    md = (out / "work-precision.md").read_text()
    assert "Median ratio ours/SPHinXsys" in md and "saint_venant_kirchhoff" in md


def test_work_precision_names_a_missing_sphinxsys(tmp_path, capsys):
    assert run_cli(["bench", "work-precision", "--tiny", "--no-peers", "--plate-resolutions", "",
                    "--sphinxsys", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "--sphinxsys" in err and "nowhere" in err and "allowed" in err


def test_profile_times_every_kernel_against_the_roofline(tmp_path, capsys):
    out = tmp_path / "p"
    assert run_cli(["bench", "profile", "--tiny", "--threads", "1", "--out", str(out)]) == 0
    data = json.loads((out / "profile.json").read_text())
    assert data["bandwidth_B_per_s"] > 1e8 and data["dp_peak_flop_per_s"] > 1e8
    for case in data["cases"]:
        rows = {r["kernel"]: r for r in case["rows"]}
        # the pair passes run twice per RK2 step (the block), once per Verlet step (the plate's
        # default integrator=auto); shares add up to the step
        calls = {"rk2": 2, "verlet": 1}[case["integrator"]]
        assert case["integrator"] == ("verlet" if case["case"] == "plate" else "rk2")
        assert rows["momentum_pass"]["calls_per_step"] == calls == rows["gradient_pass"]["calls_per_step"]
        assert sum(r["share"] for r in case["rows"]) == pytest.approx(1.0, abs=1e-9)
        assert 0.0 < rows["momentum_pass"]["of_bound"] and rows["momentum_pass"]["flops"] > 0
        # the plate's steps run compiled (one numba call, solver.verlet_loop): its whole step
        # is timed too; the block (RK2) takes the Python path
        assert case["step_path"] == ("compiled" if case["case"] == "plate" else "python")
        if case["step_path"] == "compiled":
            assert 0.0 < case["s_per_step_compiled_run"] and 0.0 < case["s_per_step_compiled"]
    assert "roofline" in (out / "profile.md").read_text()
    assert "compiled path's whole step" in (out / "profile.md").read_text()
