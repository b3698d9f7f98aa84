#!/usr/bin/env python
"""Time this checkout's hot paths against another checkout's, interleaved in one process; prints JSON.

    python scripts/paired_bench.py --base DIR [--repeats 40] [--threads 1] [--only arm,body,pool,optim]
                                   [--keep-memory on|off]

On a shared machine whose speed swings by a factor of two within minutes, two benchmark runs a
minute apart rank nothing. Here both versions run in the same process, call by call in
alternating order, on the same inputs, so that a swing hits both alike: the median of the per-call
ratios new / base is what ranks the code (below 1: this checkout is faster).

``--base DIR``: the root of another torchtrack checkout (e.g. ``git worktree add /tmp/base HEAD~3``);
its package is imported as ``torchtrack_base`` through a symbolic link in a temporary folder.

Measured, each on the same inputs for both versions (in inference mode, as the trackers run):
  arm   the arm experiment's frame 2: one linearisation (cost, g and H) of 6 rows (the tracker's
        3 hypotheses × 2 trial steps) and one edge-only cost of 9 samples
  body  the body experiment's frame 2: one linearisation of 7 hypotheses and one edge-only cost
  pool  the benchmark's rendered frame (bench.py): one full cost of B = 1000 hypotheses
  optim the same frame: one optimisation of B = 7 hypotheses, exactly 10 iterations (bench.py's
        optimiser benchmark)
"""
from __future__ import annotations

import argparse
import importlib
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def _import_base(base: Path, tmp: str):
    pkg = base / "torchtrack"
    if not (pkg / "__init__.py").is_file():
        sys.exit(f"paired_bench.py: --base {base}: no torchtrack package there ({pkg}/__init__.py missing)")
    link = Path(tmp) / "torchtrack_base"
    link.symlink_to(pkg.resolve(), target_is_directory=True)
    sys.path.insert(0, tmp)
    return importlib.import_module("torchtrack_base")


def _tracked_inputs(which: str, d: str):
    """A sequence of the experiment ``which``, its frames 1 and 2 and the tracker's frame-1 pool."""
    import cv2

    from torchtrack.data.experiments import make_sequence
    from torchtrack.track.run import track_sequence
    model = "arm" if which == "arm" else "human"
    seq = Path(make_sequence(which, f"{d}/{which}", frames=3))
    res = track_sequence(seq, model=model, progress=False, frames="0:2", pipeline=False)
    pool = torch.tensor(res["hypotheses"][1]["x"], dtype=torch.float32)             # (k, D) frame 1's pool
    frames = sorted((seq / "frames").iterdir())
    return model, seq / "camera.json", cv2.imread(str(frames[1])), cv2.imread(str(frames[2])), pool


