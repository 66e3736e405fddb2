#!/usr/bin/env bash
# Regenerates reports/quality/ on the canonical box: every configuration of bins x A_min x
# method x push-down at K = 0 (direct light) and K = 3, against Mitsuba 3 (512 spp, 128 x 128),
# with CPU times of the reference backend. About 4-5 minutes on 2 cores (the path-traced
# references are cached, so a second run skips them).
set -euo pipefail
cd "$(dirname "$0")/../.."
linkbench quality scenarios/scenes/cornell_box.yaml \
    --method ar,iv --bins 64,256 --amin 1/16,1/64,1/256,1/1024 --push-down 0,1 \
    --bounces 0,3 --samples 512 --size 128x128 --block 16 --backend reference \
    --out reports/quality --force
