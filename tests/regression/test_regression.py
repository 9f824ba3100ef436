"""Every preset reproduces its stored regression numbers (tests/regression/reference.json).

A guard for refactoring (issue 12): energies, momenta, probes and state checksums after a
few steps at the smallest resolution must agree to 1e-12 relative. A deliberate change of
results regenerates the file (``python -m tests.regression.presets_reference``) and says so.
"""

import json

import pytest

from tests.regression.presets_reference import REFERENCE, RTOL, cases, compute, differences

REF = json.loads(REFERENCE.read_text())


def test_every_preset_has_a_reference():
    assert sorted(REF) == sorted(cases())


@pytest.mark.parametrize("name", sorted(REF))
def test_preset_reproduces_its_reference(name):
    bad = differences(compute(name), REF[name], RTOL)
    assert not bad, f"{name}: " + "; ".join(bad[:8])


def test_the_comparison_can_fail():
    ref = REF["twisting_column"]
    got = json.loads(json.dumps(ref))
    got["kinetic_energy"] = ref["kinetic_energy"] * (1 + 1e-10) + 1e-300
    got["state"]["weighted"] *= 1 + 1e-9
    bad = differences(got, ref, RTOL)
    assert any(b.startswith("kinetic_energy") for b in bad)
    assert any(b.startswith("state.weighted") for b in bad)
