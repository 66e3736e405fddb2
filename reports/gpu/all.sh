#!/usr/bin/env bash
# Every GPU figure of the reports in one go, quickest first, so a time limit cuts the longest:
# the dynamic scene's frame rates (dynamic.sh), Figure 7 on Warp, then Table 1 and Table 2
# (run.sh, resumable).
#
#   reports/gpu/all.sh OUT_DIR [RUN_DIR]
#
# Writes OUT_DIR/dynamic/, OUT_DIR/figure7.png and .md, and run.sh's files in OUT_DIR.
set -uo pipefail
out=${1:?usage: $0 OUT_DIR [RUN_DIR]}
here=$(dirname "$0")
mkdir -p "$out/dynamic"
bash "$here/dynamic.sh" "$out/dynamic" 36 2>&1 | tee "$out/dynamic/log.txt"
timeout "${LINKBENCH_FIGURE7_TIMEOUT:-120}" python -m framework figure7 --backend warp \
    --device gpu --repeats 5 --out "$out/figure7.png" --report "$out/figure7.md" \
    || echo "figure7: failed or ran past its time limit (exit $?)"
bash "$here/run.sh" "$out" "${2:-$out/table1-gpu}" > "$out/log-table.txt" 2>&1
tail -n 40 "$out/log-table.txt"
