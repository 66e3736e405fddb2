#!/usr/bin/env bash
# Table 1 and Table 2 for every GPU backend in one run on one card, then the reports.
#
#   reports/gpu/run.sh OUT_DIR
#
# Writes OUT_DIR/card.txt (nvidia-smi), OUT_DIR/table1-gpu/ (the run directory) and
# OUT_DIR/site/ (tables as Markdown and CSV, plots, index.html). Needs the backends' packages
# (warp-lang, torch with CUDA, pyopencl with the NVIDIA platform) importable.
set -euo pipefail
out=${1:?usage: $0 OUT_DIR}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm,clocks.max.mem \
    --format=csv > "$out/card.txt" 2>&1 || echo "nvidia-smi unavailable" > "$out/card.txt"
python -m framework backends | tee "$out/backends.txt"
python -m framework run scenarios/table1.yaml --device gpu --out "$out/table1-gpu" || true
python -m framework report "$out/table1-gpu" --site "$out/site"
python -m framework report "$out/table1-gpu" --table 1
python -m framework report "$out/table1-gpu" --table 2
