"""`python -m solver.warm` (run by `make` after installing): every preset's kernels into the cache."""

from solver import warm


def test_warm_runs_a_preset_through_the_run_path(tmp_path):
    status, wall = warm.warm_preset("patch_test", tmp_path)
    assert status == 0
    assert (tmp_path / "patch_test.nc").is_file()  # the result-set writer was reached
    assert wall > 0.0


def test_warm_names_an_unknown_preset(capsys):
    assert warm.main(["patch_test", "no_such_preset"]) == 2
    err = capsys.readouterr().err
    assert "no_such_preset" in err and "allowed" in err and "patch_test" in err
