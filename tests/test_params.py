"""Tests for solver.params: declarations, validation and parameter sources."""

import json
import math

import pytest

from solver.params import (
    Param,
    ParameterError,
    Params,
    ParamSet,
    UnknownParameterError,
)
from solver.sources import load_toml, merge_overrides, parse_set_args


def nu():
    return Param("material.poisson_ratio", 0.3, "float", "", "Poisson's ratio",
                 lo=-1.0, hi=0.5, lo_open=True, hi_open=True)


@pytest.fixture
def ps():
    return ParamSet([
        Param("resolution", 20, "int", "", "particles across the cube", lo=2, hi=400),
        Param("t_end", 1e-3, "float", "s", "end time", lo=0.0, lo_open=True),
        Param("cfl", 0.3, "float", "", "CFL number", lo=0.0, hi=1.0, lo_open=True),
        Param("gravity", False, "bool", "", "apply gravity", live=True),
        Param("material.model", "neo_hookean", "choice", "", "constitutive model",
              choices=("linear_elastic", "neo_hookean", "hencky_von_mises")),
        Param("material.density", 1000.0, "float", "kg m-3", "density", lo=0.0, lo_open=True),
        nu(),
        Param("label", "run", "str", "", "a free label"),
    ])


# --------------------------------------------------------------------------- Param
def test_float_conversion_from_string_and_number():
    p = nu()
    assert p.validate("0.25") == 0.25
    assert p.validate(0) == 0.0 and isinstance(p.validate(0), float)
    assert p.validate(" -0.5 ") == -0.5


def test_open_bounds_exclude_the_bound():
    p = nu()
    for bad in (0.5, -1.0, "0.5", 0.7):
        with pytest.raises(ParameterError) as ei:
            p.validate(bad)
        assert "out of range" in str(ei.value)
    assert p.validate(0.4999) == 0.4999
    assert p.validate(-0.999) == -0.999


def test_out_of_range_message_names_parameter_value_and_range():
    with pytest.raises(ParameterError) as ei:
        nu().validate(0.7)
    assert str(ei.value) == ("parameter 'material.poisson_ratio': value 0.7 is out of "
                             "range; allowed: -1 < value < 0.5")
    assert ei.value.name == "material.poisson_ratio"
    assert ei.value.value == 0.7


def test_closed_bounds_include_the_bound():
    p = Param("cfl", 0.3, "float", lo=0.0, hi=1.0)
    assert p.validate(0.0) == 0.0
    assert p.validate(1.0) == 1.0
    with pytest.raises(ParameterError, match=r"allowed: 0 <= value <= 1$"):
        p.validate(1.01)
    with pytest.raises(ParameterError, match="out of range"):
        p.validate(-1e-12)


def test_one_sided_bounds_messages():
    p = Param("material.density", 1000.0, "float", "kg m-3", lo=0.0, lo_open=True)
    with pytest.raises(ParameterError, match=r"allowed: value > 0$"):
        p.validate(0)
    q = Param("damping", 0.0, "float", hi=10.0)
    with pytest.raises(ParameterError, match=r"allowed: value <= 10$"):
        q.validate(11)
    assert q.validate(-5) == -5.0


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -math.inf, "nan", "inf",
                                 "-Infinity"])
def test_non_finite_floats_rejected(bad):
    with pytest.raises(ParameterError, match="not finite") as ei:
        Param("t_end", 1.0, "float", "s").validate(bad)
    assert "t_end" in str(ei.value)


def test_non_finite_rejected_for_int_too():
    with pytest.raises(ParameterError, match="not finite"):
        Param("frames", 10, "int").validate(float("inf"))


@pytest.mark.parametrize("kind,default", [("float", 1.0), ("int", 1)])
def test_bool_rejected_for_numbers(kind, default):
    p = Param("x", default, kind)
    for b in (True, False):
        with pytest.raises(ParameterError, match="is a boolean") as ei:
            p.validate(b)
        assert "parameter 'x'" in str(ei.value)


def test_numpy_bool_rejected_for_float():
    import numpy as np
    with pytest.raises(ParameterError, match="boolean"):
        Param("x", 1.0).validate(np.bool_(True))
    assert Param("x", 1.0).validate(np.float32(2.5)) == 2.5
    assert Param("n", 1, "int").validate(np.int64(7)) == 7


def test_garbage_string_for_float():
    with pytest.raises(ParameterError, match=r"value 'abc' is not a number"):
        nu().validate("abc")
    with pytest.raises(ParameterError, match="not a number"):
        nu().validate([0.3])


