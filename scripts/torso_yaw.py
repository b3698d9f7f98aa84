#!/usr/bin/env python
"""Does the tracked torso turn with the body? The yaw of the shoulder line and of the hip line,
tracked against the truth, frame by frame; prints one JSON object.

    python scripts/torso_yaw.py RESULT.json SEQ/gt.json [--every 3]

Yaw is the angle of the left-minus-right joint line in the camera's x–z plane (degrees; both results
are in camera coordinates). ``lag`` is tracked minus truth: a shoulder lag that grows while the hip
lag stays small is a torso that does not turn with the pelvis (session 21: the body experiment's
draw lags by 12.5° on average and up to 19.7° at its shoulders, 5.5° at its hips). Also prints the
projected shoulder span (px) tracked and true, the image evidence of that turn.
"""
import argparse
import json
import sys

import numpy as np


def _yaw(j3, a, b):
    d = j3[:, a] - j3[:, b]
    return np.degrees(np.arctan2(d[:, 2], d[:, 0]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("result")
    ap.add_argument("gt")
    ap.add_argument("--every", type=int, default=1, help="print every n-th frame (the means use all)")
    args = ap.parse_args()
    try:
        r, g = json.load(open(args.result)), json.load(open(args.gt))
        names = r["joints"]
        idx = [g["joints"].index(n) for n in names]
        T = len(r["joints3d"])
        A3, G3 = np.asarray(r["joints3d"], float), np.asarray(g["joints3d"], float)[:T][:, idx]
        A2, G2 = np.asarray(r["joints2d"], float), np.asarray(g["joints2d"], float)[:T][:, idx]
        ls, rs, lh, rh = (names.index(n) for n in ("l_shoulder", "r_shoulder", "l_hip", "r_hip"))
    except (OSError, ValueError, KeyError) as e:
        sys.exit(f"torso_yaw: {e}")
    sh_t, sh_g = _yaw(A3, ls, rs), _yaw(G3, ls, rs)
    hp_t, hp_g = _yaw(A3, lh, rh), _yaw(G3, lh, rh)
    span_t = np.linalg.norm(A2[:, ls] - A2[:, rs], axis=-1)
    span_g = np.linalg.norm(G2[:, ls] - G2[:, rs], axis=-1)
    wrap = lambda a: (a + 180.0) % 360.0 - 180.0          # noqa: E731
    sh_lag, hp_lag = wrap(sh_t - sh_g), wrap(hp_t - hp_g)
    rows = [{"frame": t, "shoulder_yaw": [round(float(sh_t[t]), 1), round(float(sh_g[t]), 1)],
             "hip_yaw": [round(float(hp_t[t]), 1), round(float(hp_g[t]), 1)],
             "shoulder_lag": round(float(sh_lag[t]), 1), "hip_lag": round(float(hp_lag[t]), 1),
             "shoulder_span_px": [round(float(span_t[t]), 1), round(float(span_g[t]), 1)]}
            for t in range(0, T, max(args.every, 1))]
    print(json.dumps({"frames": rows,
                      "mean_abs_shoulder_lag": round(float(np.abs(sh_lag).mean()), 2),
                      "max_abs_shoulder_lag": round(float(np.abs(sh_lag).max()), 2),
                      "mean_abs_hip_lag": round(float(np.abs(hp_lag).mean()), 2),
                      "max_abs_hip_lag": round(float(np.abs(hp_lag).max()), 2)}))


if __name__ == "__main__":
    main()
