#!/usr/bin/env bash
# Regenerates a committed report site from one run directory of `linkbench run`, and from the
# results directories of `linkbench animate` for its frame-rate chart.
#
#   reports/make_reports.sh RUN_DIR [OUT_DIR [FRAMES_DIR ...]]   # OUT_DIR defaults to reports/cpu
#
# Writes OUT_DIR/table1.md, table2.md, a CSV of each table, links_per_second.png, stages.png
# and index.html (`linkbench report RUN_DIR --site OUT_DIR`); each file's header gives the run's
# date, machine, versions and exact command from its manifest. The sites share one compressed
# plotly.js, reports/plotly.gz.js, instead of 4.8 MB inline in each index.html. Fails if a PNG
# is over 150 KB. Set LINKBENCH to the command to use (default: linkbench on PATH), and
# QUALITY_CSV to a quality.csv of `linkbench quality` to set its errors against the run's times.
set -euo pipefail

usage="usage: $0 RUN_DIR [OUT_DIR [FRAMES_DIR ...]]"
run_dir=${1:?$usage}
here=$(dirname "$0")
out_dir=${2:-$here/cpu}
shift $(( $# < 2 ? $# : 2 ))
linkbench=${LINKBENCH:-linkbench}

if [[ ! -f "$run_dir/manifest.json" ]]; then
    echo "$0: $run_dir: no manifest.json; expected a run directory of 'linkbench run'" >&2
    exit 2
fi
frames=()
for directory in "$@"; do frames+=(--frames "$directory"); done
quality=()
if [[ -n "${QUALITY_CSV:-}" ]]; then quality=(--quality "$QUALITY_CSV"); fi
"$linkbench" report "$run_dir" --site "$out_dir" --plotly-js "$here/plotly.gz.js" "${frames[@]}" \
    "${quality[@]}"
for png in "$out_dir"/links_per_second.png "$out_dir"/stages.png; do
    size=$(stat -c %s "$png")
    if (( size > 150 * 1024 )); then
        echo "$0: $png is $size bytes, over the 150 KB limit" >&2
        exit 1
    fi
done
