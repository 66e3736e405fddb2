"""plotly.js for the report pages, with no network: inline in each page (the default, one
self-contained file), or one shared compressed copy beside several pages.

The shared copy (``plotly.gz.js``, about 2 MB instead of 4.8 MB per page) is plotly.min.js,
gzip-compressed and base64-encoded into a script that sets ``window.LINKBENCH_PLOTLY_GZ``; a page
loads it with a ``<script src>`` (which works from ``file://``, where a fetch does not) and
decompresses it with the browser's ``DecompressionStream``. It serves a set of committed report
sites that would otherwise carry one full copy each.
"""

from __future__ import annotations

import base64
import gzip
from pathlib import Path

from framework.harness.results.directory import write_atomic

SHARED_NAME = "plotly.gz.js"
_VARIABLE = "LINKBENCH_PLOTLY_GZ"
# Decompresses the shared copy once, evaluates it in the global scope (plotly.js's UMD
# wrapper then sets window.Plotly), then calls every queued drawing function.
_LOADER = """<script>
window.linkbenchPlotly = (async () => {
  if (!window.Plotly) {
    const bytes = Uint8Array.from(atob(window.%s), c => c.charCodeAt(0));
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
    (0, eval)(await new Response(stream).text());
  }
  return window.Plotly;
})();
</script>""" % _VARIABLE
_INLINE_READY = "<script>window.linkbenchPlotly = Promise.resolve(window.Plotly);</script>"


def plotly_min_js() -> str:
    """plotly.min.js as shipped with the installed plotly package."""
    from plotly.offline import get_plotlyjs

    return get_plotlyjs()


def inline_script() -> str:
    """plotly.js inline, then ``window.linkbenchPlotly``, a promise of the Plotly object."""
    return f"<script>{plotly_min_js()}</script>\n{_INLINE_READY}"


def shared_script(src: str) -> str:
    """The page's reference to a shared copy at ``src`` (a URL relative to the page), then the
    loader that resolves ``window.linkbenchPlotly``."""
    return f"<script src='{src}'></script>\n{_LOADER}"


def write_shared(path: Path) -> Path:
    """Writes the shared compressed copy to ``path`` (rewritten atomically: it is derived from
    the installed plotly, and every page that names it draws with the same version)."""
    packed = base64.b64encode(gzip.compress(plotly_min_js().encode(), 9, mtime=0)).decode()
    write_atomic(path, f"window.{_VARIABLE}=\"{packed}\";\n")
    return path


__all__ = ["SHARED_NAME", "inline_script", "shared_script", "write_shared"]
