"""Parameter sources: ``--set NAME=VALUE`` items, TOML files, and their merge.

Pure Python, cheap to import. The values are strings or TOML scalars, never code: they are
only ever converted and validated by `solver.params.ParamSet.resolve`.
"""

from __future__ import annotations

import os
import re
import tomllib
from collections.abc import Iterable, Mapping
from typing import Any

from solver.params import ParameterError, _fmt_value

__all__ = ["load_toml", "merge_overrides", "parse_set_args"]


def parse_set_args(items: Iterable[str] | None) -> dict[str, str]:
    """Parse repeated ``--set NAME=VALUE`` arguments.

    Parameters
    ----------
    items : iterable of str or None
        E.g. ``["material.poisson_ratio=0.3", "resolution=40"]``. The value is everything
        after the first ``=`` (whitespace around name and value is dropped). A name given
        twice keeps its last value.

    Returns
    -------
    dict of str to str
        Name -> value string, not yet validated.

    Raises
    ------
    ParameterError
        For an item without ``=`` or with an empty name.
    """
    out: dict[str, str] = {}
    for item in items or ():
        if "=" not in item:
            raise ParameterError(
                f"--set {item!r}: missing '='; allowed: NAME=VALUE "
                f"(e.g. --set material.poisson_ratio=0.3)", name=None, value=item,
                allowed="NAME=VALUE")
        name, _, value = item.partition("=")
        name = name.strip()
        if not name:
            raise ParameterError(
                f"--set {item!r}: empty parameter name; allowed: NAME=VALUE "
                f"(e.g. --set material.poisson_ratio=0.3)", name=None, value=item,
                allowed="NAME=VALUE")
        out[name] = value.strip()
    return out


_TOML_POS = re.compile(r"\s*\(at line (\d+), column (\d+)\)\s*$")
_TOML_END = re.compile(r"\s*\(at end of document\)\s*$")


def _flatten(table: Mapping[str, Any], prefix: str, out: dict[str, Any], path: str) -> None:
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            _flatten(value, name + ".", out, path)
        else:
            if name in out:
                raise ParameterError(
                    f"{path}: parameter '{name}' is given twice (value {_fmt_value(out[name])} "
                    f"and {_fmt_value(value)}); allowed: each parameter once",
                    name=name, value=value, allowed="each parameter once")
            out[name] = value


def load_toml(path: str | os.PathLike) -> dict[str, Any]:
    """Read a TOML parameter file, flattening tables to dotted names.

    ``[material]`` / ``poisson_ratio = 0.3`` gives ``{"material.poisson_ratio": 0.3}``;
    TOML dotted keys and quoted dotted keys give the same names.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    dict of str to object
        Dotted name -> TOML value (typed; validate with :meth:`ParamSet.resolve`).

    Raises
    ------
    ParameterError
        If the file is missing or unreadable, or is not valid TOML (the message gives the
        file name, line and column).
    """
    p = os.fspath(path)
    try:
        with open(p, "rb") as fh:
            raw = fh.read()
    except FileNotFoundError:
        raise ParameterError(f"parameter file '{p}' not found; allowed: an existing TOML file",
                             name=None, value=p, allowed="an existing TOML file") from None
    except OSError as exc:
        raise ParameterError(
            f"parameter file '{p}' cannot be read ({exc.strerror or exc}); "
            f"allowed: a readable TOML file", name=None, value=p,
            allowed="a readable TOML file") from None
    try:
        text = raw.decode("utf-8")
        data = tomllib.loads(text)
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        col = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise ParameterError(
            f"{p}: line {line}, column {col}: invalid TOML: not UTF-8 text; "
            f"allowed: a UTF-8 TOML file", name=None, value=p, allowed="valid TOML") from None
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = _TOML_POS.search(msg)
        if m:
            line, col = int(m.group(1)), int(m.group(2))
            msg = msg[: m.start()]
        else:
            lines = text.split("\n")
            line, col = len(lines), len(lines[-1]) + 1
            msg = _TOML_END.sub("", msg) + " (at end of document)"
        raise ParameterError(
            f"{p}: line {line}, column {col}: invalid TOML: {msg}; allowed: valid TOML "
            f"(NAME = VALUE lines, [table] headers)",
            name=None, value=p, allowed="valid TOML") from None
    out: dict[str, Any] = {}
    _flatten(data, "", out, p)
    return out


def merge_overrides(toml_dict: Mapping[str, Any] | None,
                    set_dict: Mapping[str, Any] | None) -> dict[str, Any]:
    """Merge parameter sources: the TOML file first, then ``--set`` wins.

    Parameters
    ----------
    toml_dict : mapping or None
        From :func:`load_toml`.
    set_dict : mapping or None
        From :func:`parse_set_args`.

    Returns
    -------
    dict
        Overrides to pass to :meth:`ParamSet.resolve`.
    """
    out: dict[str, Any] = dict(toml_dict or {})
    out.update(set_dict or {})
    return out
