#!/usr/bin/env bash
# The README's comparison: four sequences from real motion capture (walk, dance with turns,
# forward jump, arm wave), each method, 3 seeds, equal cost evaluations per frame, a budget sweep.
# Usage: bash scripts/compare_mocap.sh [OUT] [FRAMES]   (needs ../shared/data; ~40 min on 2 cores)
set -euo pipefail
OUT=${1:-out/compare}
FRAMES=${2:-40}
MOCAP=${MOCAP:-$(dirname "$0")/../../shared/data/mocap}
PY=${PY:-python}
mkdir -p "$OUT/seq"
$PY -m torchtrack synth --bvh "$MOCAP/cmu/daz_friendly/07_03.bvh" --out "$OUT/seq/walk_07_03" --frames "$FRAMES" --azimuth 60 --quiet
$PY -m torchtrack synth --bvh "$MOCAP/cmu/daz_friendly/05_15.bvh" --out "$OUT/seq/dance_05_15" --frames "$FRAMES" --azimuth 30 --quiet
$PY -m torchtrack synth --bvh "$MOCAP/cmu/daz_friendly/13_32.bvh" --out "$OUT/seq/jump_13_32" --frames "$FRAMES" --azimuth 90 --quiet
$PY -m torchtrack synth --bvh "$MOCAP/fair_animated_drawings/wave_hello.bvh" --out "$OUT/seq/wave_fair" --frames "$FRAMES" --start 200 --azimuth 20 --quiet
$PY -m torchtrack compare "$OUT"/seq/* --methods mht,single,css,condensation,apf --seeds 3 \
    --budget evaluations --sweep 0.5,1,2 --out "$OUT/result" --quiet
