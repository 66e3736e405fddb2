"""Interactive charts for the report's index.html (plotly): links per second per backend x
configuration with the paper's GTX 260 beside them, the per-stage stacked bars of Table 2, and
the frame rates of ``linkbench animate`` runs beside the paper's 30-40 fps. Hover shows the
values, a click on a legend entry hides or shows that backend.

Each chart is its figure's JSON in the page, drawn once plotly.js is there (``plotly_js``:
inline by default, so the page needs no network, or one shared compressed copy)."""

from __future__ import annotations

import base64
import json
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from framework.core.stages import target_label
from framework.report import plotly_js
from framework.report.colours import (ERROR_MARKER, PAPER_COLOUR, backend_colour, decades,
                                      device_pattern, device_rank)
from framework.report.load import Measurements
from framework.report.paper import paper_row
from framework.report.plots import stage_bars
from framework.report.tables import LINK_STAGES, _per_method, targets

PAPER_FPS = (30.0, 40.0)  # the paper's dynamic scenes on a GTX 260 (Figure 1, section 6)
_DRAW = """<script>
window.linkbenchPlotly.then(Plotly => {
  for (const node of document.querySelectorAll("script.linkbench-chart")) {
    const figure = JSON.parse(node.textContent);
    Plotly.newPlot(node.dataset.target, figure.data, figure.layout,
                   {displaylogo: false, responsive: true});
  }
});
</script>"""
# The charts' look, the project's own rather than the installed plotly's default template
# (which changes between plotly releases): the pages regenerate byte for byte from an archive
# whatever plotly draws them. plotly.js applies it as layout.template.
TEMPLATE = {"layout": {
    "colorway": ["#636efa", "#EF553B", "#00cc96", "#ab63fa", "#FFA15A", "#19d3f3", "#FF6692",
                 "#B6E880", "#FF97FF", "#FECB52"],
    "font": {"color": "#2a3f5f"}, "hovermode": "closest", "hoverlabel": {"align": "left"},
    "paper_bgcolor": "white", "plot_bgcolor": "#E5ECF6", "title": {"x": 0.05},
    **{axis: {"automargin": True, "gridcolor": "white", "linecolor": "white", "ticks": "",
              "title": {"standoff": 15}, "zerolinecolor": "white", "zerolinewidth": 2}
       for axis in ("xaxis", "yaxis")},
}}


@dataclass(frozen=True)
class FrameRun:
    """One ``linkbench animate`` results directory: its summary and frames table
    (``framework.harness.results.frames.read_results``)."""

    summary: dict
    frames: pd.DataFrame

    @property
    def label(self) -> str:
        row = self.frames.iloc[0]
        return f"{target_label(row['backend'], row['device'])} {row['scenario']}"


def available() -> bool:
    """Whether plotly is installed (the ``report`` extra)."""
    try:
        import plotly  # noqa: F401
    except ModuleNotFoundError:
        return False
    return True


def log_axis(values) -> dict:
    """A plotly log axis of whole decades with a labelled tick at each (``decades``); a plain
    log axis where nothing is positive."""
    span = decades(values)
    if span is None:
        return {"type": "log"}
    return {"type": "log", "range": list(span), "dtick": 1, "exponentformat": "power"}


def _links_figure(m: Measurements):
    """Links per second per configuration: one bar per backend x device (the backend's colour,
    a pattern per further device), the paper's black; an errored point is a cross at the foot
    of the axis, named in its hover text."""
    import plotly.graph_objects as go

    per = _per_method(m).sort_values(["method", "bins", "a_min"], ascending=[True, True, False])
    figure = go.Figure()
    labels = [f"{r.method.upper()} {int(r.bins)} {r.a_min_label}"
              for r in per.drop_duplicates(["method", "bins", "a_min"]).itertuples()]
    paper = [paper_row(int(label.split()[1]), _amin(label.split()[2]), label.split()[0].lower())
             for label in labels]
    paper_values = [p["links_per_s"] / 1e6 if p else None for p in paper]
    axis = log_axis([*per["Mlinks/s"].dropna(), *(v for v in paper_values if v)])
    pairs = targets(m.summaries)
    for backend, device in pairs:
        rows = per[(per["backend"] == backend) & (per["device"] == device)]
        x = [f"{r.method.upper()} {int(r.bins)} {r.a_min_label}" for r in rows.itertuples()]
        rank = device_rank(device, [d for b, d in pairs if b == backend])
        name = target_label(backend, device)
        figure.add_bar(name=name, y=rows["Mlinks/s"], x=x, legendgroup=name,
                       marker={"color": backend_colour(backend),
                               "pattern": {"shape": device_pattern(rank)}},
                       hovertemplate="%{x}: %{y:.3g} M links/s<extra>%{fullData.name}</extra>")
        _add_errors(figure, rows, x, name, backend, axis)
    figure.add_bar(name="GTX 260 (paper)", x=labels, y=paper_values,
                   marker_color=PAPER_COLOUR,
                   hovertemplate="%{x}: %{y:.3g} M links/s<extra>GTX 260 (paper)</extra>")
    figure.update_layout(title="Links per second (method, bins, A_min)", barmode="group",
                         yaxis={**axis, "title": "M links/s"}, height=420)
    return figure


