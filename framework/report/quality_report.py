"""The quality report: error against link-creation and frame time, a table and a Pareto plot.

Input is the list of ``harness.quality.points.QualityPoint``; output a markdown table (one row per
configuration and bounce count, Pareto-optimal rows marked), a CSV, a two-panel PNG (error
against link-creation time and against frame time, log time axis; the paper's configurations,
Table 1's bins x A_min without push-down, ringed) and signed error images of the paper's
Table 2 configuration.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the Agg backend)
from PIL import Image  # noqa: E402

from framework.core.atomic import check_output_file  # noqa: E402
from framework.core.config import format_amin  # noqa: E402
from framework.harness.quality.points import QualityPoint  # noqa: E402
from framework.harness.quality.metrics import error_pixels  # noqa: E402
from framework.harness.results.directory import write_atomic  # noqa: E402

PAPER_BINS = (64, 256)
PAPER_AMIN = (1 / 16, 1 / 64, 1 / 256, 1 / 1024)
TABLE2 = (256, 1 / 1024)
_COLOURS = {("ar", 64): "#9ecae1", ("ar", 256): "#08519c", ("iv", 64): "#fdae6b",
            ("iv", 256): "#a63603"}


def is_paper(point: QualityPoint) -> bool:
    """A configuration of the paper's Table 1 (push-down 0)."""
    c = point.config
    return (c.push_down == 0 and c.bins in PAPER_BINS
            and any(abs(c.a_min - a) <= 1e-12 for a in PAPER_AMIN))


def pareto_front(points: Sequence[QualityPoint], time_of: str) -> set[int]:
    """Indices of the points no other point of the same bounce count beats in both error and
    ``time_of`` ('link_ms' or 'frame_ms'), lower being better."""
    front = set()
    for i, p in enumerate(points):
        dominated = any(
            q.bounces == p.bounces and j != i
            and getattr(q, time_of) <= getattr(p, time_of) and q.metrics.error <= p.metrics.error
            and (getattr(q, time_of) < getattr(p, time_of) or q.metrics.error < p.metrics.error)
            for j, q in enumerate(points))
        if not dominated:
            front.add(i)
    return front


def _worst_face(point: QualityPoint) -> str:
    if not point.metrics.per_face:
        return ""
    name, value = max(point.metrics.per_face.items(), key=lambda item: abs(item[1]))
    return f"{name} {value:+.1%}"


def markdown_table(points: Sequence[QualityPoint]) -> str:
    """The table of every point (error, bias, times, counts; * on the frame-time front)."""
    front = pareto_front(points, "frame_ms")
    lines = ["| K | method | bins | A_min | push | NP | NL | links ms | frame ms | error | bias "
             "| worst face | front |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    order = sorted(range(len(points)), key=lambda i: (points[i].bounces, points[i].config.method,
                                                       points[i].config.bins,
                                                       -points[i].config.a_min,
                                                       points[i].config.push_down))
    for i in order:
        p, c = points[i], points[i].config
        lines.append(f"| {p.bounces} | {c.method.upper()} | {c.bins} | {format_amin(c.a_min)} | "
                     f"{c.push_down} | {p.num_patches} | {p.num_links} | {p.link_ms:.1f} | "
                     f"{p.frame_ms:.1f} | {p.metrics.error:.1%} | {p.metrics.bias:+.1%} | "
                     f"{_worst_face(p)} | {'*' if i in front else ''} |")
    return "\n".join(lines) + "\n"


def csv_text(points: Sequence[QualityPoint]) -> str:
    """One CSV row per point: configuration, counts, times (ms), error and bias."""
    rows = ["bounces,method,bins,a_min,push_down,num_patches,num_links,link_ms,light_ms,"
            "frame_ms,error,bias"]
    for p in points:
        c = p.config
        rows.append(f"{p.bounces},{c.method},{c.bins},{c.a_min!r},{c.push_down},{p.num_patches},"
                    f"{p.num_links},{p.link_ms:.3f},{p.light_ms:.3f},{p.frame_ms:.3f},"
                    f"{p.metrics.error:.5f},{p.metrics.bias:.5f}")
    return "\n".join(rows) + "\n"


