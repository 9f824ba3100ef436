"""The workbench's run controller, without a browser: commands, frames, edits, export."""

import threading
import time

import numpy as np
import pytest

from app.controller import EditRefused, LatestSlot, RunController
from solver import presets
from solver.cli import run_cli

LO = presets.load("twisting_column").params["resolution"].lo  # the coarsest column allowed
TWIST = {"resolution": LO, "t_end": 0.05, "frames": 6}
# a run that cannot end or blow up before a test's interaction, however fast the machine:
# a gentle twist (small strain, the upwind dissipation makes the energy decay) and an end
# time of thousands of seconds (millions of steps)
TWIST_ENDLESS = {"resolution": LO, "twist_rate": 20.0, "t_end": 5000.0, "frames": 11}
BEND = {"resolution": 4, "t_end": 0.02, "frames": 5}


def _column_particles(res):
    return res * res * 6 * res


@pytest.fixture
def twist(tmp_path):
    c = RunController("twisting_column", TWIST, export_dir=tmp_path / "exports").ready(120)
    yield c
    c.close()


@pytest.fixture
def bend(tmp_path):
    c = RunController("bending_column", BEND, export_dir=tmp_path / "exports").ready(120)
    yield c
    c.close()


@pytest.fixture
def twist_long(tmp_path):
    # a pause issued after a few steps must never meet the end of the run (with 0.05 s a
    # loaded machine ran to step 106 of 107 before the pause landed) nor a blow-up (at
    # resolution 3 and 100 rad/s the column failed at t = 2.13 s, reached by a fast machine
    # before the pause): an endless, gentle run
    c = RunController("twisting_column", TWIST_ENDLESS,
                      export_dir=tmp_path / "exports").ready(120)
    yield c
    c.close()


def test_start_pause_step(twist_long):
    twist = twist_long
    s = twist.status()
    assert s["state"] == "idle" and s["step"] == 0 and s["particles"] == _column_particles(LO)
    twist.run().result(10)
    s = twist.wait_for(lambda s: s["step"] >= 5, 60)
    assert s["state"] in ("running", "compiling")
    twist.pause().result(10)
    s1 = twist.status()
    assert s1["state"] == "paused"
    time.sleep(0.2)
    assert twist.status()["step"] == s1["step"]  # paused means no steps
    n = twist.step().result(10)
    assert n == s1["step"] + 1 and twist.status()["step"] == n
    assert twist.status()["state"] == "paused"
    assert twist.step(3).result(10) == n + 3


def test_run_to_end_matches_the_cli(twist, tmp_path):
    """The page and the headless CLI run the identical preset code: same frames."""
    twist.run().result(10)
    s = twist.wait_for(lambda s: s["state"] == "finished", 120)
    assert s["t"] == pytest.approx(TWIST["t_end"])
    assert s["frames_recorded"] == TWIST["frames"]
    assert twist.run().result(10) == "finished"  # nothing more to do
    out = twist.export(vtk=False)
    cli_out = tmp_path / "cli.nc"
    sets = [x for k, v in TWIST.items() for x in ("--set", f"{k}={v}")]
    assert run_cli(["run", "twisting_column", *sets, "--quiet", "--out", str(cli_out)]) == 0
    import xarray as xr

    with xr.open_dataset(out["netcdf"]) as a, xr.open_dataset(cli_out) as b:
        assert a.attrs["status"] == "complete"
        np.testing.assert_allclose(a.time, np.linspace(0, TWIST["t_end"], TWIST["frames"]))
        np.testing.assert_allclose(a.time, b.time, rtol=0, atol=1e-15)
        np.testing.assert_allclose(a.x, b.x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a.probe_top_rotation, b.probe_top_rotation, rtol=1e-9, atol=1e-12)
        assert a.attrs["parameters"] == b.attrs["parameters"]


