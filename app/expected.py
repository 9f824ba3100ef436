"""The expected range of a probe drawn on its workbench plot.

A preset's ``EXPECTED`` record (`solver.presets.ExpectedRange`: the final value's range, its
unit and source) shows on the probe family's panel as a translucent horizontal band between
``lo`` and ``hi`` (an open side runs to the plot's edge), in the probe's colour, with a
legend entry "name: expected [lo, hi] unit (source)". Where the run's initial physical
parameters differ from the defaults the range is stated for, the entry says "(for the
default parameters)" and the band is hatched: it says nothing about this run then.
Kept out of `app.server` (the page's construction), which calls `add_expected_bands` once
per probe panel.
"""

from __future__ import annotations

import math


def band_label(e, scale: float, unit: str, applies: bool = True) -> str:
    """Legend text: ``name: expected [lo, hi] unit (source)`` in the display unit
    (``scale``: display value per SI value)."""
    lo, hi = (f"{v * scale:.4g}" if math.isfinite(v) else ("−∞" if v < 0 else "∞")
              for v in (e.lo, e.hi))
    u = f" {unit}" if unit else ""
    note = "" if applies else ", for the default parameters"
    source = e.source.split(" (")[0].replace("../shared/reference/", "")  # short: the legend
    return f"{e.probe}: expected [{lo}, {hi}]{u} ({source}{note})"


def add_expected_bands(fig, names, expected, scale: float, unit: str, colours,
                       attributes=None) -> list:
    """Draw the expected band of each probe in ``names`` that has one on ``fig``.

    Parameters
    ----------
    fig : bokeh.plotting.figure
        The probe family's panel (its y axis in the display unit).
    names : sequence of str
        The family's probes, in the order of their lines.
    expected : dict of str to solver.presets.ExpectedRange
        The scene's expected ranges (SI).
    scale : float
        Display value per SI value of this family (1e3 for m shown in mm).
    unit : str
        The display unit.
    colours : sequence
        The colour of each probe's line (same order as ``names``).
    attributes : dict, optional
        `solver.presets.expected_attributes` of the run: ``expected_applies``.

    Returns
    -------
    list of bokeh.models.BoxAnnotation
        One per band drawn.
    """
    from bokeh.models import BoxAnnotation, LegendItem

    out = []
    for name, colour in zip(names, colours, strict=True):
        e = expected.get(name)
        if e is None:
            continue
        applies = str((attributes or {}).get(name, {}).get("expected_applies", "yes")) == "yes"
        box = BoxAnnotation(bottom=e.lo * scale if math.isfinite(e.lo) else None,
                            top=e.hi * scale if math.isfinite(e.hi) else None,
                            fill_color=colour, fill_alpha=0.15, line_color=colour,
                            line_alpha=0.6, line_dash="dotted",
                            hatch_pattern=None if applies else "/", hatch_alpha=0.3,
                            hatch_color=colour, name=f"expected_{name}")
        fig.add_layout(box)
        if e.lo == e.hi:  # a zero-height box does not show: mark the value with its edges
            box.line_width = 3
        # a legend entry for the band: a glyph-less renderer would draw nothing, so the
        # entry points at the probe's own line renderer and only carries the text
        line = next((r for r in fig.renderers if getattr(r.glyph, "y", None)
                     == f"plot_probe_{name}"), None)
        if line is not None and fig.legend:
            fig.legend[0].items.append(LegendItem(label=band_label(e, scale, unit, applies),
                                                  renderers=[line]))
        out.append(box)
    return out
