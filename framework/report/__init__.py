"""Reports of measurements (pandas): the paper's tables, derived figures, plots, comparisons.

    from framework.report import load, build_table, format_table, write_site, compare_runs
    m = load("results/table1-...")          # a run directory or a pytest-benchmark JSON file
    print(format_table(build_table(m, "1"), m, "md"))
"""

from framework.report.compare import Comparison, compare_runs
from framework.report.load import Measurements, load
from framework.report.formats import FORMATS, format_table
from framework.report.site import TABLES, build_table, write_site

__all__ = ["Comparison", "FORMATS", "Measurements", "TABLES", "build_table", "compare_runs",
           "load", "format_table", "write_site"]
