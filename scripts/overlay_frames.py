#!/usr/bin/env python
"""Tile chosen frames of a video into one image (for the README's overlay figures).

    python scripts/overlay_frames.py VIDEO OUT.jpg [--frames 0,10,20,30] [--scale 0.5] [--cols 2]
                                     [--crop x0,y0,x1,y1]
"""
import argparse

import cv2
import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("video")
    ap.add_argument("out")
    ap.add_argument("--frames", default="0,10,20,30")
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--cols", type=int, default=2)
    ap.add_argument("--crop", help="x0,y0,x1,y1 in the video's pixels, before scaling")
    args = ap.parse_args()
    want = [int(f) for f in args.frames.split(",")]
    cap = cv2.VideoCapture(args.video)
    got, i = {}, 0
    while len(got) < len(want):
        ok, img = cap.read()
        if not ok:
            break
        if i in want:
            if args.crop:
                x0, y0, x1, y1 = (int(v) for v in args.crop.split(","))
                img = img[y0:y1, x0:x1]
            got[i] = cv2.resize(img, None, fx=args.scale, fy=args.scale, interpolation=cv2.INTER_AREA)
        i += 1
    if not got:
        raise SystemExit(f"{args.video}: no frames read")
    imgs = [got[k] for k in want if k in got]
    h, w = imgs[0].shape[:2]
    rows = -(-len(imgs) // args.cols)
    sheet = np.zeros((rows * h, args.cols * w, 3), np.uint8)
    for k, im in enumerate(imgs):
        r, c = divmod(k, args.cols)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = im
    cv2.imwrite(args.out, sheet)


if __name__ == "__main__":
    main()
