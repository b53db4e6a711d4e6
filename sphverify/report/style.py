"""The one style of every figure sphverify draws (report pages, the work-precision and stability
figures): a colour, line style and marker per label, fixed for the whole report; legends outside
the data; slope triangles and reference slopes on log-log axes; unit labels simplified by one
function (``sphverify.units.simplify_units``); how a fitted order is named in a legend.

Colours: a label ("shifting = none", "scheme 5", "grad-sym (p-even)") gets the next free style of
``SERIES_STYLES`` in its group the first time it is drawn and keeps it on every later panel and
page (``reset_styles`` starts a report). Spaces around "=" do not make another label.
"""
from __future__ import annotations

import math
import re

import numpy as np
from matplotlib.lines import Line2D

from sphverify.units import simplify_units

__all__ = ["series_style", "reset_styles", "legend_outside", "slope_triangle", "reference_slopes",
           "order_text", "unit_label", "simplify_units", "NEUTRAL", "SPEED_CMAP", "PRESSURE_CMAP"]

# 16 strong, distinguishable colours (tab10 and six darker ones; no pale tints on white paper),
# then the same colours with other line styles: 64 labels before any style repeats
_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf",
           "#7f7f7f", "#bcbd22", "#0b3d91", "#8b0000", "#006400", "#4b0082", "#b8860b", "#008b8b")
_LINESTYLES = ("-", "--", "-.", ":")
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">")
SERIES_STYLES = tuple({"color": c, "ls": ls, "marker": _MARKERS[(i + 3 * j) % len(_MARKERS)]}
                      for j, ls in enumerate(_LINESTYLES) for i, c in enumerate(_COLORS))
NEUTRAL = "#444444"  # slope triangles, reference slopes, Pareto fronts
SPEED_CMAP = "YlOrRd"  # light at zero speed: a fluid at rest is not a black panel
PRESSURE_CMAP = "viridis"

_ASSIGNED: dict[str, dict[str, int]] = {}


def _key(label: str) -> str:
    return re.sub(r"\s*=\s*", "=", str(label).strip())


def reset_styles() -> None:
    """Forget the assignments (a new report starts with the first style again)."""
    _ASSIGNED.clear()


def series_style(label: str, group: str = "runs") -> dict:
    """``{"color", "ls", "marker"}`` of ``label``: the same on every panel and page. Labels of
    one ``group`` (runs and paths by their swept values; "energy" terms; "operator"s) never share a
    style; different groups, which never share a panel, count from the first style each."""
    assigned = _ASSIGNED.setdefault(group, {})
    key = _key(label)
    if key not in assigned:
        assigned[key] = len(assigned)
    return dict(SERIES_STYLES[assigned[key] % len(SERIES_STYLES)])


def legend_outside(ax, handles=None, fontsize=7.5, title=None, ncol=1):
    """The legend to the right of the axes, outside the data (constrained layout makes room)."""
    kw = dict(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=fontsize,
              ncol=ncol, frameon=False)
    if title:
        kw["title"] = title
        kw["title_fontsize"] = fontsize
    return ax.legend(handles=handles, **kw) if handles is not None else ax.legend(**kw)


def _finite_positive(x, y):
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    return x[ok], y[ok]


def slope_triangle(ax, x, y, order, color=NEUTRAL, label=None):
    """A slope triangle of ``order`` under the data of a log-log panel, in its lower-left part
    (the legend is outside the axes, so nothing covers it), labelled with the order; returns
    a legend handle."""
    x, y = _finite_positive(x, y)
    if x.size < 1 or not (order > 0):
        return None
    lo, hi = x.min(), x.max()
    span = hi / lo if hi > lo else 2.0
    x0 = lo * span**0.08
    x1 = x0 * min(2.0, max(span**0.35, 1.25))
    y1 = y.min() * 0.7  # the top corner below the lowest point
    y0 = y1 / (x1 / x0) ** order
    ax.plot([x0, x1, x1, x0], [y0, y0, y1, y0], color=color, lw=1.0)
    bottom, top = ax.get_ylim()
    ax.set_ylim(min(bottom, y0 * 0.5), top)
    ax.text(x1 * 1.04, math.sqrt(y0 * y1), f"{order:g}", color=color, fontsize=8, va="center", ha="left")
    ax.text(math.sqrt(x0 * x1), y0 * 0.9, "1", color=color, fontsize=8, va="top", ha="center")
    return Line2D([], [], color=color, lw=1.0, label=label or f"expected order {order:g} (triangle)")


def reference_slopes(ax, x, y, orders=(1, 2), color=NEUTRAL):
    """Dotted reference lines of slope ``orders`` through the geometric centre of the data of a
    log-log panel, each labelled at its right end; returns legend handles."""
    x, y = _finite_positive(x, y)
    if x.size < 2 or x.max() <= x.min():
        return []
    xc, yc = math.exp(np.mean(np.log(x))), math.exp(np.median(np.log(y)))
    xs = np.array([x.min(), x.max()])
    handles = []
    styles = (":", (0, (5, 2, 1, 2)), "--")
    for k, p in enumerate(orders):
        ys = yc * (xs / xc) ** p
        ls = styles[k % len(styles)]
        ax.plot(xs, ys, ls=ls, color=color, lw=1.0, alpha=0.8)
        # the label at the right end, inside the axes, where the lines are furthest apart: the
        # steepest above its line, the others below theirs
        xt = xs[1]
        ax.text(xt, yc * (xt / xc) ** p, f"slope {p:g}", color=color, fontsize=7, ha="right",
                va="bottom" if p == max(orders) else "top")
        handles.append(Line2D([], [], color=color, ls=ls, lw=1.0, label=f"reference slope {p:g}"))
    return handles


def order_text(order, n_points: int, verdict: str = "") -> str:
    """How a fitted order reads in a legend: "p = 1.96 (PASS)", or "2 points, no order" for
    a fit through fewer than three points (two points always lie on a line)."""
    if n_points < 3:
        return f"{n_points} point{'s' if n_points != 1 else ''}, no order"
    if not math.isfinite(order):
        return "no order"
    return f"p = {order:.2f}" + (f" ({verdict})" if verdict else "")


def unit_label(quantity: str, unit: str | None) -> str:
    """``quantity (unit)`` with the unit simplified ("L (U/L)" -> "U"); the quantity alone for a
    dimensionless or unknown unit."""
    if not unit:
        return quantity
    u = simplify_units(unit)
    return quantity if u in ("", "1") else f"{quantity} ({u})"
