"""Report constants, labels and small helpers shared by the layout, figures and sections."""
from __future__ import annotations

import json
import math
import re
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure



CLI_NAME = "report"


DEFAULT_REPORTS = "reports"


DEFAULT_THRESHOLDS = "reference_data/thresholds.toml"  # and every other reference_data/thresholds*.toml


HTML_FILE = "index.html"


PDF_FILE = "report.pdf"


PAGE = (11.69, 8.27)  # A4 landscape, inches: every PDF page and every figure


MARGIN = 0.45  # inches, text pages


HTML_DPI = 80


MAX_SNAPSHOT_RUNS = 3


STYLE = {
    "font.size": 9.5,
    "axes.titlesize": 10.5,
    "axes.labelsize": 9.5,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "legend.fontsize": 8,
    "legend.framealpha": 0.85,
    "lines.linewidth": 1.4,
    "lines.markersize": 5,
    "figure.titlesize": 12,
    "axes.spines.top": False,
    "axes.spines.right": False,
}


COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf",
          "#7f7f7f", "#bcbd22")


AXIS_LABELS = {"hdx": "h/dx", "resolution": "resolution", "viscosity": "viscosity", "diffusion": "diffusion",
               "scheme": "scheme", "kernel": "kernel", "integrator": "integrator"}


METRIC_LABELS = {
    "velocity_error_l1": "velocity error (relative L1)",
    "pressure_error_l1": "pressure error (L1 / max|p_exact|)",
    "decay_rate_error": "|decay rate / exact - 1|",
    "frequency_error": "|frequency / exact - 1|",
    "semi_axis_error": "semi-axis error |a - a_exact| / R at t_end",
    "semi_axis_error_max": "max_t |a - a_exact| / R",
    "period_error": "period error |T - T_exact| / T_exact",
    "pressure_error_l2_interior": "pressure error, interior (L2 / rho0 g H)",
    "pressure_error_l2_surface_layer": "pressure error, surface layer (L2 / rho0 g H)",
    "pressure_error_l2_wall_layer": "pressure error, wall layer (L2 / rho0 g H)",
    "pressure_error_linf": "pressure error (Linf / rho0 g H)",
    "max_displacement": "max particle displacement (H)",
    "energy_residual_max": "max |energy balance residual|",
    "decay_rate_elevation_error": "|elevation decay rate / exact - 1|",
    "semi_axis_model_error": "semi-axis error |a - a_model| / R at t_end (viscous model)",
    "semi_axis_model_error_max": "max_t |a - a_model| / R (viscous model)",
    "decay_rate_ratio": "energy decay rate / exact",
    "decay_rate_elevation_ratio": "elevation decay rate / exact",
    "decay_rate_ratio_mode": "energy decay rate / normal mode",
    "decay_rate_elevation_ratio_mode": "elevation decay rate / normal mode",
    "decay_rate_fits_disagreement": "|energy fit / elevation fit - 1|",
    "energy_decay_ratio": "energy decay rate / viscous model",
}




MAX_CONVERGENCE_PANELS = 4


def fmt(x, digits=4) -> str:
    """A number for a table cell: ints as ints, floats to ``digits`` significant digits."""
    if x is None:
        return "-"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        x = float(x)
        if not math.isfinite(x):
            return "-" if math.isnan(x) else str(x)
        if x == 0:
            return "0"
        if x.is_integer() and abs(x) < 1e7:
            return str(int(x))
        return f"{x:.{digits}g}"
    if isinstance(x, (tuple, list)):
        return ", ".join(fmt(v, digits) for v in x)
    return str(x)


def axis_label(name: str) -> str:
    return AXIS_LABELS.get(name, name)


def metric_label(name: str) -> str:
    return METRIC_LABELS.get(name, name.replace("_", " "))


def point_label(point: dict, short=False) -> str:
    parts = []
    for k, v in point.items():
        name = axis_label(k)
        if short and k == "resolution":
            name = "res"
        parts.append(f"{name} {fmt(v)}" if short else f"{name} = {fmt(v)}")
    return ", ".join(parts) if parts else "single run"


def _plain(v):
    """numpy scalars as Python values."""
    if isinstance(v, np.generic):
        return v.item()
    return v


def _json(text, default):
    try:
        return json.loads(text) if text else default
    except (TypeError, ValueError):
        return default


def new_figure(title: str | None = None, subtitle: str | None = None) -> Figure:
    """A page-sized figure with constrained layout (no pyplot: no global backend state)."""
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    fig = Figure(figsize=PAGE, layout=ConstrainedLayoutEngine(rect=(0, 0.03, 1, 0.97)))  # room for the footer
    FigureCanvasAgg(fig)
    if title:
        fig.suptitle(title + (f"\n{subtitle}" if subtitle else ""), fontsize=12)
    return fig


