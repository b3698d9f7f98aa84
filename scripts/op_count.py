#!/usr/bin/env python
"""Count the tensor operations of the hot paths; prints one JSON object.

    python scripts/op_count.py [--frames 8] [--by function|line] [--top 0]

The trackers' small pools are dispatch-bound: each tensor operation costs a few microseconds of
overhead whatever its size, so the number of operations is what their speed follows. Unlike a
timing it is the same on every machine and every run, so a change that removes operations can be
ranked without the paired runs a shared machine needs. Counted (every ATen operation dispatched,
views included, through a ``TorchDispatchMode``):

  cost_B7, edge_cost_B7   one evaluation of the full and the edge-only cost, B = 7 hypotheses of
                          the human model on the benchmark's rendered 640x480 frame (bench.py)
  linearize_B7            one linearisation for the optimiser (cost, g and H), the same pool
  arm_frame, body_frame   one tracked frame of the arm (k = 3) and body (k = 7) experiments, the
                          mean over frames 1..F (the first frame's initialisation left out)

``--top N`` also lists the N functions (or source lines, ``--by line``) of torchtrack with the most
operations per tracked arm frame.
"""
from __future__ import annotations

import argparse
import collections
import json
import sys
import tempfile
from pathlib import Path

import torch
from torch.utils._python_dispatch import TorchDispatchMode

sys.path.insert(0, str(Path(__file__).resolve().parent))


class OpCounter(TorchDispatchMode):
    """Counts dispatched ATen operations, and attributes each to the innermost torchtrack frame."""

    def __init__(self, by: str = "function"):
        super().__init__()
        self.n = 0
        self.by = by
        self.where = collections.Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.n += 1
        f = sys._getframe(1)
        while f is not None:
            name = f.f_code.co_filename
            if "/torchtrack/" in name:
                loc = f.f_code.co_name if self.by == "function" else str(f.f_lineno)
                self.where[name.split("/torchtrack/")[-1] + ":" + loc] += 1
                break
            f = f.f_back
        return func(*args, **(kwargs or {}))


def count_cost() -> dict:
    from bench import _rendered_pair

    from torchtrack import BodyModel
    from torchtrack.cost import Objective
    from torchtrack.image import FeatureConfig, compute_features
    from torchtrack.optim import BodyProblem
    cam, prev, img, xp, x = _rendered_pair()
    f = compute_features(img, prev, FeatureConfig())
    m = BodyModel("human")
    obj = Objective(m, cam, f, x_prev=xp[None])
    g = torch.Generator().manual_seed(0)
    X = x.expand(7, -1).clone()
    X[:, m.layout.mask("joint")] += 0.05 * torch.randn(7, int(m.layout.mask("joint").sum()), generator=g)
    X = m.layout.clamp(X)
    free = m.layout.mask("x_a")
    problem = BodyProblem(obj)
    out = {}
    with torch.inference_mode():                    # as the trackers run it
        for name, fn in (("cost_B7", lambda: obj(X)), ("edge_cost_B7", lambda: obj.edge_cost(X)),
                         ("linearize_B7", lambda: problem.linearize(X, free))):
            fn()                                    # caches made once (surfaces, column plans)
            c = OpCounter()
            with c:
                fn()
            out[name] = c.n
    return out


def count_frames(frames: int, by: str) -> tuple[dict, collections.Counter]:
    import torchtrack.track.hypotheses as hyp
    from torchtrack.data.experiments import make_sequence
    from torchtrack.track.run import track_sequence
    out, arm_where = {}, collections.Counter()
    step = hyp.MultipleHypothesisTracker.step
    with tempfile.TemporaryDirectory() as d:
        for which, model in (("arm", "arm"), ("body", "human")):
            seq = make_sequence(which, f"{d}/{which}", frames=frames)
            c = OpCounter(by)

            def counted(self, *a, _c=c, **k):
                with _c:
                    return step(self, *a, **k)
            hyp.MultipleHypothesisTracker.step = counted
            try:
                res = track_sequence(seq, model=model, progress=False, pipeline=False)
            finally:
                hyp.MultipleHypothesisTracker.step = step
            n = len(res["time_per_frame"]) - 1
            out[f"{which}_frame"] = round(c.n / n)
            if which == "arm":
                arm_where = collections.Counter({k: round(v / n) for k, v in c.where.items()})
    return out, arm_where


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=8, help="frames of each tracked sequence (default 8)")
    ap.add_argument("--by", choices=("function", "line"), default="function")
    ap.add_argument("--top", type=int, default=0, help="also list the N places with most operations per arm frame")
    args = ap.parse_args()
    if args.frames < 2:
        sys.exit("op_count.py: --frames must be at least 2 (the first frame is the initialisation)")
    out = {"torch": torch.__version__, "operations": count_cost()}
    frames, where = count_frames(args.frames, args.by)
    out["operations"].update(frames)
    if args.top:
        out["arm_frame_top"] = dict(where.most_common(args.top))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
