#!/usr/bin/env python
"""Overlay frames of tracked foreign-body sequences (README, "A body that is not its own").

    python scripts/foreign_figure.py DIR OUT.jpg [--clips punch_fb,walk_07_03_fb,...] [--frames 0,20,39]

DIR is a ``scripts/track_set.py --set foreign|foreign_high --keep`` output folder (DIR/seq/NAME, DIR/result/NAME.json).
Each row is one clip; each tile a frame with the tracked model drawn over it, the ground-truth
joints in green and the tracked joints in red, cropped around the body.
"""
import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np
import torch


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir")
    ap.add_argument("out")
    ap.add_argument("--clips", default="punch_fb,jump_13_32_fb,walk_07_03_fb,raise_fb")
    ap.add_argument("--frames", default="0,13,26,39")
    ap.add_argument("--size", type=int, default=220, help="tile side (px)")
    args = ap.parse_args()
    from torchtrack import BodyModel, Camera
    from torchtrack.viz import draw_overlay, label
    d = Path(args.dir)
    rows = []
    for name in args.clips.split(","):
        seq, res_p = d / "seq" / name, d / "result" / f"{name}.json"
        if not res_p.is_file() or not (seq / "gt.json").is_file():
            sys.exit(f"foreign_figure: {res_p} or {seq / 'gt.json'} not found (run track_set.py --set foreign --keep)")
        res = json.loads(res_p.read_text())
        gt = json.loads((seq / "gt.json").read_text())
        m = BodyModel(res["model"])
        cam = Camera.load(seq / "camera.json").gravity_aligned()[0]
        G = np.asarray(gt["joints2d"])
        c = G.reshape(-1, 2)
        lo, hi = c.min(0), c.max(0)
        side = float((hi - lo).max()) * 1.15 + 20
        ctr = 0.5 * (lo + hi)
        tiles = []
        for t in (int(f) for f in args.frames.split(",")):
            t = min(t, len(res["frames"]) - 1)
            img = cv2.imread(str(seq / "frames" / f"{res['frames'][t]:06d}.png"))
            x = torch.tensor(res["parameters"]["values"][t], dtype=m.dtype)[None]
            o = draw_overlay(img, m, cam, x)
            for (u, v), col in [(p, (0, 255, 0)) for p in G[res["frames"][t]]] + \
                               [(p, (0, 0, 255)) for p in res["joints2d"][t]]:
                cv2.circle(o, (int(round(u)), int(round(v))), 3, col, -1)
            x0, y0 = (ctr - side / 2).round().astype(int)
            s = int(round(side))
            pad = cv2.copyMakeBorder(o, s, s, s, s, cv2.BORDER_CONSTANT, value=(0, 0, 0))
            crop = pad[y0 + s:y0 + 2 * s, x0 + s:x0 + 2 * s]
            tile = cv2.resize(crop, (args.size, args.size), interpolation=cv2.INTER_AREA)
            short = name.removesuffix("_fbh").removesuffix("_fb")
            tiles.append(label(tile, f"{short} t={res['frames'][t]}"))
        rows.append(np.concatenate(tiles, 1))
    cv2.imwrite(args.out, np.concatenate(rows, 0))
    print(json.dumps({"out": args.out, "clips": args.clips.split(",")}))


if __name__ == "__main__":
    main()