def test_int_parsing():
    p = Param("resolution", 20, "int", lo=2)
    assert p.validate("40") == 40
    assert p.validate(" 7 ") == 7
    assert p.validate(40.0) == 40 and isinstance(p.validate(40.0), int)
    assert p.validate("1e3") == 1000
    for bad in ("3.5", 3.5, "three", ""):
        with pytest.raises(ParameterError, match="is not an integer") as ei:
            p.validate(bad)
        assert "allowed: integer, value >= 2" in str(ei.value)
    with pytest.raises(ParameterError, match=r"value 1 is out of range; allowed: integer"):
        p.validate("1")


def test_bool_parsing():
    p = Param("gravity", False, "bool")
    for s in ("true", "True", "yes", "on", "1", 1, True):
        assert p.validate(s) is True
    for s in ("false", "FALSE", "no", "off", "0", 0, False):
        assert p.validate(s) is False
    for bad in ("maybe", 2, 0.5):
        with pytest.raises(ParameterError, match="allowed: true or false"):
            p.validate(bad)


def test_choice():
    p = Param("material.model", "neo_hookean", "choice",
              choices=("linear_elastic", "neo_hookean"))
    assert p.validate("linear_elastic") == "linear_elastic"
    with pytest.raises(ParameterError) as ei:
        p.validate("neohookean")
    msg = str(ei.value)
    assert "material.model" in msg and "'neohookean'" in msg
    assert "allowed: one of: linear_elastic, neo_hookean" in msg


def test_choice_of_numbers_from_string():
    p = Param("order", 2, "choice", choices=(1, 2, 4))
    assert p.validate("4") == 4
    assert p.validate(1) == 1
    with pytest.raises(ParameterError, match="one of: 1, 2, 4"):
        p.validate(3)


def test_str_kind():
    p = Param("label", "a", "str")
    assert p.validate("hello") == "hello"
    with pytest.raises(ParameterError, match="not a string"):
        p.validate(3)


def test_bad_declarations():
    with pytest.raises(ValueError):
        Param("x", 1.0, "complex")
    with pytest.raises(ValueError):
        Param("x", "a", "choice")
    with pytest.raises(ValueError):
        Param("x", 1.0, lo=2.0, hi=1.0)
    with pytest.raises(ParameterError):  # default out of its own range
        Param("x", 5.0, lo=0.0, hi=1.0)


def test_default_is_converted():
    assert Param("t_end", 1, "float").default == 1.0
    assert isinstance(Param("t_end", 1, "float").default, float)


def test_describe_line():
    line = Param("material.density", 1000.0, "float", "kg m-3", "mass density",
                 lo=0.0, lo_open=True).describe()
    assert line.startswith("material.density = 1000.0 kg m-3")
    assert "[value > 0]" in line and line.endswith("mass density")
    assert "2.1e+11 Pa" in Param("E", 2.1e11, "float", "Pa").describe()
    assert "= 5" in Param("n", 1, "int").describe(5)
    assert "(live)" in Param("g", True, "bool", live=True).describe()


def test_flags_stored():
    p = Param("resolution", 20, "int", live=False, rebuild=True)
    assert p.rebuild and not p.live
    assert Param("damping", 0.1, live=True, rebuild=False).live
    assert json.dumps(p.as_dict())


# --------------------------------------------------------------------------- ParamSet
def test_resolve_defaults_and_overrides(ps):
    P = ps.resolve({"resolution": "40", "material.poisson_ratio": 0.25})
    assert isinstance(P, Params) and isinstance(P, dict)
    assert P["resolution"] == 40
    assert P["material.poisson_ratio"] == 0.25
    assert P["t_end"] == 1e-3
    assert set(P) == set(ps.names())
    assert ps.defaults()["resolution"] == 20


def test_resolve_invalid_value(ps):
    with pytest.raises(ParameterError, match="material.poisson_ratio.*0.7"):
        ps.resolve({"material.poisson_ratio": "0.7"})


def test_unknown_name_with_close_match(ps):
    with pytest.raises(ParameterError) as ei:
        ps.resolve({"materal.density": 1})
    assert str(ei.value) == ("unknown parameter 'materal.density'; "
                             "did you mean: material.density?")
    assert isinstance(ei.value, UnknownParameterError)
    assert isinstance(ei.value, KeyError)
    assert ei.value.name == "materal.density"
    assert ei.value.suggestions == ["material.density"]


def test_unknown_name_by_last_component(ps):
    with pytest.raises(ParameterError, match="did you mean: material.poisson_ratio"):
        ps.resolve({"poisson_ratio": 0.3})


def test_unknown_name_lists_all_when_nothing_close(ps):
    with pytest.raises(ParameterError) as ei:
        ps.resolve({"zzzz": 1})
    msg = str(ei.value)
    assert msg.startswith("unknown parameter 'zzzz'; known parameters: ")
    for n in ps.names():
        assert n in msg