def test_frames_delivered_at_a_wall_clock_cadence(tmp_path):
    """Live frames follow the wall-clock cadence (at most ``frame_rate`` per second), not the
    step rate, and two consumers see the same run. Machine-speed independent: it waits for a
    number of frames (not for a time) and bounds the cadence from one side only (a slow
    machine gives fewer frames, never more)."""
    rate = 20
    c = RunController("twisting_column", TWIST_ENDLESS, frame_rate=rate,
                      live_fields=("von_mises", "speed"), export_dir=tmp_path).ready(120)
    try:
        first = c.frames.latest()
        assert first is not None and first.step == 0 and first.x.dtype == np.float32
        assert first.x.shape == (c.status()["particles"], 3)
        assert set(first.fields) == {"von_mises", "speed"}
        got = {"a": [], "b": []}
        want = 8

        def consume(key):  # two consumers (two browser tabs) see the same run
            seq = c.frames.seq
            while len(got[key]) < want:
                fr = c.frames.wait_newer(seq, 60)
                if fr is None:
                    return
                seq = fr.seq
                got[key].append((time.monotonic(), fr.step, fr.seq))

        c.run().result(10)
        c.wait_for(lambda s: s["step"] > 0, 60)
        threads = [threading.Thread(target=consume, args=(k,)) for k in got]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        c.pause().result(10)
        for key, frames in got.items():
            assert len(frames) == want, (key, len(frames))
            steps = [s for _, s, _ in frames]
            assert steps == sorted(steps) and steps[-1] > steps[0]
            # never faster than the cadence: want - 1 intervals of at least 1/rate (a
            # consumer's wake-up jitter shortens at most the first and the last)
            span = frames[-1][0] - frames[0][0]
            assert span >= 0.5 * (want - 1) / rate, (key, span)
        # both consumers saw frames of the one run (the same sequence numbers)
        assert {q for _, _, q in got["a"]} & {q for _, _, q in got["b"]}
        s = c.status()
        # at most one frame per step (a frame is never published twice or without a step;
        # how many steps fall between two frames depends on the machine, so it is not asked)
        assert c.frames.seq <= s["step"] + 1, (c.frames.seq, s["step"])
        c.set_live_fields(["J", "pressure"])
        c.step().result(10)
        assert set(c.frames.latest().fields) == {"J", "pressure"}
    finally:
        c.close()


def test_latest_slot_never_blocks_the_producer():
    slot = LatestSlot()
    for i in range(10000):
        slot.put(i)  # nobody consumes: put returns every time (no queue to fill)
    assert slot.latest() == 9999 and slot.seq == 10000
    assert slot.wait_newer(10000, timeout=0.01) is None
    assert slot.wait_newer(9999, timeout=0.01) == 9999


def test_reset_and_rebuild(twist):
    twist.step(4).result(30)
    gen = twist.generation
    twist.reset().result(60)
    s = twist.status()
    assert s["step"] == 0 and s["t"] == 0.0 and s["state"] == "idle" and s["generation"] == gen + 1
    # a parameter that needs a rebuild is pending until then
    r = twist.set_param("h_factor", "1.4")
    assert r["live"] is False and twist.pending == {"h_factor": 1.4}
    assert twist.P["h_factor"] == 1.3
    assert twist.status()["pending"] == {"h_factor": 1.4}
    twist.step().result(10)
    twist.rebuild({"resolution": LO + 1}).result(60)
    s = twist.status()
    assert twist.P["h_factor"] == 1.4 and twist.P["resolution"] == LO + 1
    assert s["particles"] == _column_particles(LO + 1) and s["pending"] == {} and s["step"] == 0
    assert twist.frames.latest().x.shape == (_column_particles(LO + 1), 3)
    # another preset
    twist.load_preset("low_dispersion_cube", {"resolution": 4}).result(60)
    assert twist.status()["preset"] == "low_dispersion_cube" and twist.status()["particles"] == 64


def test_live_edit_applied_between_two_steps(bend):
    """bending_column's live 'traction' maps onto the 'top' Traction between two steps."""
    bend.step(3).result(30)
    sim = bend._sim

    def top():  # the running record (a live edit replaces it, it does not patch it)
        kind, i = sim.boundary("top")
        return kind.records[i]

    old = top()
    assert tuple(old.value) == (30e3, 0, 0)
    r = bend.set_param("traction", "45000")
    assert r["live"] is True
    applied = r["future"].result(10)
    assert applied["step"] == 3 and applied["changed"] == ["top"]  # no step taken meanwhile
    assert tuple(top().value) == (45e3, 0, 0) and bend.P["traction"] == 45e3
    assert top() is not old and tuple(old.value) == (30e3, 0, 0)  # replaced, not patched
    assert top() in sim.scene.boundaries and old not in sim.scene.boundaries
    assert bend.status()["step"] == 3 and bend.pending == {}
    # the force on the next step is the new one: the external power at the same state
    # scales with it (30 -> 45 kPa: 1.5 times)
    assert bend.status()["edits"][0]["name"] == "traction"
    kind, i = sim.boundary("top")
    new = kind.records[i]
    kind.records[i] = old  # the same state under the old record, then the new one
    p_old = sim.rhs(sim.U.copy(), sim.t, np.zeros_like(sim.U))
    kind.records[i] = new
    p_new = sim.rhs(sim.U.copy(), sim.t, np.zeros_like(sim.U))
    assert p_old > 0 and p_new == pytest.approx(1.5 * p_old, rel=1e-12)
    w0 = sim.external_work
    bend.step().result(10)
    dw = sim.external_work - w0
    # the step's work is the new force's (the top face accelerates from rest: the stage
    # powers grow within the step, so the work is above dt * p_new, and far above what the
    # old force would have done)
    assert dw >= sim.dt * p_new > 1.4 * sim.dt * p_old
    # and while running: applied at some step boundary, the run goes on
    bend.run().result(10)
    r = bend.set_param("ramp_time", "0.01")
    applied = r["future"].result(10)
    assert applied["step"] >= 4
    assert top().time.times[1] == pytest.approx(0.01)
    bend.pause().result(10)
    # the edits go into the export
    import json

    import xarray as xr

    out = bend.export(vtk=False)
    with xr.open_dataset(out["netcdf"]) as ds:
        edits = json.loads(ds.attrs["edit_log"])
        assert [e["name"] for e in edits] == ["traction", "ramp_time"]
        assert edits[0]["new"] == 45e3 and edits[0]["old"] != 45e3
        # `parameters` keeps the values the run started from, the log every later one
        assert json.loads(ds.attrs["parameters"])["traction"] == edits[0]["old"]


