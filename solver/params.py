"""Typed preset parameters and their validation (the sources are in `solver.sources`).

Pure Python (no numpy, no numba): this module is imported by the command line, the
workbench and the presets, and must stay cheap to import.

A preset declares its parameters as a :class:`ParamSet` of :class:`Param`. Values arrive
from three sources, merged in this order (later wins):

1. the defaults declared in the preset,
2. a TOML file (``--params FILE.toml``, `solver.sources.load_toml`),
3. repeated ``--set NAME=VALUE`` (`solver.sources.parse_set_args`).

`solver.sources.merge_overrides` combines 2 and 3 and :meth:`ParamSet.resolve` validates the result
against the declarations, returning a :class:`Params` (a ``dict`` of every value used).

Every validation failure raises :class:`ParameterError`, whose message names the
parameter, the value given and what is allowed; the command line maps it to exit status 2.

Examples
--------
>>> ps = ParamSet([
...     Param("material.poisson_ratio", 0.3, "float", "", "Poisson's ratio",
...           lo=-1.0, hi=0.5, lo_open=True, hi_open=True),
...     Param("resolution", 20, "int", "", "particles across the cube", lo=2),
... ])
>>> P = ps.resolve({"resolution": "40"})
>>> P["resolution"], P.material.poisson_ratio
(40, 0.3)
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import numbers
import re
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

__all__ = [
    "KINDS",
    "Param",
    "ParamSet",
    "ParameterError",
    "Params",
    "UnknownParameterError",
]

#: The value kinds a :class:`Param` may declare.
KINDS = ("float", "int", "bool", "choice", "str")

_TRUE = frozenset({"true", "yes", "on", "1"})
_FALSE = frozenset({"false", "no", "off", "0"})


class ParameterError(ValueError):
    """An invalid parameter name, value or parameter source.

    The message always names the parameter (or the source, for a file that cannot be
    read), the value given and what is allowed.

    Parameters
    ----------
    message : str
        The complete, human-readable message.
    name : str or None
        The parameter name (``None`` when the error is about a file as a whole).
    value : object
        The value given (for file errors: the path).
    allowed : str or None
        What would have been accepted, as shown in the message.
    """

    def __init__(self, message: str, *, name: str | None = None, value: Any = None,
                 allowed: str | None = None):
        super().__init__(message)
        self.message = message
        self.name = name
        self.value = value
        self.allowed = allowed

    def __str__(self) -> str:  # KeyError (in subclasses) would quote the message otherwise
        return self.message


class UnknownParameterError(ParameterError, KeyError):
    """A parameter name that the preset does not declare.

    Also a :class:`KeyError`, so mapping-style code (``name in``, ``try/except KeyError``)
    keeps working.

    Attributes
    ----------
    suggestions : list of str
        Declared names close to the one given (may be empty).
    """

    def __init__(self, message: str, *, name: str, value: Any = None,
                 allowed: str | None = None, suggestions: list[str] | None = None):
        super().__init__(message, name=name, value=value, allowed=allowed)
        self.suggestions = list(suggestions or [])


def _fmt_num(x: float | int) -> str:
    """Format a number briefly but exactly (shortest round-tripping form)."""
    if isinstance(x, bool) or not isinstance(x, float):
        return str(x)
    s = repr(x)
    if len(s) <= 10 or not math.isfinite(x):
        return s
    for p in range(1, 18):
        t = f"{x:.{p}g}"
        if float(t) == x:
            return t if len(t) < len(s) else s
    return s


def _fmt_bound(x: float | int) -> str:
    """Format a bound: integral floats without the trailing '.0' (``-1 < value``)."""
    if isinstance(x, float) and x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return _fmt_num(x)


def _fmt_value(v: Any) -> str:
    """Format a value as given by the user, for an error message."""
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return _fmt_num(v)
    return repr(v)


def _is_bool(v: Any) -> bool:
    if isinstance(v, bool):
        return True
    t = type(v)
    return t.__module__ == "numpy" and t.__name__ in ("bool_", "bool")


@dataclasses.dataclass(frozen=True)
class Param:
    """Declaration of one preset parameter.

    Parameters
    ----------
    name : str
        Dotted name, e.g. ``"material.poisson_ratio"`` or ``"bar.material.density"``.
    default : object
        Default value; it is validated when the declaration is made.
    kind : {"float", "int", "bool", "choice", "str"}
        Value kind. ``choice`` takes one of `choices`.
    unit : str
        Unit (UDUNITS-style, e.g. ``"Pa"``, ``"kg m-3"``); ``""`` for dimensionless.
    help : str
        One-line description.
    lo, hi : float or None
        Bounds for ``float`` and ``int``; ``None`` means unbounded.
    lo_open, hi_open : bool
        Whether the bound itself is excluded (``lo < value`` instead of ``lo <= value``).
    choices : tuple
        Allowed values for ``choice``.
    live : bool
        The value may be changed while a simulation runs (workbench).
    rebuild : bool
        Changing the value needs the scene to be rebuilt (stored, not acted upon here).
    """

    name: str
    default: Any
    kind: str = "float"
    unit: str = ""
    help: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()
    live: bool = False
    rebuild: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or self.name != self.name.strip():
            raise ValueError(f"invalid parameter name {self.name!r}")
        if self.kind not in KINDS:
            raise ValueError(
                f"parameter {self.name!r}: kind {self.kind!r} is not one of {', '.join(KINDS)}")
        object.__setattr__(self, "choices", tuple(self.choices))
        if self.kind == "choice" and not self.choices:
            raise ValueError(f"parameter {self.name!r}: kind 'choice' needs choices")
        if (self.lo is not None or self.hi is not None) and self.kind not in ("float", "int"):
            raise ValueError(f"parameter {self.name!r}: bounds only apply to float and int")
        if self.lo is not None and self.hi is not None and self.lo > self.hi:
            raise ValueError(f"parameter {self.name!r}: lo {self.lo} > hi {self.hi}")
        # The default must itself be valid; store it converted (e.g. 1 -> 1.0 for a float).
        object.__setattr__(self, "default", self.validate(self.default))

    # ------------------------------------------------------------------ validation
    def allowed(self) -> str:
        """Describe the allowed values, as used in error messages and ``show``.

        Returns
        -------
        str
            E.g. ``"-1 < value < 0.5"``, ``"integer, value >= 2"``, ``"one of: a, b"``.
        """
        if self.kind == "bool":
            return "true or false"
        if self.kind == "str":
            return "any string"
        if self.kind == "choice":
            return "one of: " + ", ".join(str(c) for c in self.choices)
        lo = None if self.lo is None else _fmt_bound(self.lo)
        hi = None if self.hi is None else _fmt_bound(self.hi)
        lop = "<" if self.lo_open else "<="
        hip = "<" if self.hi_open else "<="
        if lo is not None and hi is not None:
            rng = f"{lo} {lop} value {hip} {hi}"
        elif lo is not None:
            rng = f"value {'>' if self.lo_open else '>='} {lo}"
        elif hi is not None:
            rng = f"value {hip} {hi}"
        else:
            rng = "any finite number" if self.kind == "float" else "any integer"
            return rng
        return rng if self.kind == "float" else f"integer, {rng}"

    def _error(self, value: Any, problem: str) -> ParameterError:
        allowed = self.allowed()
        return ParameterError(
            f"parameter '{self.name}': value {_fmt_value(value)} {problem}; allowed: {allowed}",
            name=self.name, value=value, allowed=allowed)

    def validate(self, value: Any) -> Any:
        """Convert and check a value for this parameter.

        Strings (from ``--set`` or a web form) are parsed into the parameter's kind;
        TOML values arrive typed and are checked the same way.

        Parameters
        ----------
        value : object
            The value given.

        Returns
        -------
        float, int, bool or str
            The converted value (plain Python types).

        Raises
        ------
        ParameterError
            If the value cannot be converted, is not finite, is out of range or is not
            one of the choices.
        """
        kind = self.kind
        if kind == "float":
            v = self._to_float(value)
        elif kind == "int":
            v = self._to_int(value)
        elif kind == "bool":
            return self._to_bool(value)
        elif kind == "choice":
            return self._to_choice(value)
        else:
            if not isinstance(value, str):
                raise self._error(value, "is not a string")
            return value
        self._check_range(value, v)
        return v

    def _to_float(self, value: Any) -> float:
        if _is_bool(value):
            raise self._error(value, "is a boolean, not a number")
        if isinstance(value, str):
            try:
                v = float(_ascii_number(value.strip()))
            except ValueError:
                raise self._error(value, "is not a number") from None
        elif isinstance(value, numbers.Real):
            v = float(value)
        else:
            raise self._error(value, "is not a number")
        if not math.isfinite(v):
            raise self._error(value, "is not finite")
        return v

    def _to_int(self, value: Any) -> int:
        if _is_bool(value):
            raise self._error(value, "is a boolean, not an integer")
        if isinstance(value, str):
            s = value.strip()
            if not _NUMBER_RE.fullmatch(s):
                raise self._error(value, "is not an integer")
            try:
                return int(s)
            except ValueError:
                pass
            try:
                f = float(s)
            except ValueError:
                raise self._error(value, "is not an integer") from None
        elif isinstance(value, numbers.Integral):
            return int(value)
        elif isinstance(value, numbers.Real):
            f = float(value)
        else:
            raise self._error(value, "is not an integer")
        if not math.isfinite(f):
            raise self._error(value, "is not finite")
        # Integral floats (1e3, 40.0) are accepted; 3.5 is not.
        if not f.is_integer():
            raise self._error(value, "is not an integer")
        return int(f)

    def _to_bool(self, value: Any) -> bool:
        if _is_bool(value):
            return bool(value)
        if isinstance(value, str) and value.strip().lower() in _TRUE | _FALSE:
            return value.strip().lower() in _TRUE
        if isinstance(value, numbers.Integral) and int(value) in (0, 1):
            return bool(value)
        raise self._error(value, "is not a boolean")

    def _to_choice(self, value: Any) -> Any:
        for c in self.choices:
            if value == c and type(value) is type(c):
                return c
        if isinstance(value, str):
            s = value.strip()
            for c in self.choices:
                if s == str(c):
                    return c
        raise self._error(value, "is not one of the choices")

    def _check_range(self, given: Any, v: float | int) -> None:
        lo, hi = self.lo, self.hi
        bad = False
        if lo is not None and (v <= lo if self.lo_open else v < lo):
            bad = True
        if hi is not None and (v >= hi if self.hi_open else v > hi):
            bad = True
        if bad:
            raise self._error(v, "is out of range")

    # ------------------------------------------------------------------ presentation
    def describe(self, value: Any = dataclasses.MISSING) -> str:
        """One line for ``solidsph show``: name, value, unit, allowed range, help.

        Parameters
        ----------
        value : object, optional
            The value to show (default: the declared default).

        Returns
        -------
        str
            E.g. ``"material.poisson_ratio = 0.3  [-1 < value < 0.5]  Poisson's ratio"``.
        """
        v = self.default if value is dataclasses.MISSING else value
        vs = _fmt_value(v) if self.kind != "str" else repr(v)
        if self.kind == "choice" and isinstance(v, str):
            vs = v
        unit = f" {self.unit}" if self.unit else ""
        flags = []
        if self.live:
            flags.append("live")
        line = f"{self.name} = {vs}{unit}  [{self.allowed()}]"
        if flags:
            line += "  (" + ", ".join(flags) + ")"
        if self.help:
            line += f"  {self.help}"
        return line

    def as_dict(self) -> dict[str, Any]:
        """A JSON-serialisable description (for the workbench's forms).

        Returns
        -------
        dict
            All declared fields plus ``allowed`` (the text of :meth:`allowed`).
        """
        d = dataclasses.asdict(self)
        d["choices"] = list(self.choices)
        d["allowed"] = self.allowed()
        return d


# What a number typed as text may look like: ASCII digits, one optional sign, point and
# exponent, or inf/nan (refused later as "not finite"). Python's int() and float() also take
# fullwidth and other Unicode digits and '_' separators ("１０", "1_0"), which are typos here.
_NUMBER_RE = re.compile(r"[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
                        r"|inf(?:inity)?|nan)", re.IGNORECASE | re.ASCII)


def _ascii_number(s: str) -> str:
    """``s`` if it is a plain ASCII number (see `_NUMBER_RE`), else `ValueError`."""
    if not _NUMBER_RE.fullmatch(s):
        raise ValueError(f"not a plain number: {s!r}")
    return s


class Params(dict):
    """Resolved parameter values: a plain ``dict`` keyed by dotted name.

    Besides ``P["material.density"]``, dotted attribute access works
    (``P.material.density``), and :meth:`sub` returns the parameters under a prefix.
    """

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("__"):
            raise AttributeError(attr)
        return _view(self, attr)

    def sub(self, prefix: str) -> dict[str, Any]:
        """Parameters under ``prefix.``, with the prefix removed.

        Parameters
        ----------
        prefix : str
            E.g. ``"material"`` or ``"bar.material"``.

        Returns
        -------
        dict
            E.g. ``{"model": "neo_hookean", "density": 1000.0, ...}``.
        """
        p = prefix.rstrip(".") + "."
        return {k[len(p):]: v for k, v in self.items() if k.startswith(p)}

    def to_json(self) -> str:
        """JSON of all values, keys sorted (stored in the result set's ``parameters``).

        Returns
        -------
        str
        """
        return json.dumps(dict(self), sort_keys=True, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> Params:
        """Inverse of :meth:`to_json`.

        Parameters
        ----------
        text : str

        Returns
        -------
        Params
        """
        return cls(json.loads(text))


class _ParamView:
    """Attribute access to the parameters under a dotted prefix (see :class:`Params`)."""

    __slots__ = ("_params", "_prefix")

    def __init__(self, params: Params, prefix: str):
        self._params = params
        self._prefix = prefix

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("__"):
            raise AttributeError(attr)
        return _view(self._params, f"{self._prefix}.{attr}")

    def __repr__(self) -> str:
        return f"<parameters {self._prefix}.*: {self._params.sub(self._prefix)}>"


def _view(params: Params, name: str) -> Any:
    if name in params:
        return params[name]
    p = name + "."
    if any(k.startswith(p) for k in params):
        return _ParamView(params, name)
    raise AttributeError(f"no parameter {name!r} (or parameters under '{name}.')")


class ParamSet:
    """The parameters a preset declares.

    Parameters
    ----------
    params : iterable of Param
        Declarations; names must be unique.

    Notes
    -----
    Iterating yields the :class:`Param` in declaration order; ``ps[name]`` returns one
    (an unknown name raises :class:`UnknownParameterError` with suggestions).
    """

    def __init__(self, params: Iterable[Param]):
        self._params: dict[str, Param] = {}
        for p in params:
            if not isinstance(p, Param):
                raise TypeError(f"expected Param, got {type(p).__name__}")
            if p.name in self._params:
                raise ValueError(f"duplicate parameter {p.name!r}")
            self._params[p.name] = p

    def __iter__(self) -> Iterator[Param]:
        return iter(self._params.values())

    def __len__(self) -> int:
        return len(self._params)

    def __contains__(self, name: object) -> bool:
        return name in self._params

    def __getitem__(self, name: str) -> Param:
        try:
            return self._params[name]
        except KeyError:
            raise self.unknown(name) from None

    def names(self) -> list[str]:
        """Declared names, in declaration order."""
        return list(self._params)

    def unknown(self, name: str, value: Any = None) -> UnknownParameterError:
        """Build the error for a name that is not declared (with close matches).

        Parameters
        ----------
        name : str
            The unknown name.
        value : object, optional
            The value that came with it.

        Returns
        -------
        UnknownParameterError
        """
        names = self.names()
        # Close matches, keeping only those nearly as close as the best one, so that
        # 'materal.density' suggests 'material.density' and not also 'material.model'.
        scored = sorted(((difflib.SequenceMatcher(None, name, n).ratio(), n) for n in names),
                        reverse=True)
        best = scored[0][0] if scored else 0.0
        close = [n for r, n in scored if r >= 0.6 and r >= best - 0.15][:3]
        # 'poisson_ratio' for 'material.poisson_ratio': match on the last component(s).
        tail = [n for n in names if n.endswith("." + name) and n not in close]
        suggestions = close + tail
        if suggestions:
            msg = f"unknown parameter '{name}'; did you mean: {', '.join(suggestions)}?"
        else:
            msg = f"unknown parameter '{name}'; known parameters: {', '.join(names)}"
        return UnknownParameterError(msg, name=name, value=value,
                                     allowed=", ".join(names), suggestions=suggestions)

    def defaults(self) -> Params:
        """All declared defaults.

        Returns
        -------
        Params
        """
        return Params((p.name, p.default) for p in self)

    def resolve(self, overrides: Mapping[str, Any] | None = None) -> Params:
        """Validate overrides and merge them over the defaults.

        Parameters
        ----------
        overrides : mapping of str to object, optional
            Dotted name -> value (strings are parsed; see :meth:`Param.validate`).

        Returns
        -------
        Params
            Every declared parameter with the value to use.

        Raises
        ------
        ParameterError
            For the first unknown name or invalid value (in the order given).
        """
        out = self.defaults()
        for name, value in (overrides or {}).items():
            if name not in self._params:
                raise self.unknown(name, value)
            out[name] = self._params[name].validate(value)
        return out

    def describe(self, values: Mapping[str, Any] | None = None) -> list[str]:
        """Lines for ``solidsph show`` (see :meth:`Param.describe`).

        Parameters
        ----------
        values : mapping, optional
            Resolved values to show instead of the defaults.

        Returns
        -------
        list of str
        """
        values = values or {}
        return [p.describe(values.get(p.name, p.default)) for p in self]

    def as_list(self) -> list[dict[str, Any]]:
        """JSON-serialisable declarations (see :meth:`Param.as_dict`)."""
        return [p.as_dict() for p in self]