def _calls(pkg, model_name, camera_json, prev, img, pool, flow_preset):
    """linearize and edge-cost closures of package ``pkg`` on the same inputs."""
    image = importlib.import_module(pkg.__name__ + ".image")
    cost = importlib.import_module(pkg.__name__ + ".cost")
    optim = importlib.import_module(pkg.__name__ + ".optim")
    m = pkg.BodyModel(model_name)
    cam = pkg.Camera.load(camera_json)
    f = image.compute_features(img, prev, image.FeatureConfig(flow_preset=flow_preset))
    obj = cost.Objective(m, cam, f, x_prev=pool)
    free = m.layout.mask("x_a")
    g = torch.Generator().manual_seed(0)
    joint = m.layout.mask("joint").to(pool.dtype)
    rows = 6 if model_name == "arm" else pool.shape[0]
    x = pool.repeat(rows // pool.shape[0] + 1, 1)[:rows]
    x = m.layout.clamp(x + 0.02 * torch.randn(x.shape, generator=g) * joint)
    parents = torch.arange(rows) % pool.shape[0]
    samples = m.layout.clamp(pool.repeat(3, 1) + 0.05 * torch.randn(3 * pool.shape[0], pool.shape[1], generator=g) * joint)
    problem = optim.BodyProblem(obj)
    return {"linearize": lambda: problem.linearize(x, free, rows=parents),
            "edge_cost": lambda: obj.edge_cost(samples)}


def _bench_frame(pkg, B: int):
    """Package ``pkg``'s human model, an objective on bench.py's rendered frame and B hypotheses
    around its pose (the joints moved by 0.05 rad noise, as bench.py's)."""
    from bench import _rendered_pair
    image = importlib.import_module(pkg.__name__ + ".image")
    cost = importlib.import_module(pkg.__name__ + ".cost")
    cam0, prev, img, xp, x = _rendered_pair()
    cam = pkg.Camera(cam0.K, cam0.R, cam0.t, cam0.width, cam0.height)
    m = pkg.BodyModel("human")
    obj = cost.Objective(m, cam, image.compute_features(img, prev, image.FeatureConfig()), x_prev=xp[None])
    g = torch.Generator().manual_seed(0)
    joint = m.layout.mask("joint")
    X = x.expand(B, -1).clone()
    X[:, joint] += 0.05 * torch.randn(B, int(joint.sum()), generator=g)
    return m, obj, m.layout.clamp(X)


def _pool_calls(pkg, B=1000):
    _, obj, X = _bench_frame(pkg, B)
    return {f"cost_B{B}": lambda: obj(X)}


def _optim_calls(pkg):
    optim = importlib.import_module(pkg.__name__ + ".optim")
    m, obj, X = _bench_frame(pkg, 7)
    L = m.layout
    lo, hi, W = (t.float() for t in (L.lower, L.upper, L.metric()))
    opts = optim.OptimOptions(max_iter=10, gtol=0, xtol=0, ftol=0)
    free = L.mask("x_a")                           # made here, outside the timed inference mode
    return {"optimise_B7_10_iterations": lambda: optim.minimize(optim.BodyProblem(obj), X, lo, hi, W, free, opts)}


def _paired(calls: dict, repeats: int) -> dict:
    """Median ms of each version and the median of the per-call ratios new / base."""
    out = {}
    with torch.inference_mode():
        for name in calls["new"]:
            fn = {v: calls[v][name] for v in ("new", "base")}
            for v in fn:
                fn[v]()                                         # caches made once
            ts = {"new": [], "base": []}
            for r in range(repeats):
                for v in (("new", "base") if r % 2 else ("base", "new")):
                    t = time.perf_counter()
                    fn[v]()
                    ts[v].append(time.perf_counter() - t)
            ratio = [a / b for a, b in zip(ts["new"], ts["base"])]
            out[name] = {"new_ms": round(1e3 * statistics.median(ts["new"]), 2),
                         "base_ms": round(1e3 * statistics.median(ts["base"]), 2),
                         "median_ratio": round(statistics.median(ratio), 3)}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, type=Path, help="root of the other torchtrack checkout")
    ap.add_argument("--repeats", type=int, default=40)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (the trackers' small pools run on 1)")
    ap.add_argument("--only", default="arm,body,pool,optim")
    ap.add_argument("--keep-memory", choices=("on", "off"), default="on",
                    help="keep freed memory mapped (torchtrack.memory), as the torchtrack command and bench.py do "
                         "(default on; both versions share the process's allocator either way)")
    args = ap.parse_args()
    parts = [p for p in args.only.split(",") if p]
    bad = [p for p in parts if p not in ("arm", "body", "pool", "optim")]
    if bad:
        sys.exit(f"paired_bench.py: --only: unknown part {bad[0]!r} (known: arm, body, pool, optim)")
    if args.repeats < 1:
        sys.exit(f"paired_bench.py: --repeats must be at least 1, got {args.repeats}")
    torch.set_num_threads(args.threads)
    import torchtrack
    from torchtrack.memory import keep_freed_memory
    kept = keep_freed_memory(args.keep_memory == "on") and args.keep_memory == "on"
    out = {"torch": torch.__version__, "threads": args.threads, "repeats": args.repeats, "base": str(args.base),
           "keep_memory": bool(kept)}
    with tempfile.TemporaryDirectory() as d:
        base = _import_base(args.base, d)
        pkgs = {"new": torchtrack, "base": base}
        for part in parts:
            if part in ("pool", "optim"):
                make = _pool_calls if part == "pool" else _optim_calls
                calls = {v: make(p) for v, p in pkgs.items()}
                out.update(_paired(calls, max(3, args.repeats // (8 if part == "pool" else 4))))
                continue
            inputs = _tracked_inputs(part, d)
            preset = "ultrafast" if part == "arm" else "medium"
            calls = {v: _calls(p, *inputs, flow_preset=preset) for v, p in pkgs.items()}
            out.update({f"{part}_{k}": v for k, v in _paired(calls, args.repeats).items()})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