def test_live_material_edit_while_running(twist_long):
    """A stiffer E while running: c_p and the next CFL step follow at once (c_p ∝ sqrt E,
    Δt ∝ 1/c_p at the same state), the run never goes back to t = 0, the edit is logged with
    its old and new values, and softening again restores the speeds."""
    c = twist_long
    gen = c.generation
    c.run().result(10)
    c.wait_for(lambda s: s["step"] >= 3, 60)
    cp0 = c._sim.cp
    r = c.set_param("material.youngs_modulus", "68e6")  # 4 E: twice the wave speeds
    assert r["live"] is True
    a = r["future"].result(30)
    assert a["c_p"] == pytest.approx(2 * cp0, rel=1e-12)
    assert a["dt_next"] == pytest.approx(0.5 * a["dt_before"], rel=1e-12)
    assert a["changed"] == ["material"] and a["energy_jump"] > 0  # the same F stores more
    assert (a["old"], a["new"]) == (17e6, 68e6) and a["step"] >= 3
    s = c.wait_for(lambda s: s["step"] >= a["step"] + 3, 60)
    assert s["state"] == "running" and s["t"] > a["time"] > 0 and c.generation == gen
    assert c._sim.material.rho == 1100.0 and c.P["material.youngs_modulus"] == 68e6
    hist = c.history.since(0)
    assert max(hist["c_p"]) == pytest.approx(2 * cp0, rel=1e-12)
    assert min(hist["time"][1:]) > 0 and hist["time"] == sorted(hist["time"])
    # soften again: the speeds come back, both edits logged in order
    b = c.set_param("material.youngs_modulus", "17e6")["future"].result(30)
    assert b["c_p"] == pytest.approx(cp0, rel=1e-12) and b["step"] >= a["step"]
    log = c.status()["edits"]
    assert [(e["old"], e["new"]) for e in log] == [(17e6, 68e6), (68e6, 17e6)]
    # the edits' energy jumps are accounted: the certificate still holds
    c.pause().result(10)
    assert c.status()["ballistic"]["ok"], c.status()["ballistic"]["text"]
    assert c.history.column("edit_work")[-1] == pytest.approx(a["energy_jump"] + b["energy_jump"])


def test_live_density_keeps_the_velocities(twist_long):
    c = twist_long
    c.step(3).result(30)
    sim = c._sim
    v0, m0, cs0 = sim.v.copy(), sim.mass.copy(), sim.cs
    a = c.set_param("material.density", "4400")["future"].result(30)  # 4 ρ0: half the speeds
    assert np.array_equal(sim.v, v0) and np.allclose(sim.mass, 4 * m0, rtol=1e-15)
    assert a["c_s"] == pytest.approx(0.5 * cs0, rel=1e-12)
    assert sim.disc.stab.rho == 4400.0 and sim.disc.stab.cs == a["c_s"]


def _model_params(model):
    from solver.materials.registry import model as M

    return [p.name for p in M(model).params + M(model).opt_in]


@pytest.mark.parametrize("preset,model", [
    ("twisting_column", "linear_elastic"), ("twisting_column", "neo_hookean"),
    ("twisting_column", "mooney_rivlin"), ("twisting_column", "saint_venant_kirchhoff"),
    ("twisting_column", "yeoh"), ("taylor_bar", "hencky_von_mises")])
