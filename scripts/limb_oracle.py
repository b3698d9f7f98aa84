#!/usr/bin/env python
"""Does the cost prefer the truth once the pool holds it? Prints one JSON object.

    python scripts/limb_oracle.py SEQ --frame T --side r|l --limb arm|leg [--after 3] [KEY=VALUE ...]

Tracks the sequence folder SEQ (with its ``gt.json``) with mht up to frame T; there, before the
optimiser, the pool's last row is replaced by its best-scored row with one limb (the shoulder and
elbow, or the hip and knee, columns alone) refitted by 2D inverse kinematics to the ground
truth's 2D joints of that limb (``ik.fit_joints_2d``), with that pose as its previous pose for the
flow term and no velocity carried into the next frame (its lineage starts there). For frames T to
T + ``--after`` it reports every optimised hypothesis's full cost and its terms (edge, back,
occluded, outside, prior; flow is the difference), its sample score (``MHTConfig``'s: edge-only
cost plus the silhouette's and chamfer's shares), the limb's mean 2D joint error (px) against the
truth, and which row each rule (least cost, least score) takes as the estimate. Session 28 used it
on the foreign raise (README, *Session 28*): the refitted arm stays on the image's arm and scores
best, but the full cost prefers the lost arm. KEY=VALUE pairs are ``track_sequence`` keywords
(VALUE a Python literal), e.g. ``estimate_by='score'``.
"""
import argparse
import ast
import json
import sys

import torch


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("seq", help="a sequence folder with gt.json (e.g. made by scripts/track_set.py)")
    ap.add_argument("--frame", type=int, required=True, help="the frame whose pool gets the refitted limb")
    ap.add_argument("--side", choices=("l", "r"), required=True)
    ap.add_argument("--limb", choices=("arm", "leg"), required=True)
    ap.add_argument("--after", type=int, default=3, help="frames reported after the injection's")
    ap.add_argument("kw", nargs="*", metavar="KEY=VALUE", help="track_sequence keywords")
    a = ap.parse_args()

    import torchtrack.track.hypotheses as H
    import torchtrack.track.run as R
    from torchtrack.cost import Objective
    from torchtrack.data.sequence import load_gt
    from torchtrack.errors import InputError
    from torchtrack.ik import fit_joints_2d
    try:
        kw = {k: ast.literal_eval(v) for k, v in (s.split("=", 1) for s in a.kw)}
        gt = load_gt(f"{a.seq}/gt.json")
    except (ValueError, SyntaxError) as e:
        sys.exit(f"limb_oracle: a KEY=VALUE pair is not a Python literal: {e}")
    except InputError as e:
        sys.exit(f"limb_oracle: {e}")
    chain = {"arm": ("shoulder", "elbow", "wrist"), "leg": ("hip", "knee", "ankle")}[a.limb]
    names = [f"{a.side}_{j}" for j in chain]
    T = a.frame
    state, report = {"t": 0}, []
    step0, carry0 = H.MultipleHypothesisTracker.step, R.carry

    def truth(t, dtype):
        return torch.as_tensor(gt.joints2d[t][[gt.joints.index(n) for n in names]], dtype=dtype)

    def limb_error(m, cam, x, t):
        uv, _ = cam.project(m.joints(x))
        ji = [m.joint_names.index(n) for n in names]
        return (uv[:, ji] - truth(t, uv.dtype)).norm(dim=-1).mean(-1)

    def step(self, pool, features, prev_pool=None, pool_score=None):
        t = state["t"]
        state["t"] += 1
        m = self.model
        if t == T:
            L = m.layout
            cols = torch.tensor([any(n.startswith(f"{a.side}_{j}_") for j in chain[:2]) for n in L.names])
            fit = fit_joints_2d(m, self.camera, truth(t, m.dtype)[None], names, x0=pool[:1].clone(), free=cols,
                                mirror=False, restarts=0, prior_weight=0.0)
            pool = torch.cat([pool[:-1], fit.x])
            if prev_pool is not None and prev_pool.shape[0] == pool.shape[0]:
                prev_pool = torch.cat([prev_pool[:-1], fit.x])
        r = step0(self, pool, features, prev_pool, pool_score)
        if T <= t <= T + a.after:
            o = Objective(m, self.camera, features, self.cost_cfg)
            ev = o.evaluate(r.x, edge_only=True)
            score = ev.cost.clone()
            for w, extra in ((self.cfg.silhouette, o.silhouette_of), (self.cfg.chamfer_score, o.chamfer_of)):
                v = extra(ev) if w > 0 else None
                if v is not None:
                    score = score + w * v
            rnd = lambda v: [round(float(c), 5) for c in v]  # noqa: E731
            report.append({"frame": t, "cost": rnd(r.cost), "terms": {k: rnd(v) for k, v in ev.terms.items()},
                           "score": rnd(score), "limb_error_px": [round(float(e), 1) for e in
                                                                  limb_error(m, self.camera, r.x, t)],
                           "least_cost": int(torch.argmin(r.cost)), "least_score": int(torch.argmin(score))})
        return r

    def carry(layout, result, start):
        nxt, prev, vel = carry0(layout, result, start)
        if state["t"] == T + 1:                  # the injected row's lineage carries no velocity
            par = result.extra["parent"]
            vel = torch.where((par == start.shape[0] - 1)[:, None], torch.zeros_like(vel), vel)
        return nxt, prev, vel

    H.MultipleHypothesisTracker.step, R.carry = step, carry
    try:
        R.track_sequence(a.seq, model="human", progress=False, frames=f"0:{T + a.after + 1}", **kw)
    except InputError as e:
        sys.exit(f"limb_oracle: {e}")
    finally:
        H.MultipleHypothesisTracker.step, R.carry = step0, carry0
    print(json.dumps({"seq": a.seq, "frame": T, "limb": f"{a.side} {a.limb}", "settings": kw, "frames": report}))


if __name__ == "__main__":
    main()
