"""`solver.benchmarks.pair_kernels`: the pair passes timed on captured arguments."""

from solver.benchmarks import pair_kernels


def test_kernels_times_both_passes_and_is_deterministic(capsys):
    a = pair_kernels.kernels("block:216", 2, 1)
    b = pair_kernels.kernels("block:216", 2, 1)
    assert set(a) == {"gradient_pass", "momentum_pass"}
    assert all(t[0] > 0 for t in a.values()) and all(t[0] > 0 for t in b.values())
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "checksum" in ln]
    assert len(lines) == 2 and lines[0] == lines[1]  # same case, same outputs, same checksum


def test_bad_arguments_exit_2(capsys):
    assert pair_kernels.main(["bogus"]) == 2
    assert pair_kernels.main(["kernels", "plate"]) == 2
    assert "usage" in capsys.readouterr().err


def test_paired_agrees_bit_for_bit(capsys):
    assert pair_kernels.paired("block:216", 1, 1)
    assert "bit for bit True" in capsys.readouterr().out


def test_steps_with_the_paired_upwind_reach_the_same_state():
    import solver.discretisation as D

    before = D.momentum_pass
    _, _, plain = pair_kernels.steps(2, "block:216", paired_upwind=False)
    _, _, paired = pair_kernels.steps(2, "block:216", paired_upwind=True)
    assert plain == paired and D.momentum_pass is before  # the same state; nothing patched