def test_every_material_parameter_is_live(preset, model, tmp_path):
    """Each constant of each model (E, ν, ρ0 and the model's own) lands in the running
    record between two steps, without a rebuild; the model itself needs one."""
    over = {"resolution": 2 if preset == "taylor_bar" else LO, "material.model": model}
    with RunController(preset, over, export_dir=tmp_path).ready(120) as c:
        c.step(2).result(60)
        sim, gen = c._sim, c.generation
        names = ["youngs_modulus", "poisson_ratio", "density"] + _model_params(model)
        for short in names:
            name = f"material.{short}"
            spec = c.preset.params[name]
            assert spec.live, name
            old_rec, v = sim.material, c.P[name]
            new = v * 1.1 if v else (0.1 * c.P["material.youngs_modulus"] if spec.unit == "Pa"
                                     else 0.1)
            a = c.set_param(name, repr(new))["future"].result(30)
            assert a["changed"] == ["material"] and sim.material != old_rec, name
            assert c.generation == gen and sim.step_count == 2
        r = c.set_param("material.model", "linear_elastic" if model != "linear_elastic"
                        else "neo_hookean")
        assert r["live"] is False and c.pending


def test_timeline_replays_recorded_frames(twist):
    """After the end: frame k replays exactly as recorded, frame by frame, played, looped;
    then "continue to" a later t_end goes on from where the run stood."""
    c = twist
    c.run().result(10)
    c.wait_for(lambda s: s["state"] == "finished", 120)
    n = c.status()["timeline_frames"]
    assert n >= 10 and c.status()["timeline_time"] == pytest.approx(0.05)
    k = n // 2
    rec = c._timeline[k]
    r = c.replay(k).result(10)
    fr = c.frames.latest()
    assert r["index"] == k and fr.replay == k and (fr.time, fr.step) == (rec.time, rec.step)
    assert np.array_equal(fr.x, rec.x) and fr.fields.keys() == rec.fields.keys()
    assert all(np.array_equal(fr.fields[f], rec.fields[f]) for f in rec.fields)
    assert set(rec.fields) == set(c.scene_info.fields)  # every colour field is kept
    s = c.status()
    assert s["state"] == "finished" and s["replay"]["index"] == k and s["t"] == pytest.approx(0.05)
    assert c.replay_step(1).result(10)["index"] == k + 1
    assert c.replay_step(-2).result(10)["index"] == k - 1
    assert c.replay(-1).result(10)["index"] == n - 1
    with pytest.raises(EditRefused, match="'frame'"):
        c.replay(n).result(10)
    # played to its end (fast), then looped: the index comes back round to the start
    c.set_speed(1.0).result(10)  # 0.05 s simulated: 50 ms of wall-clock time
    c.replay(0).result(10)
    c.play_replay().result(10)
    c.wait_for(lambda s: not s["replay"]["playing"] and s["replay"]["index"] == n - 1, 60)
    c.set_loop(True).result(10)  # a finished run with loop on replays in a loop
    c.set_speed(0.05).result(10)  # one pass a second
    seen = []
    c.wait_for(lambda s: seen.append(s["replay"]["index"]) or
               any(b < a for a, b in zip(seen, seen[1:], strict=False) if a > n // 2), 60)
    c.play_replay(False).result(10)
    c.set_loop(False).result(10)
    c.set_speed(None).result(10)
    # continue to a later end time: no reset, the output schedule goes on
    with pytest.raises(EditRefused, match="'t_end'"):
        c.continue_to(0.01).result(10)
    step = c.status()["step"]
    assert c.continue_to(0.08).result(10)["state"] == "paused"
    c.live().result(10)
    c.run().result(10)
    s = c.wait_for(lambda s: s["state"] == "finished", 120)
    assert s["t"] == pytest.approx(0.08) and s["step"] > step and s["t_end"] == 0.08
    assert s["frames_recorded"] == s["frames_planned"] > 6
    times = [f["time"] for f in c._recorded]
    assert np.allclose(np.diff(times), 0.01) and times[-1] == pytest.approx(0.08)
    assert s["edits"][-1]["name"] == "t_end" and s["edits"][-1]["old"] == 0.05
    assert c.status()["timeline_time"] == pytest.approx(0.08)


def test_playback_speed_paces_the_run(twist_long):
    """At a speed factor the simulated time never runs ahead of factor x wall-clock time
    (an upper bound only: a slow machine is simply behind)."""
    c = twist_long
    c.step(1).result(30)  # compiled
    c.set_speed(0.01).result(10)
    t0 = c.status()["t"]
    w0 = time.perf_counter()
    c.run().result(10)
    for _ in range(10):
        time.sleep(0.05)
        s = c.status()
        assert s["t"] - t0 <= 0.01 * (time.perf_counter() - w0) + 2 * s["dt"] + 1e-12
    c.pause().result(10)


def test_probe_units_unwrapped_angles_and_the_energy_balance(twist, tmp_path):
    """Probe units reach the history's consumers and the result set; an angle is unwrapped
    (no jump of a whole turn); the numerical dissipation starts at 0 and never goes
    negative beyond round-off (the upwind scheme only dissipates)."""
    from solver.presets import probe_unit

    c = twist
    assert c.probe_units == {"top_rotation": "rad"}
    c.run().result(10)
    c.wait_for(lambda s: s["state"] == "finished", 120)
    h = c.history.since(0)
    D = np.array(h["numerical_dissipation"])
    E0 = h["kinetic_energy"][0] + h["strain_energy"][0]
    assert D[0] == 0.0 and D.min() > -1e-9 * E0 and D[-1] > 0
    assert np.isnan(h["c_R"]).all()  # no fracture here
    import xarray as xr

    with xr.open_dataset(c.export(vtk=False)["netcdf"]) as ds:
        assert ds["probe_top_rotation"].attrs["units"] == "rad"
    # unwrapping: +3 rad then the wrapped -3 rad is 2 pi - 3, not a turn back
    c._last_angle.clear()
    assert c._unwrapped("top_rotation", 3.0) == 3.0
    assert c._unwrapped("top_rotation", -3.0) == pytest.approx(2 * np.pi - 3.0)
    assert c._unwrapped("top_rotation", 3.1) == pytest.approx(3.1)

    def probe(doc):
        def f(sim):
            return 0.0
        f.__doc__ = doc
        return probe_unit(f)

    assert probe("Mean x displacement (m) of the top layer.") == "m"
    assert probe("x (m, from mid-span) of the first cracked particle") == "m"
    assert probe("Force of the die on the half billet (N per m).") == "N m-1"
    assert probe("Angle (deg) of the crack") == "degree"
    assert probe("Largest equivalent plastic strain.") == "1"
    assert probe("1 once a cracked particle lies within two spacings (of the edge)") == "1"


def test_crack_length_and_tip_speed_in_the_history(tmp_path):
    from solver.fracture.crack import plane_strain_modulus

    with RunController("kalthoff_winkler", {"resolution": 30, "t_end": 4e-5, "frames": 3},
                       export_dir=tmp_path).ready(120) as c:
        # a live E edit reaches the crack criterion too: E' = E / (1 - nu^2) doubles
        Ep = c._sim.cracks.E_prime
        c.set_param("material.youngs_modulus", "380e9")["future"].result(30)
        assert c._sim.cracks.E_prime == pytest.approx(2 * Ep, rel=1e-12)
        assert c._sim.cracks.E_prime == plane_strain_modulus(c._sim.material)
        c.run().result(10)
        c.wait_for(lambda s: s["state"] == "finished", 300)
        h = c.history.since(0)
        assert h["crack_length"][-1] > 0 and max(h["tip_speed"]) > 0
        from solver.fracture.analytic import rayleigh_speed

        assert h["c_R"][-1] == pytest.approx(rayleigh_speed(c._sim.cp, c._sim.cs))
        assert 0.5 * c._sim.cs < h["c_R"][-1] < c._sim.cs


def _cli_message(capsys, preset, item):
    capsys.readouterr()
    assert run_cli(["check", preset, "--set", item]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("error: ")
    return err


@pytest.mark.parametrize("name,value", [
    ("material.poisson_ratio", "0.7"),    # out of range
    ("material.youngs_modulus", "abc"),   # not a number
    ("material.youngs_modulus", "-5"),    # out of range (open bound)
    ("resolution", "3.5"),                # not an integer
    ("cfl", "nan"),                       # not finite
    ("material.model", "rubber"),         # not one of the choices
    ("stabilisation.limiter", "maybe"),   # not a boolean
    ("materal.density", "1000"),          # unknown parameter (with a suggestion)
    ("traction", "1e9"),                  # a live parameter out of range
])
def test_invalid_edit_refused_with_the_cli_message(bend, capsys, name, value):
    before = dict(bend.P)
    with pytest.raises(EditRefused) as e:
        bend.set_param(name, value)
    assert e.value.cli_line == _cli_message(capsys, "bending_column", f"{name}={value}")
    assert bend.P == before and bend.pending == {}  # nothing changed


def test_invalid_preset_refused_with_the_cli_message(bend, capsys):
    capsys.readouterr()
    assert run_cli(["check", "twisting_colum"]) == 2
    cli = capsys.readouterr().err.strip().splitlines()[-1]
    with pytest.raises(EditRefused) as e:
        bend.load_preset("twisting_colum")
    assert e.value.cli_line == cli
    assert bend.status()["preset"] == "bending_column"


def test_export_netcdf_and_paraview(bend, tmp_path):
    import xarray as xr

    from solver.export.netcdf import check_schema

    bend.step(12).result(60)
    out = bend.export()
    assert out["frames"] >= 2
    with xr.open_dataset(out["netcdf"]) as ds:
        assert ds.attrs["status"] == "partial"  # paused before t_end: not 'complete'
        assert check_schema(ds, required_fields=("x", "v", "sigma", "von_mises")) == []
        assert ds.sizes["time"] == out["frames"] and ds.sizes["particle"] == 384
        assert "probe_tip_displacement_x" in ds
        assert float(ds.time[-1]) == pytest.approx(bend.status()["t"])  # the current state too
        assert "paused" in ds.attrs["workbench_run"]
    import os
    import zipfile

    assert os.path.isfile(out["pvd"]) and out["pvd"].startswith(out["vtk_dir"])
    vtps = [f for f in os.listdir(out["vtk_dir"]) if f.endswith(".vtp")]
    assert len(vtps) == out["frames"]
    with zipfile.ZipFile(out["vtk_zip"]) as z:
        assert len(z.namelist()) == out["frames"] + 1
    # a second export does not overwrite the first
    out2 = bend.export(vtk=False)
    assert out2["netcdf"] != out["netcdf"]


def test_numerical_failure_is_reported(tmp_path):
    # a huge twist rate at CFL 1 on a coarse column: J < 0 within a few steps
    c = RunController("twisting_column", {"resolution": LO, "twist_rate": 500.0, "t_end": 0.3,
                                          "cfl": 1.0},
                      export_dir=tmp_path).ready(120)
    try:
        c.run().result(10)
        s = c.wait_for(lambda s: s["state"] in ("failed", "finished"), 120)
        assert s["state"] == "failed"
        assert s["message"].startswith("numerical failure:")
        with pytest.raises(EditRefused):
            c.run().result(10)
        out = c.export(vtk=False)
        import xarray as xr

        with xr.open_dataset(out["netcdf"]) as ds:
            assert ds.attrs["status"].startswith("failed: ")
        c.reset().result(60)
        assert c.status()["state"] == "idle"
    finally:
        c.close()


PRESET_FILE = '''"""A test preset: a cube under a top traction whose amplitude and face are 'live'."""
from solver.params import Param
from solver.presets import material_from, material_parameters, scene_options, standard_parameters
from solver.reference import box_particles
from solver.scene import Scene, Traction, Velocity

PARAMETERS = standard_parameters(resolution=4, resolution_help="particles across 1 m",
                                 resolution_lo=4, t_end=0.01) + material_parameters(
    model="neo_hookean", density=1000.0, youngs_modulus=1e6, poisson_ratio=0.3) + [
    Param("load", 1e3, "float", "Pa", "top traction", lo=-1e6, hi=1e6, live=True),
    Param("face", 1.0, "float", "m", "height of the loaded face", lo=0.5, hi=1.0, live=True),
]


def build(P):
    dx = 1.0 / P["resolution"]
    X, vol = box_particles([0, 0, 0], [1, 1, 1], dx, 3)
    return Scene(X, vol, dx, 3, material_from(P), [
        Velocity(region=lambda X: X[:, 2] < dx, name="base"),
        Traction(point=(0, 0, P["face"]), normal=(0, 0, 1), value=(P["load"], 0, 0), name="top"),
    ], **scene_options(P))
'''


def test_live_edit_that_needs_a_rebuild_is_refused(tmp_path):
    path = tmp_path / "cube_load.py"
    path.write_text(PRESET_FILE)
    c = RunController(str(path), export_dir=tmp_path).ready(120)
    try:
        assert c.status()["preset"] == "cube_load"
        c.step(2).result(30)
        assert c.set_param("load", "2000")["future"].result(10)["changed"] == ["top"]
        r = c.set_param("face", "0.75")  # valid value, but it moves the loaded face
        with pytest.raises(EditRefused) as e:
            r["future"].result(10)
        assert e.value.message == (
            "parameter 'face': value 0.75 cannot be applied while the run goes on (it changes "
            "the point of boundary condition 'top'); allowed: the same value with Reset (a rebuild)")
        assert c.P["face"] == 1.0 and c.P["load"] == 2000.0
        c.rebuild({"face": 0.75}).result(60)  # with a rebuild it is fine
        assert c.P["face"] == 0.75 and c.status()["step"] == 0
    finally:
        c.close()


@pytest.mark.parametrize("name", sorted(__import__("solver.presets", fromlist=["x"]).available()))
def test_every_preset_runs_in_the_controller(name, tmp_path):
    """Each preset builds at its coarsest resolution, steps, takes its live edits, exports."""
    from solver import presets

    pr = presets.load(name)
    c = RunController(name, {"resolution": pr.params["resolution"].lo},
                      export_dir=tmp_path).ready(300)
    try:
        c.step(2).result(120)
        for p in pr.params:
            if p.live and p.kind == "float":
                v = p.default * 0.5 if p.default else (p.hi if p.hi is not None else 1.0)
                assert c.set_param(p.name, v)["future"].result(60)["step"] == 2
                assert c.P[p.name] == v
        assert set(c.scene_info.fields) >= {"von_mises", "pressure", "speed", "displacement", "J"}
        out = c.export(vtk=False)
        assert out["frames"] >= 2
    finally:
        c.close()


@pytest.mark.parametrize("name,model", [("bending_column", "neo_hookean"),
                                        ("bending_column", "linear_elastic"),
                                        ("coining", None)])
def test_live_stress_fields_match_the_observers(name, model, tmp_path):
    from app.fields import stress_fields
    from solver import observers as O
    from solver import presets

    pr = presets.load(name)
    ov = {"resolution": pr.params["resolution"].lo}
    if model:
        ov["material.model"] = model
    c = RunController(name, ov, export_dir=tmp_path, live_fields=("von_mises", "pressure")).ready(120)
    try:
        c.step(5).result(60)
        sim = c._sim
        vm, p = stress_fields(sim)
        np.testing.assert_allclose(vm, O.von_mises(sim), rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(p, O.pressure(sim), rtol=1e-12, atol=1e-9)
        fr = c.frames.latest()
        assert fr.step == 5
        np.testing.assert_allclose(fr.fields["von_mises"], vm.astype(np.float32))
    finally:
        c.close()


def test_fracture_threshold_edited_while_running_and_cracks_streamed(tmp_path):
    """crack_branching: the strength is live; cracked particles reach the live frames."""
    c = RunController("crack_branching", {"resolution": 40, "t_end": 40e-6, "frames": 5,
                                          "traction": 3e6},
                      export_dir=tmp_path / "exports").ready(120)
    try:
        c.step(2).result(60)
        sim = c._sim
        thr0 = sim.crack_threshold
        r = c.set_param("fracture.sigma_max", "2e7")
        assert r["live"] is True
        applied = r["future"].result(10)
        assert applied["changed"] == ["fracture"] and applied["step"] == 2
        assert sim.fracture.sigma_max == 2e7 and sim.crack_threshold > thr0
        with pytest.raises(EditRefused, match="fracture.sigma_max"):
            c.set_param("fracture.sigma_max", "-1")
        c.set_param("fracture.sigma_max", "7.3485e6")["future"].result(10)
        c.set_live_fields(["crack", "von_mises"])
        c.run().result(10)
        c.wait_for(lambda s: s["state"] == "finished", 300)
        assert sim.crack.sum() > 0
        lf = c._live_frame()
        assert lf.crack is not None and lf.crack.sum() == sim.crack.sum()
        assert "crack" in lf.fields
        out = c.export(vtk=False)
        import xarray as xr

        with xr.open_dataset(out["netcdf"]) as ds:
            assert int(ds["crack"].isel(time=-1).sum()) == int(sim.crack.sum())
            assert "crack_tip_distance" in ds and "fracture_dissipation" in ds
    finally:
        c.close()


def test_viewer_draws_cracked_particles(tmp_path):
    """The 3-D view (viser, no browser needed) overlays the cracked particles and can colour
    by the crack flag."""
    import socket

    from app.viewer import Viewer

    c = RunController("crack_branching", {"resolution": 40, "t_end": 40e-6, "frames": 3,
                                          "traction": 3e6},
                      export_dir=tmp_path / "exports").ready(120)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    v = Viewer(c, port=port)
    try:
        assert "crack" in v.fields()
        c.set_live_fields(["crack", "von_mises"])
        c.run().result(10)
        c.wait_for(lambda s: s["state"] == "finished", 300)
        fr = c._live_frame()
        n = int(fr.crack.sum())
        assert n > 0
        v._draw(fr)
        assert v._cracks is not None and len(v._cracks.points) == n
        v.set(field="crack")
        v._draw(c._live_frame())
        assert v.colorbar()["field"] == "crack"
    finally:
        v.close()
        c.close()


def test_energy_badge_is_the_run_certificate(tmp_path, capsys):
    """The badge judges `solidsph run`'s energy certificate on the same frames: without
    the upwind stabilisation the column's balance rises past the one-step allowance, the
    badge turns red at the time the CLI's status names, and the workbench export records
    the CLI's ``status``, ``energy_check`` and ``energy_margin``; the stabilised run stays
    green with the CLI's margin."""
    import xarray as xr

    for kind, passes in (("none", False), (None, True)):
        over = {"resolution": 4, "t_end": 0.03, **({"stabilisation.kind": kind} if kind else {})}
        out = tmp_path / f"cli-{kind}.nc"
        sets = [x for k, v in over.items() for x in ("--set", f"{k}={v}")]
        assert run_cli(["run", "twisting_column", *sets, "--quiet", "--out", str(out)]) == 0
        capsys.readouterr()
        with xr.open_dataset(out) as ds:
            cli = dict(ds.attrs)
        assert (cli["energy_check"] == "passed") == passes, cli["status"]
        c = RunController("twisting_column", over, export_dir=tmp_path / f"wb-{kind}").ready(120)
        try:
            assert c.status()["ballistic"]["ok"]  # frame 0 only
            c.run().result(10)
            s = c.wait_for(lambda s: s["state"] in ("finished", "failed"), 120)
            assert s["state"] == "finished", s["message"]
            bal = s["ballistic"]
            assert bal["ok"] == passes, bal["text"]
            assert bal["margin"] == pytest.approx(cli["energy_margin"], rel=1e-9, abs=1e-15)
            if not passes:
                assert cli["status"] == "complete: " + bal["text"]  # the same time and rise
            r = c.export(netcdf=True, vtk=False)
            with xr.open_dataset(r["netcdf"]) as ds:
                assert ds.attrs["status"] == cli["status"]
                assert ds.attrs["energy_check"] == cli["energy_check"]
                assert ds.attrs["energy_margin"] == pytest.approx(cli["energy_margin"], rel=1e-9)
        finally:
            c.close()


def test_viewer_walls_and_mirror_images(tmp_path):
    """The quarter Taylor bar: its rigid wall is drawn (a plate in the plane z = 0, behind
    it), the mirror toggle adds the three images across its two symmetry planes (the
    whole bar: x and y both reach -R0 .. R0), and turning it off removes them. The coining
    dies move: the upper die's plate follows the die between two frames."""
    import socket

    from app.controller import scene_walls
    from app.viewer import Viewer

    def free_port():
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]

    def viewer(c):  # drawn by the test alone: its own drawing thread stopped
        v = Viewer(c, port=free_port())
        v._stop.set()
        v._thread.join(10)
        return v

    c = RunController("taylor_bar", {"resolution": 2}, export_dir=tmp_path / "e").ready(120)
    v = viewer(c)
    try:
        fr = c._live_frame()
        v._draw(fr)
        assert len(v._walls) == 1 and len(fr.walls) == 1
        h, n, thick = v._walls[0]
        assert tuple(n) == (0.0, 0.0, 1.0)
        assert h.position[2] == pytest.approx(-0.5 * thick) and h.opacity < 1
        assert v._mirrors == []
        v.set(mirror=True)
        v._draw(fr)
        assert len(v._mirrors) == 3
        allx = np.concatenate([fr.x] + [m.points for m in v._mirrors])
        R0 = c.P["radius"]
        for a in (0, 1):  # the quarter covers 0..R0, the images -R0..0
            assert allx[:, a].min() == pytest.approx(-fr.x[:, a].max(), rel=1e-6)
            assert fr.x[:, a].min() > -1e-3 * R0 and allx[:, a].min() < -0.5 * R0
        with pytest.raises(ValueError, match="mirror must be True or False"):
            v.set(mirror="yes")
        v.set(mirror=False)
        v._draw(fr)
        assert v._mirrors == []
    finally:
        v.close()
        c.close()

    c = RunController("coining", {"resolution": 8, "t_end": 2e-3},
                      export_dir=tmp_path / "c").ready(120)
    v = viewer(c)
    try:
        v._draw(c._live_frame())
        names = [bc.name for bc in c._sim.scene.boundaries if type(bc).__name__ == "RigidWall"]
        assert len(v._walls) == len(names) == 3
        y0 = [h.position[1] for h, _, _ in v._walls]
        c.run().result(10)
        c.wait_for(lambda s: s["state"] == "finished", 120)
        fr = c._live_frame()
        v._draw(fr)
        y1 = [h.position[1] for h, _, _ in v._walls]
        assert y1[0] == pytest.approx(y0[0])  # the base stays
        assert y1[1] < y0[1] - 1e-6 and y1[2] < y0[2] - 1e-6  # the dies came down
        # the frame carries the walls where the solver has them at its time
        assert np.allclose(np.array(fr.walls), [p for _, p, _ in scene_walls(c._sim)])
    finally:
        v.close()
        c.close()
