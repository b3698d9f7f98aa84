#!/usr/bin/env python
"""Track one sequence with two settings and compare, frame by frame, the least cost the pool
reached with the 2D joint error: does the setting that finds lower costs track better? (Where it
finds lower costs and tracks worse, the cost's minima are off the truth: a loss of the cost, not
of the search.) Prints one JSON object.

    python scripts/cost_vs_error.py SEQ [--model human] [--a K=V ...] [--b K=V ...]

    e.g. python scripts/cost_vs_error.py DIR/seq/body6 --b 'trial_scales=(1.0,0.5)'

``--a`` / ``--b``: ``track_sequence`` keywords (values are Python literals) of the two runs; SEQ
must hold gt.json.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

from kwargs_cli import parse_kw


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("seq", type=Path)
    ap.add_argument("--model", default="human")
    ap.add_argument("--a", action="append", default=[], metavar="K=V")
    ap.add_argument("--b", action="append", default=[], metavar="K=V")
    args = ap.parse_args()
    if not (args.seq / "gt.json").is_file():
        sys.exit(f"cost_vs_error: {args.seq / 'gt.json'} not found")
    from torchtrack.data.sequence import load_gt
    from torchtrack.eval.metrics import evaluate
    from torchtrack.track.run import track_sequence
    gt = load_gt(args.seq / "gt.json")
    runs = {}
    for name, kw in (("a", parse_kw(args.a, "cost_vs_error", "--a")), ("b", parse_kw(args.b, "cost_vs_error", "--b"))):
        r = track_sequence(args.seq, model=args.model, progress=False, **kw)
        e = evaluate(r, gt)
        runs[name] = {"settings": kw, "mpjpe_mm": e["mpjpe_mm"], "error_2d_px": e["error_2d_px"],
                      "best_cost": [round(min(h["cost"]), 6) for h in r["hypotheses"]],
                      "frame_error_px": e["per_frame"]["error_2d_px"]}
    a, b = runs["a"], runs["b"]
    dc = np.array(b["best_cost"]) - np.array(a["best_cost"])
    de = np.array(b["frame_error_px"]) - np.array(a["frame_error_px"])
    later = slice(1, None)                                     # frame 0 is the initialisation's
    print(json.dumps({"a": a, "b": b, "b_lower_cost_frames": int((dc[later] < 0).sum()),
                      "b_lower_cost_and_higher_error_frames": int(((dc[later] < 0) & (de[later] > 0)).sum()),
                      "frames": len(dc) - 1, "cost_b_minus_a": dc.round(5).tolist(),
                      "error_b_minus_a_px": de.round(3).tolist()}))


if __name__ == "__main__":
    main()
