"""Offline choices of the estimate among the pool's lineages, on results kept by track_set.py.

    python scripts/track_set.py --out DIR --set S --keep
    python scripts/lineages.py DIR

result.json's ``hypotheses[t]["parent"]`` names, for every row of frame t's pool, the row of frame
t − 1 it descends from, so that every lineage can be followed back. This compares, per sequence
and on the set's mean (root-relative MPJPE mm, mean 2D joint error px, share of frames under
5 px), the tracker's own estimate (the least cost on each frame, Fig. 4) with estimates that look
ahead along the lineages, as an offline tracker could:

* ``final``: the lineage of the last frame's least-cost hypothesis, followed back to frame 0;
* ``sum``: the lineage of least summed cost over all frames;
* ``lagL``: on frame t, the ancestor of frame t + L's least-cost hypothesis (a fixed-lag
  smoother, L frames of delay); ``lagsumL``: of frame t + L's least summed cost.

Prints one line per sequence and one JSON object with the means.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

RULES = (("estimate", 0), ("final", 0), ("sum", 0), ("lag", 2), ("lag", 5), ("lag", 10), ("lagsum", 5))


def choices(H: list[dict], rule: str, lag: int = 0) -> list[int]:
    """The row chosen on each frame of ``H`` (result.json's ``hypotheses``) by ``rule``."""
    cost = [np.asarray(h["cost"], np.float64) for h in H]
    if rule == "estimate":
        return [int(np.argmin(c)) for c in cost]
    par = [None] + [np.asarray(h["parent"], np.int64) for h in H[1:]]
    summed = [cost[0]]
    for t in range(1, len(H)):
        summed.append(cost[t] + summed[t - 1][par[t]])

    def ancestor(t: int, i: int, t0: int) -> int:
        while t > t0:
            i, t = int(par[t][i]), t - 1
        return i

    T = len(H)
    if rule == "final":                          # what track --estimate lineage reports
        from torchtrack.track.hypotheses import lineage_rows
        return lineage_rows(cost, par)
    if rule == "sum":
        i = int(np.argmin(summed[-1]))
        return [ancestor(T - 1, i, t) for t in range(T)]
    key = summed if rule == "lagsum" else cost
    return [ancestor(min(T - 1, t + lag), int(np.argmin(key[min(T - 1, t + lag)])), t) for t in range(T)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", help="track_set.py's --out DIR, run with --keep")
    args = ap.parse_args()
    import torch

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from track_set import pool_mpjpe

    from torchtrack import BodyModel, Camera
    from torchtrack.data.sequence import load_gt
    d = Path(args.dir)
    files = sorted((d / "result").glob("*.json"))
    if not files:
        sys.exit(f"lineages: no results under {d / 'result'} (run track_set.py with --keep)")
    rows = {}
    for f in files:
        res = json.loads(f.read_text())
        H = res["hypotheses"]
        if len(H) < 2 or H[1].get("parent") is None:
            print(f"{f.stem}: no lineages (particle filters, css, or a result from before session 17)", file=sys.stderr)
            continue
        seq = d / "seq" / f.stem
        gt = load_gt(seq / "gt.json")
        m = BodyModel(res["model"])
        cam = Camera.load(seq / "camera.json").gravity_aligned()[0]        # the world track works in
        gi = [gt.joints.index(n) for n in m.joint_names]
        G2 = gt.joints2d[res["frames"]][:, gi]
        rows[f.stem] = {}
        for rule, lag in RULES:
            ch = choices(H, rule, lag)
            X = torch.tensor(np.stack([H[t]["x"][i] for t, i in enumerate(ch)]), dtype=m.dtype)
            e3 = float(np.mean([float(pool_mpjpe(m, cam, X[t:t + 1], gt, fr)[0]) for t, fr in enumerate(res["frames"])]))
            uv, _ = cam.project(m.joints(X))
            e2 = np.linalg.norm(uv.double().numpy() - G2, axis=-1).mean(1)
            rows[f.stem][f"{rule}{lag or ''}"] = (round(e3, 2), round(float(e2.mean()), 3), round(float((e2 < 5).mean()), 3))
        print(f"{f.stem:16s}", "  ".join(f"{k} {a:.1f}/{b:.2f}/{c:.2f}" for k, (a, b, c) in rows[f.stem].items()),
              file=sys.stderr, flush=True)
    if not rows:
        sys.exit("lineages: no result with lineages")
    keys = next(iter(rows.values())).keys()
    mean = {k: dict(zip(("mpjpe_mm", "error_2d_px", "frames_under_5px"),
                        np.round(np.mean([rows[n][k] for n in rows], 0), 3).tolist())) for k in keys}
    print(json.dumps({"dir": str(d), "sequences": len(rows), "mean": mean}))


if __name__ == "__main__":
    main()
