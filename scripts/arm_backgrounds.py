#!/usr/bin/env python
"""The arm experiment over other real backgrounds, tracked at two flow σ's; prints one line per run
and the means (session 15's check of ``run.FLOW_SIGMA_DEFAULTS`` on backgrounds it was not chosen on).

    python scripts/arm_backgrounds.py --out DIR [--data ../shared/data] [--sigmas 3,9] [--seeds 0,1]
                                      [--set-kw trial_scales='(1.0,)' ...]

``--set-kw``: further ``track_sequence`` keywords (values are Python literals), e.g. to compare a
default with the setting it replaced (session 19: the optimiser's trial steps).
"""
import argparse
import json
from pathlib import Path

import numpy as np
from kwargs_cli import parse_kw

from torchtrack.data.experiments import make_sequence
from torchtrack.data.sequence import load_gt
from torchtrack.data.synth import load_background
from torchtrack.eval.metrics import evaluate
from torchtrack.track.run import track_sequence

BACKGROUNDS = ("polyhaven_st_fagans_interior_1k_ldr_preview.jpg", "skimage_gravel.png",
               "polyhaven_lebombo_1k_ldr_preview.jpg")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="folder for the sequences (made once, reused)")
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared" / "data"))
    ap.add_argument("--sigmas", default="3,9")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--set-kw", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    kw = parse_kw(args.set_kw, "arm_backgrounds", "--set-kw")
    sigmas = [float(v) for v in args.sigmas.split(",")]
    seeds = [int(v) for v in args.seeds.split(",")]
    rows = []
    for bg in BACKGROUNDS:
        path = Path(args.data) / "backgrounds" / bg
        if not path.is_file():
            raise SystemExit(f"arm_backgrounds: {path} not found (--data: the shared data folder)")
        for seed in seeds:
            seq = Path(args.out) / f"{path.stem}_{seed}"
            if not (seq / "gt.json").is_file():
                make_sequence("arm", seq, background=load_background(path, 640, 480), seed=seed)
            gt = load_gt(seq / "gt.json")
            for s in sigmas:
                ev = evaluate(track_sequence(seq, model="arm", progress=False, sigma_flow=s, seed=seed, **kw), gt)
                row = {"background": path.stem, "seed": seed, "sigma_flow": s,
                       **{k: ev[k] for k in ("mpjpe_mm", "error_2d_px", "frames_under_5px")}}
                rows.append(row)
                print(json.dumps(row), flush=True)
    means = {str(s): {k: round(float(np.mean([r[k] for r in rows if r["sigma_flow"] == s])), 3)
                      for k in ("mpjpe_mm", "error_2d_px", "frames_under_5px")} for s in sigmas}
    print(json.dumps({"means": means}))


if __name__ == "__main__":
    main()