def _add_errors(figure, rows: pd.DataFrame, x: list[str], name: str, backend: str,
                axis: dict) -> None:
    """Crosses at the foot of the axis for the errored points of one backend x device."""
    errored = rows["status"].isin(("error", "mismatch")).to_numpy()
    if not errored.any():
        return
    foot = 10.0 ** axis["range"][0] if "range" in axis else 1.0
    labels = [label for label, bad in zip(x, errored) if bad]
    statuses = list(rows["status"][errored])
    figure.add_scatter(name=f"{name}: errored", x=labels, y=[foot] * len(labels),
                       mode="markers", legendgroup=name, customdata=statuses,
                       marker={"symbol": ERROR_MARKER, "size": 11, "color": backend_colour(backend)},
                       hovertemplate="%{x}: %{customdata}, no time<extra>" + name + "</extra>")


def _amin(label: str) -> float:
    numerator, _, denominator = label.partition("/")
    return float(numerator) / float(denominator) if denominator else float(numerator)


def _stages_figure(m: Measurements):
    import plotly.graph_objects as go

    bars = stage_bars(m)
    figure = go.Figure()
    names = [name for name, _ in bars]
    for label, stage in LINK_STAGES[:-1]:
        values = [shares.get(stage) for _, shares in bars]
        if any(v is not None for v in values):
            figure.add_bar(name=label, y=names, x=values, orientation="h",
                           hovertemplate="%{y}: %{x:.3g} ms<extra>" + label + "</extra>")
    figure.update_layout(title="Link creation per stage, ms (staged; Table 2's point)",
                         barmode="stack", height=160 + 28 * len(bars),
                         yaxis={"autorange": "reversed"}, xaxis={"title": "ms"})
    return figure


def _frames_figure(runs: list[FrameRun]):
    """Frames per second of every frame (1000 / the frame's host wall time), one line per run,
    over the paper's 30-40 fps band."""
    import plotly.graph_objects as go

    figure = go.Figure()
    low, high = PAPER_FPS
    last = max(int(run.frames["frame"].max()) for run in runs)
    figure.add_scatter(name=f"GTX 260 (paper): {low:.0f}-{high:.0f} fps", x=[0, last, last, 0, 0],
                       y=[low, low, high, high, low], fill="toself", mode="lines",
                       line={"width": 0}, fillcolor="rgba(0,0,0,0.15)", hoverinfo="name")
    for run in runs:
        totals = run.frames[run.frames["phase"] == "frame"]
        figure.add_scatter(name=f"{run.label} (median {run.summary['fps_median']:.3g})",
                           x=totals["frame"], y=1e3 / totals["ms"].astype(float),
                           mode="lines+markers",
                           line={"color": backend_colour(str(run.frames.iloc[0]["backend"]))},
                           customdata=totals[["NL"]].to_numpy(),
                           hovertemplate="frame %{x}: %{y:.3g} fps, NL %{customdata[0]}"
                                         "<extra>%{fullData.name}</extra>")
    fps = [v for run in runs for v in 1e3 / run.frames[run.frames["phase"] == "frame"]["ms"]
           .astype(float)]
    figure.update_layout(title="Frame rate of the dynamic scene (every frame rebuilt)",
                         xaxis={"title": "frame", "tickformat": "d"},
                         yaxis={**log_axis([*fps, low, high]), "title": "fps"},
                         height=420, showlegend=True)
    return figure


