"""Retargeting error of every BVH clip under a mocap folder: one JSON line per clip.

    python scripts/retarget_check.py [--mocap ../shared/data/mocap] [--frames 30]

Per clip: skeleton family, unit, mean and per-joint distance (cm) from the model's points to the
mocap joints over the first N output frames (step: file rate / 30; CMU clips start at frame 4),
and the time per frame.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from torchtrack.mocap.bvh import read_bvh  # noqa: E402
from torchtrack.mocap.retarget import retarget, skeleton_targets, to_world  # noqa: E402
from torchtrack.model import BodyModel  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mocap", default=str(Path(__file__).resolve().parents[2] / "shared" / "data" / "mocap"))
    ap.add_argument("--frames", type=int, default=30)
    a = ap.parse_args()
    model = BodyModel("human", dtype=torch.float64)
    for f in sorted(Path(a.mocap).rglob("*.bvh")):
        m = read_bvh(f)
        P, fam = skeleton_targets(m)
        w = to_world(P, fam)
        step = max(1, round(m.fps / 30))
        start = 4 if fam.startswith("cmu") else 0
        W = w.joints[start::step][:a.frames]
        t = time.perf_counter()
        r = retarget(model, W)
        dt = (time.perf_counter() - t) / len(W)
        e = r.error * 100
        print(json.dumps({"clip": str(f.relative_to(a.mocap)), "family": fam, "unit": w.unit, "up": w.up,
                          "frames": len(W), "mean_cm": round(float(e.mean()), 3), "max_cm": round(float(e.max()), 3),
                          "per_joint_cm": {n: round(float(v), 2) for n, v in zip(model.joint_names, e.mean(0))},
                          "seconds_per_frame": round(dt, 4)}))


if __name__ == "__main__":
    main()
