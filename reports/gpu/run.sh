#!/usr/bin/env bash
# Table 1 and Table 2 for every GPU backend in one run on one card, then the reports.
#
#   reports/gpu/run.sh OUT_DIR [RUN_DIR]
#
# Runs `linkbench run scenarios/table1.yaml --device gpu` into RUN_DIR (default OUT_DIR/table1-gpu),
# resuming it if it exists, so a run cut short by a time limit continues where it stopped when the
# script is called again with the same RUN_DIR. Writes OUT_DIR/card.txt (nvidia-smi),
# OUT_DIR/backends.txt and OUT_DIR/site/ (tables as Markdown and CSV, plots, index.html).
# LINKBENCH_RUN_TIMEOUT (seconds) stops the sweep in time for the reports of what it finished.
# Needs the backends' packages (warp-lang, torch with CUDA, pyopencl with the NVIDIA platform).
set -euo pipefail
out=${1:?usage: $0 OUT_DIR [RUN_DIR]}
run_dir=${2:-$out/table1-gpu}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm,clocks.max.mem \
    --format=csv > "$out/card.txt" 2>&1 || echo "nvidia-smi unavailable" > "$out/card.txt"
python -m framework backends | tee "$out/backends.txt"
resume=()
[[ -f "$run_dir/manifest.json" ]] && resume=(--resume)
timeout "${LINKBENCH_RUN_TIMEOUT:-0}" python -m framework run scenarios/table1.yaml --device gpu \
    --out "$run_dir" "${resume[@]}" || echo "run: stopped (exit $?); call again to resume $run_dir"
python -m framework report "$run_dir" --site "$out/site"
python -m framework report "$run_dir" --table 1
python -m framework report "$run_dir" --table 2
