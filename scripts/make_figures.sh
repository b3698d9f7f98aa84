#!/usr/bin/env bash
# Regenerate the README's figures (run from the repository root with the package installed).
# Uses a real background photograph from ../shared/data when it is there, else procedural clutter.
set -euo pipefail
bg=../shared/data/backgrounds/polyhaven_lebombo_1k_ldr_preview.jpg
opt=()
[ -f "$bg" ] && opt=(--background "$bg")
tmp=$(mktemp -d)
torchtrack render --model human --out "$tmp/human" --width 320 --height 240 "${opt[@]}" --image scripts/figures/render_human.jpg
torchtrack render --model arm --out "$tmp/arm" --width 320 --height 240 "${opt[@]}" --image scripts/figures/render_arm.jpg
rm -rf "$tmp"
