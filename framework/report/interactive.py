"""Interactive charts for the report's index.html (plotly): links per second per backend x
configuration with the paper's GTX 260 beside them, and the per-stage stacked bars of Table 2.
Hover shows the values, a click on a legend entry hides or shows that backend. The first chart
carries plotly.js inline, so the page needs no network."""

from __future__ import annotations

from framework.core.stages import target_label
from framework.report.load import Measurements
from framework.report.paper import paper_row
from framework.report.plots import stage_bars
from framework.report.tables import LINK_STAGES, _per_method, targets


def available() -> bool:
    """Whether plotly is installed (the ``report`` extra)."""
    try:
        import plotly  # noqa: F401
    except ModuleNotFoundError:
        return False
    return True


def _links_figure(m: Measurements):
    import plotly.graph_objects as go

    per = _per_method(m).sort_values(["method", "bins", "a_min"], ascending=[True, True, False])
    figure = go.Figure()
    labels = [f"{r.method.upper()} {int(r.bins)} {r.a_min_label}"
              for r in per.drop_duplicates(["method", "bins", "a_min"]).itertuples()]
    for backend, device in targets(m.summaries):
        rows = per[(per["backend"] == backend) & (per["device"] == device)]
        figure.add_bar(name=target_label(backend, device), y=rows["Mlinks/s"],
                       x=[f"{r.method.upper()} {int(r.bins)} {r.a_min_label}"
                          for r in rows.itertuples()],
                       hovertemplate="%{x}: %{y:.3g} M links/s<extra>%{fullData.name}</extra>")
    paper = [paper_row(int(label.split()[1]), _amin(label.split()[2]), label.split()[0].lower())
             for label in labels]
    figure.add_bar(name="GTX 260 (paper)", x=labels,
                   y=[p["links_per_s"] / 1e6 if p else None for p in paper],
                   marker_color="black",
                   hovertemplate="%{x}: %{y:.3g} M links/s<extra>GTX 260 (paper)</extra>")
    figure.update_layout(title="Links per second (method, bins, A_min)", barmode="group",
                         yaxis={"type": "log", "title": "M links/s"}, height=420)
    return figure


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


def charts_html(m: Measurements) -> str:
    """The charts as HTML fragments for index.html, plotly.js inline in the first; an empty
    string for a run without measured points."""
    if m.summaries.empty or _per_method(m).empty:
        return ""
    figures = [_links_figure(m), _stages_figure(m)]
    return "\n".join(figure.to_html(full_html=False, include_plotlyjs=index == 0,
                                    config={"displaylogo": False})
                     for index, figure in enumerate(figures))


__all__ = ["available", "charts_html"]