def _panel(axis: plt.Axes, points: Sequence[QualityPoint], time_of: str, title: str) -> None:
    for p in points:
        c = p.config
        colour = _COLOURS.get((c.method, c.bins), "grey")
        marker = "o" if c.push_down == 0 else "s"
        axis.scatter(getattr(p, time_of), 100 * p.metrics.error, s=28, marker=marker,
                     color=colour, edgecolors="black" if is_paper(p) else "none", linewidths=1.2,
                     zorder=3)
        if (c.bins, c.a_min) == TABLE2 and c.push_down == 0:
            axis.annotate(c.method.upper(), (getattr(p, time_of), 100 * p.metrics.error),
                          textcoords="offset points", xytext=(4, 4), fontsize=7)
    front = sorted((points[i] for i in pareto_front(points, time_of)),
                   key=lambda p: getattr(p, time_of))
    axis.plot([getattr(p, time_of) for p in front], [100 * p.metrics.error for p in front],
              color="grey", linewidth=0.8, zorder=2)
    axis.set_xscale("log")
    axis.set_xlabel(f"{title} (ms)", fontsize=8)
    axis.set_ylabel("error (%)", fontsize=8)
    axis.tick_params(labelsize=7)
    axis.grid(True, which="both", linewidth=0.3)


def pareto_png(points: Sequence[QualityPoint], title: str) -> bytes:
    """The two-panel Pareto plot of the points of the largest bounce count, as PNG bytes."""
    last = max(p.bounces for p in points)
    chosen = [p for p in points if p.bounces == last]
    figure, axes = plt.subplots(1, 2, figsize=(8.0, 3.2), sharey=True)
    _panel(axes[0], chosen, "link_ms", "link creation")
    _panel(axes[1], chosen, "frame_ms", f"frame: links + {last} bounces")
    handles = [plt.Line2D([], [], marker="o", linestyle="", color=colour,
                          label=f"{method.upper()} {bins}")
               for (method, bins), colour in _COLOURS.items()]
    handles += [plt.Line2D([], [], marker="s", linestyle="", color="grey", label="push-down 1"),
                plt.Line2D([], [], marker="o", linestyle="", color="white",
                           markeredgecolor="black", label="paper (Table 1)")]
    axes[1].legend(handles=handles, fontsize=6, loc="upper right")
    figure.suptitle(title, fontsize=9)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=90, bbox_inches="tight",
                   pil_kwargs={"optimize": True})
    plt.close(figure)
    return buffer.getvalue()


def error_png(point: QualityPoint) -> bytes:
    """The signed error image (``quality_metrics.error_pixels``) as PNG bytes."""
    pixels = error_pixels(point.metrics.error_image, point.metrics.valid)
    buffer = io.BytesIO()
    Image.fromarray(pixels, mode="RGB").save(buffer, format="PNG", optimize=True)
    return buffer.getvalue()


def error_name(point: QualityPoint) -> str:
    """File name of a point's error image: ``error_<method>_<bins>_amin<N>_m<push>_k<K>.png``."""
    c = point.config
    return (f"error_{c.method}_{c.bins}_amin{format_amin(c.a_min).replace('1/', '')}"
            f"_m{c.push_down}_k{point.bounces}.png")


def write_report(points: Sequence[QualityPoint], folder: Path, header: str) -> list[Path]:
    """Writes ``quality.md`` (``header`` then the table), ``quality.csv``, ``pareto.png`` and the
    error images of the Table 2 configuration into ``folder``; returns the paths written.

    Raises:
        ConfigError: one of the files is a FIFO, a device or a directory (before any is
            written).
    """
    folder = Path(folder)
    for name in ("quality.md", "quality.csv", "pareto.png"):  # before anything is drawn
        check_output_file(folder / name, "--out", force=True)
    written = {folder / "quality.md": (header + "\n" + markdown_table(points)).encode(),
               folder / "quality.csv": csv_text(points).encode(),
               folder / "pareto.png": pareto_png(points, "error against time")}
    for p in points:
        if (p.config.bins, p.config.a_min) == TABLE2 and p.config.push_down == 0:
            written[folder / error_name(p)] = error_png(p)
    for path, data in written.items():
        write_atomic(path, data)
    return list(written)