def _quality_figure(table: pd.DataFrame):
    """Path-traced error against link-creation and frame time (``quality_times``), one colour
    per backend x device, circles AR and diamonds IV; hover names the configuration."""
    from plotly.subplots import make_subplots

    figure = make_subplots(rows=1, cols=2, shared_yaxes=True, horizontal_spacing=0.04,
                           subplot_titles=("link creation", "frame: links + K bounces"))
    for target, rows in table.groupby("target", sort=True):
        names = [f"{r.method.upper()} {r.bins} {r.a_min_label} m={r.push_down}"
                 for r in rows.itertuples()]
        symbols = ["diamond" if m == "iv" else "circle" for m in rows["method"]]
        for column, time in enumerate(("LC ms", "frame ms"), start=1):
            figure.add_scatter(x=rows[time], y=100 * rows["error"], mode="markers",
                               name=target, legendgroup=target, showlegend=column == 1,
                               text=names, marker={"symbol": symbols, "size": 9,
                                                   "color": backend_colour(str(target).split(":")[0])},
                               hovertemplate="%{text}: %{y:.1f} % at %{x:.3g} ms"
                                             "<extra>%{fullData.name}</extra>",
                               row=1, col=column)
    figure.update_xaxes(**log_axis([*table["LC ms"], *table["frame ms"]]), title="ms")
    figure.update_yaxes(title="error against the path tracer (%)", col=1)
    figure.update_layout(title=f"Quality against time (K = {int(table['K'].max())}; "
                               "circles AR, diamonds IV)", height=440)
    return figure


def _typed_array(spec: dict) -> np.ndarray:
    """A typed-array spec of plotly 6 and later (``{"dtype": "f8", "bdata": base64, "shape":
    "2, 3"}``, native byte order) as the numpy array it encodes."""
    values = np.frombuffer(base64.b64decode(spec["bdata"]), dtype=np.dtype(spec["dtype"]))
    shape = spec.get("shape")
    return values.reshape([int(n) for n in shape.split(",")]) if shape else values


def _plain(value):
    """``value`` (a figure's dict, with numpy arrays, scalars and plotly's typed-array specs
    in it) as plain JSON values: arrays as lists, NaN and infinities as null (JSON has
    neither)."""
    if isinstance(value, dict):
        if set(value) in ({"dtype", "bdata"}, {"dtype", "bdata", "shape"}):
            return _plain(_typed_array(value))
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(item) for item in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def figure_json(figure) -> str:
    """The figure's data and layout as JSON, written by the project (sorted keys, plain lists,
    ``TEMPLATE`` in place of plotly's default): the same bytes under every plotly release."""
    spec = figure.to_plotly_json()
    spec = {"data": spec["data"], "layout": {**spec["layout"], "template": TEMPLATE}}
    return json.dumps(_plain(spec), sort_keys=True, separators=(",", ":"), allow_nan=False)


def _embedded(figure, index: int) -> str:
    """The figure's div and its JSON (``</`` escaped, so no string closes the script)."""
    target = f"linkbench-chart-{index}"
    data = figure_json(figure).replace("</", "<\\/")
    return (f"<div id='{target}' class='chart'></div>\n<script type='application/json' "
            f"class='linkbench-chart' data-target='{target}'>{data}</script>")


def charts_html(m: Measurements, frame_runs: list[FrameRun] = (),
                shared_plotly: str | None = None, quality: pd.DataFrame | None = None) -> str:
    """The charts as HTML for index.html: links per second and stages (where the run measured
    points), frame rates (where ``frame_runs`` are given), quality against time (where
    ``quality``, a ``quality_times`` table, has rows); plotly.js inline, or the shared
    compressed copy at the relative URL ``shared_plotly``. An empty string with no chart."""
    figures = []
    if not m.summaries.empty and not _per_method(m).empty:
        figures += [_links_figure(m), _stages_figure(m)]
    if frame_runs:
        figures.append(_frames_figure(list(frame_runs)))
    if quality is not None and not quality.empty:
        figures.append(_quality_figure(quality))
    if not figures:
        return ""
    script = (plotly_js.shared_script(shared_plotly) if shared_plotly
              else plotly_js.inline_script())
    return "\n".join([*(_embedded(f, i) for i, f in enumerate(figures)), script, _DRAW])


__all__ = ["FrameRun", "PAPER_FPS", "available", "charts_html"]