def test_paramset_mapping_protocol(ps):
    assert "cfl" in ps and "nope" not in ps
    assert ps["cfl"].default == 0.3
    assert [p.name for p in ps] == ps.names()
    assert len(ps) == 8
    with pytest.raises(KeyError):
        ps["cfll"]
    with pytest.raises(ValueError):
        ParamSet([Param("a", 1.0), Param("a", 2.0)])
    assert len(ps.describe()) == 8
    assert "resolution = 40" in ps.describe({"resolution": 40})[0]


def test_params_attribute_access_and_json(ps):
    P = ps.resolve({})
    assert P.material.density == 1000.0
    assert P.resolution == 20
    assert P.sub("material") == {"model": "neo_hookean", "density": 1000.0,
                                 "poisson_ratio": 0.3}
    with pytest.raises(AttributeError):
        _ = P.nothing
    text = P.to_json()
    assert json.loads(text) == dict(P)
    assert list(json.loads(text)) == sorted(P)
    assert Params.from_json(text) == P


# --------------------------------------------------------------------------- --set
def test_parse_set_args():
    d = parse_set_args(["material.poisson_ratio=0.3", " resolution = 40 ", "label=a=b",
                        "resolution=50"])
    assert d == {"material.poisson_ratio": "0.3", "resolution": "50", "label": "a=b"}
    assert parse_set_args(None) == {}


@pytest.mark.parametrize("item", ["resolution", "resolution40", ""])
def test_parse_set_missing_equals(item):
    with pytest.raises(ParameterError, match="missing '='") as ei:
        parse_set_args([item])
    assert repr(item) in str(ei.value)


def test_parse_set_empty_name():
    with pytest.raises(ParameterError, match="empty parameter name") as ei:
        parse_set_args(["=3"])
    assert "'=3'" in str(ei.value)


# --------------------------------------------------------------------------- TOML
def test_toml_nesting_flattens(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('resolution = 30\ncfl = 0.2\n\n[material]\nmodel = "linear_elastic"\n'
                 'poisson_ratio = 0.25\n\n[bar.material]\ndensity = 7800.0\n'
                 'youngs_modulus = 2.1e11\n')
    d = load_toml(f)
    assert d == {"resolution": 30, "cfl": 0.2, "material.model": "linear_elastic",
                 "material.poisson_ratio": 0.25, "bar.material.density": 7800.0,
                 "bar.material.youngs_modulus": 2.1e11}


def test_toml_dotted_keys(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('material.density = 1200.0\n"material.poisson_ratio" = 0.2\n')
    assert load_toml(str(f)) == {"material.density": 1200.0, "material.poisson_ratio": 0.2}


def test_toml_duplicate_via_quoted_key(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('"material.density" = 1.0\n[material]\ndensity = 2.0\n')
    with pytest.raises(ParameterError, match="given twice"):
        load_toml(f)


def test_toml_malformed_has_file_line_and_column(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('resolution = 30\n[material]\npoisson_ratio = = 0.3\n')
    with pytest.raises(ParameterError) as ei:
        load_toml(f)
    msg = str(ei.value)
    assert str(f) in msg
    assert "line 3" in msg and "column" in msg


def test_toml_malformed_at_end_of_document(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('resolution = 30\nname = "unterminated')
    with pytest.raises(ParameterError) as ei:
        load_toml(f)
    msg = str(ei.value)
    assert str(f) in msg and "line 2" in msg and "column" in msg


def test_toml_not_utf8(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_bytes(b'resolution = 30\nlabel = "\xff"\n')
    with pytest.raises(ParameterError, match=r"line 2, column 10"):
        load_toml(f)


def test_toml_missing_file(tmp_path):
    f = tmp_path / "nope.toml"
    with pytest.raises(ParameterError) as ei:
        load_toml(f)
    assert str(f) in str(ei.value) and "not found" in str(ei.value)


def test_toml_values_validated_like_set(ps, tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("t_end = nan\n")
    with pytest.raises(ParameterError, match="'t_end'.*not finite"):
        ps.resolve(load_toml(f))
    f.write_text("resolution = true\n")
    with pytest.raises(ParameterError, match="boolean"):
        ps.resolve(load_toml(f))


def test_set_wins_over_toml(ps, tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("resolution = 30\ncfl = 0.2\n[material]\npoisson_ratio = 0.25\n")
    merged = merge_overrides(load_toml(f), parse_set_args(["resolution=50"]))
    P = ps.resolve(merged)
    assert P["resolution"] == 50
    assert P["cfl"] == 0.2
    assert P["material.poisson_ratio"] == 0.25
    assert merge_overrides(None, None) == {}
