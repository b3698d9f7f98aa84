#!/usr/bin/env bash
# Regenerate the README's figures (run from the repository root with the package installed).
# Uses a real background photograph from ../shared/data when it is there, else procedural clutter.
set -euo pipefail
data=../shared/data/backgrounds
opt=(); opt2=()
[ -f "$data/polyhaven_lebombo_1k_ldr_preview.jpg" ] && opt=(--background "$data/polyhaven_lebombo_1k_ldr_preview.jpg")
[ -f "$data/skimage_coffee.png" ] && opt2=(--background "$data/skimage_coffee.png")
tmp=$(mktemp -d)
torchtrack render --model human --out "$tmp/human" --width 320 --height 240 "${opt[@]}" --image scripts/figures/render_human.jpg
torchtrack render --model arm --out "$tmp/arm" --width 320 --height 240 "${opt[@]}" --image scripts/figures/render_arm.jpg
# two frames of a moving body over a cluttered photograph: descriptors (Fig. 2) and cost slices (Figs. 5-6)
torchtrack render --poses scripts/figures/poses_pair.json --out "$tmp/pair" "${opt2[@]}" --image "$tmp/pair.png"
torchtrack features "$tmp/pair" --frame 1 --out "$tmp/features"
python - "$tmp/features/figure2.png" scripts/figures/figure2.jpg <<'PY'
import sys, cv2
img = cv2.imread(sys.argv[1]); cv2.imwrite(sys.argv[2], cv2.resize(img, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA))
PY
torchtrack cost-slice "$tmp/pair" --frame 1 --param l_elbow_flex,r_shoulder_abd,l_hip_flex,root_yaw --range 20 --out scripts/figures/cost_slice.png > /dev/null
torchtrack cost-slice "$tmp/pair" --frame 1 --param root_tx,root_tz --range 20 --out scripts/figures/cost_slice_translation.png > /dev/null
rm -rf "$tmp"
# the full-body and arm experiments (§6): overlay frames of the multiple-hypothesis tracker
tmp=$(mktemp -d)
torchtrack experiment body --out "$tmp/body" --methods mht --quiet > /dev/null
python scripts/overlay_frames.py "$tmp/body/overlay_mht.mp4" scripts/figures/track_body.jpg --frames 0,13,26,39
torchtrack experiment arm --out "$tmp/arm" --methods mht --quiet > /dev/null
python scripts/overlay_frames.py "$tmp/arm/overlay_mht.mp4" scripts/figures/track_arm.jpg --frames 0,15,30,45
rm -rf "$tmp"
# the real NTU clip, when ../shared/data is there (slow: 1920x1080)
ntu=../shared/data/video/ntu_drink
if [ -d "$ntu" ]; then
  tmp=$(mktemp -d)
  torchtrack track "$ntu" --model arm --out "$tmp/arm.json" --overlay "$tmp/arm.mp4" --quiet > /dev/null
  python scripts/overlay_frames.py "$tmp/arm.mp4" scripts/figures/ntu_arm.jpg --frames 0,34,68,102 --crop 860,220,1240,760 --scale 0.6 --cols 4
  torchtrack track "$ntu" --out "$tmp/body.json" --overlay "$tmp/body.mp4" --quiet > /dev/null
  python scripts/overlay_frames.py "$tmp/body.mp4" scripts/figures/ntu_body.jpg --frames 0,34,68,102 --crop 860,220,1240,760 --scale 0.6 --cols 4
  rm -rf "$tmp"
fi
# bodies that are not the tracker's (synth --body skeleton), tracked from a level and a high camera
# (slow: about 15 min each on 2 cores)
if [ -d ../shared/data/mocap ]; then
  mkdir -p out/foreign
  python scripts/track_set.py --out out/foreign --set foreign --keep > out/foreign/summary.json
  python scripts/foreign_figure.py out/foreign scripts/figures/foreign_body.jpg
  python scripts/track_set.py --out out/foreign --set foreign_high --keep > out/foreign/summary_high.json
  python scripts/foreign_figure.py out/foreign scripts/figures/foreign_high.jpg --clips punch_fbh,kick_fbh,wave_fair_fbh,walk_07_03_fbh
fi
# the comparison on four motion-capture sequences (issue 6; slow: about 45 min on 2 cores)
if [ -d ../shared/data/mocap ]; then
  PY=python bash scripts/compare_mocap.sh out/compare 40
  python - out/compare <<'PY'
import sys, cv2, numpy as np
d = sys.argv[1]
cv2.imwrite("scripts/figures/compare_accuracy_vs_time.png", cv2.imread(f"{d}/result/accuracy_vs_time.png"))
tiles = [cv2.imread(f"{d}/result/{s}/error_over_time.png") for s in ("walk_07_03", "dance_05_15", "jump_13_32", "wave_fair")]
tiles = [cv2.resize(t[:t.shape[0] // 2], None, fx=0.75, fy=0.75, interpolation=cv2.INTER_AREA) for t in tiles]
cv2.imwrite("scripts/figures/compare_error_over_time.png",
            np.concatenate([np.concatenate(tiles[:2], 1), np.concatenate(tiles[2:], 1)], 0))
PY
fi
