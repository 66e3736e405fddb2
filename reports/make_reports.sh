#!/usr/bin/env bash
# Regenerates the committed reports from one run directory of `linkbench run`.
#
#   reports/make_reports.sh RUN_DIR [OUT_DIR]      # OUT_DIR defaults to reports/cpu
#
# Writes OUT_DIR/table1.md, table2.md, a CSV of each table, links_per_second.png, stages.png
# and index.html (`linkbench report RUN_DIR --site OUT_DIR`); each file's header gives the run's
# date, machine, versions and exact command from its manifest. Fails if a PNG is over 150 KB.
# Set LINKBENCH to the command to use (default: linkbench on PATH).
set -euo pipefail

usage="usage: $0 RUN_DIR [OUT_DIR]"
run_dir=${1:?$usage}
out_dir=${2:-$(dirname "$0")/cpu}
linkbench=${LINKBENCH:-linkbench}

if [[ ! -f "$run_dir/manifest.json" ]]; then
    echo "$0: $run_dir: no manifest.json; expected a run directory of 'linkbench run'" >&2
    exit 2
fi
"$linkbench" report "$run_dir" --site "$out_dir"
for png in "$out_dir"/*.png; do
    size=$(stat -c %s "$png")
    if (( size > 150 * 1024 )); then
        echo "$0: $png is $size bytes, over the 150 KB limit" >&2
        exit 1
    fi
done