def _suptitle(fig) -> str:
    """The figure's suptitle text (Figure.get_suptitle is matplotlib >= 3.8; the project needs 3.7)."""
    title = getattr(fig, "_suptitle", None)
    return title.get_text() if title is not None else ""


def _style():
    import matplotlib

    return matplotlib.rc_context(STYLE)


def positive(values) -> bool:
    v = np.asarray(values, float)
    return bool(np.any(np.isfinite(v) & (v > 0)))


PDF_CELL_LINES = 4  # a PDF table cell of more lines than this makes its column wider, when there is room


_WIDTH_CACHE: dict = {}


def _text_width(text: str, size: float, bold=False) -> float:
    """Width in points of ``text`` in the default font (Agg's text metrics)."""
    key = (text, size, bold)
    if key not in _WIDTH_CACHE:
        from matplotlib.backends.backend_agg import RendererAgg
        from matplotlib.font_manager import FontProperties

        global _RENDERER
        if "_RENDERER" not in globals():
            _RENDERER = RendererAgg(10, 10, 72)
        prop = FontProperties(size=size, weight="bold" if bold else "normal")
        w = max((_RENDERER.get_text_width_height_descent(line, prop, ismath=False)[0]
                 for line in text.split("\n")), default=0.0)
        _WIDTH_CACHE[key] = float(w)
    return _WIDTH_CACHE[key]


def _clip(text: str, n: int) -> str:
    text = text.replace("\n", " ")
    return text if len(text) <= n else text[:max(n - 1, 1)] + "\u2026"


def _fit_widths(natural, usable, minimum):
    """Column widths summing to at most ``usable``: narrow columns keep their natural width,
    the wide ones share what is left in proportion to the square root of their natural width
    (water-filling: a long note gets more room than a short label, not all of it)."""
    if sum(natural) <= usable:
        return list(natural)
    widths = [None] * len(natural)
    free = list(range(len(natural)))
    left = usable
    while free:
        weight = {j: natural[j] ** 0.5 for j in free}
        total = sum(weight.values())
        share = {j: left * weight[j] / total for j in free}
        fixed = [j for j in free if natural[j] <= share[j]]
        if not fixed:
            for j in free:
                widths[j] = max(share[j], minimum)
            break
        for j in fixed:
            widths[j] = natural[j]
            left -= natural[j]
        free = [j for j in free if j not in fixed]
    return widths


def _wrap_cell(text: str, width: float, size: float, bold=False) -> list:
    """``text`` wrapped to lines of at most ``width`` points, at spaces (each of its own lines
    separately); a word longer than the column is broken (a table cell never leaves its
    column). Nothing is cut."""
    if not text:
        return [""]
    out = []
    for para in str(text).split("\n"):
        out.extend(_wrap_line(para, width, size, bold))
    return out


# a line may break after "_", "/" or a "-" that is not a sign or an exponent's ("1.2e-07", "-0.5")
_BREAK_AFTER = re.compile(r"(?:[^_/\-]|-(?=\d))*(?:[_/]|-(?!\d))|(?:[^_/\-]|-(?=\d))+")


def _pieces(text: str) -> list:
    """``(piece, space before)``: the words of ``text`` split after "_", "-" and "/"."""
    out = []
    for wi, word in enumerate(text.split(" ")):
        for pi, piece in enumerate(_BREAK_AFTER.findall(word) or [""]):
            out.append((piece, wi > 0 and pi == 0))
    return out


def _wrap_line(text: str, width: float, size: float, bold=False) -> list:
    """Greedy wrapping by measured width at spaces and after "_", "-", "/"; a piece wider than
    the column is broken between characters (nothing is cut)."""
    if not text or _text_width(text, size, bold) <= width:
        return [text]
    lines, cur = [], ""
    for piece, space in _pieces(text):
        cand = cur + (" " if space and cur else "") + piece
        if _text_width(cand, size, bold) <= width:
            cur = cand
            continue
        if cur:
            lines.append(cur)
        cur = piece
        while _text_width(cur, size, bold) > width and len(cur) > 1:  # an unbreakable piece: by characters
            k = len(cur) - 1
            while k > 1 and _text_width(cur[:k], size, bold) > width:
                k -= 1
            lines.append(cur[:k])
            cur = cur[k:]
    if cur:
        lines.append(cur)
    return lines


def longest_word_width(text: str, size: float, bold=False) -> float:
    """Width in points of the widest piece of ``text`` that ``_wrap_cell`` cannot break (words
    split after "_", "-", "/"): a column at least this wide breaks no word inside."""
    return max((_text_width(p, size, bold) for line in str(text).split("\n") for p, _ in _pieces(line)),
               default=0.0)
