#!/usr/bin/env python
"""Benchmarks of the hot operations; prints one JSON object (median milliseconds over repeats).

    python scripts/bench.py [--repeats 15] [--only model,render] [--threads 2] [--device cpu] [--compile]
                            [--keep-memory on|off]

Sections:
  model   forward pass (nodes, normals, joints) and forward + image Jacobian of x_a, human model,
          B = 7 and B = 1000 hypotheses (target: forward + J at B = 7 under 10 ms on 2 CPU cores)
  render  one 640x480 frame of the renderer (target: well under a second)
  cost    frame descriptors of one 640x480 frame with flow (target < 15 ms) and one evaluation
          of the full cost for B = 7 (target < 10 ms) and B = 1000 (target < 300 ms) hypotheses
  optim   one optimisation of B = 7 hypotheses on a rendered frame, 10 iterations (target < 150 ms)
  track   frames per second of `track` on the arm (k = 3; target >= 20) and body (k = 7, 640x480;
          target >= 3) experiments, excluding the first frame's initialisation
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import torch


def median_ms(fn, repeats: int, warmup: int = 3, sync=lambda: None) -> float:
    for _ in range(warmup):
        fn()
    sync()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        sync()
        ts.append(time.perf_counter() - t)
    return round(1e3 * statistics.median(ts), 3)


def perturbed_pool(model, B, seed=0):
    g = torch.Generator().manual_seed(seed)
    L = model.layout
    x = L.vector(batch=B, dtype=model.dtype)
    xa = L.mask("joint")
    noise = (torch.rand(B, L.dim, generator=g, dtype=torch.float64) - 0.5) * 0.4
    x = x + noise.to(model.dtype) * xa.to(model.dtype)
    return L.clamp(x).to(model.device)


def bench_model(args, sync):
    from torchtrack import BodyModel, Camera
    m = BodyModel("human", device=args.device)
    cam = Camera.default(640, 480, device=args.device)
    cols = m.layout.mask("x_a")
    out = {"nodes": m.n_nodes, "dof_x_a": int(cols.sum())}
    for B in (7, 1000):
        x = perturbed_pool(m, B)
        reps = args.repeats if B == 7 else max(3, args.repeats // 3)
        out[f"forward_B{B}_ms"] = median_ms(lambda: m(x), reps, sync=sync)
        out[f"forward_jacobian_B{B}_ms"] = median_ms(lambda: m.image_jacobian(x, cam, cols=cols), reps, sync=sync)
    return out


def bench_render(args, sync):
    from torchtrack import Camera
    from torchtrack.data.synth import Renderer, demo_poses
    r = Renderer("human", Camera.default(640, 480))
    _, poses = demo_poses(r.model.layout)
    i = iter(range(10**9))
    return {"render_640x480_ms": median_ms(lambda: r.render(poses[next(i) % len(poses)]),
                                           max(3, args.repeats // 3), sync=sync)}


def _rendered_pair(W=640, H=480):
    import math

    from torchtrack import Camera
    from torchtrack.data.synth import Renderer
    cam = Camera.default(W, H)
    r = Renderer("human", cam, seed=1)
    L = r.model.layout
    D = math.pi / 180
    x = L.vector({"root_tz": 4.0, "root_yaw": 20 * D, "l_elbow_flex": 45 * D, "r_shoulder_abd": 30 * D,
                  "l_hip_flex": 20 * D})
    xp = L.vector({"root_tz": 4.0, "root_yaw": 18 * D, "l_elbow_flex": 40 * D, "r_shoulder_abd": 27 * D,
                   "l_hip_flex": 17 * D})
    return cam, r.render(xp).image, r.render(x).image, xp, x


def bench_cost(args, sync):
    from torchtrack import BodyModel
    from torchtrack.cost import Objective
    from torchtrack.image import FeatureConfig, compute_features
    cam, prev, img, xp, x = _rendered_pair()
    out = {"descriptors_640x480_ms": median_ms(lambda: compute_features(img, prev, FeatureConfig(device=args.device)),
                                               args.repeats, sync=sync),
           "descriptors_no_flow_ms": median_ms(lambda: compute_features(img, None, FeatureConfig(device=args.device)),
                                               args.repeats, sync=sync)}
    f = compute_features(img, prev, FeatureConfig(device=args.device))
    m = BodyModel("human", device=args.device)
    obj = Objective(m, cam, f, x_prev=xp[None].to(args.device))
    g = torch.Generator().manual_seed(0)
    for B in (7, 1000):
        X = x.expand(B, -1).clone()
        X[:, m.layout.mask("joint")] += 0.05 * torch.randn(B, int(m.layout.mask("joint").sum()), generator=g)
        X = m.layout.clamp(X).to(args.device)
        reps = args.repeats if B == 7 else max(3, args.repeats // 5)
        out[f"cost_B{B}_ms"] = median_ms(lambda: obj(X), reps, sync=sync)
        out[f"edge_cost_B{B}_ms"] = median_ms(lambda: obj.edge_cost(X), reps, sync=sync)
        if B == 7:                              # as the trackers run it (track_sequence: inference mode)
            with torch.inference_mode():
                out["cost_B7_inference_mode_ms"] = median_ms(lambda: obj(X), reps, sync=sync)
                out["edge_cost_B7_inference_mode_ms"] = median_ms(lambda: obj.edge_cost(X), reps, sync=sync)
    return out


def bench_optim(args, sync):
    from torchtrack import BodyModel
    from torchtrack.cost import Objective
    from torchtrack.image import FeatureConfig, compute_features
    from torchtrack.optim import BodyProblem, OptimOptions, minimize
    cam, prev, img, xp, x = _rendered_pair()
    f = compute_features(img, prev, FeatureConfig(device=args.device))
    m = BodyModel("human", device=args.device)
    L = m.layout
    obj = Objective(m, cam, f, x_prev=xp[None].to(args.device))
    g = torch.Generator().manual_seed(0)
    X = x.expand(7, -1).clone()
    X[:, L.mask("joint")] += 0.05 * torch.randn(7, int(L.mask("joint").sum()), generator=g)
    X = L.clamp(X).to(args.device)
    lo, hi, W = (t.float().to(args.device) for t in (L.lower, L.upper, L.metric()))
    free = L.mask("x_a")
    opts = OptimOptions(max_iter=10, gtol=0, xtol=0, ftol=0)        # exactly 10 iterations
    run = lambda: minimize(BodyProblem(obj), X, lo, hi, W, free, opts)  # noqa: E731
    # the same with two trial steps per iteration (OptimOptions.trial_scales; an arm's default in track)
    opts2 = OptimOptions(max_iter=10, gtol=0, xtol=0, ftol=0, trial_scales=(1.0, 0.5))
    run2 = lambda: minimize(BodyProblem(obj), X, lo, hi, W, free, opts2)  # noqa: E731
    reps = max(3, args.repeats // 3)
    return {"optimise_B7_10_iterations_ms": median_ms(run, reps, warmup=1, sync=sync),
            "optimise_B7_10_iterations_two_trials_ms": median_ms(run2, reps, warmup=1, sync=sync)}


def bench_track(args, sync):
    """Frames per second of `track` (after the first frame's initialisation) on the two experiments."""
    import tempfile

    from torchtrack.data.experiments import make_sequence
    from torchtrack.track.run import track_sequence
    out = {}
    with tempfile.TemporaryDirectory() as d:
        for which, model in (("arm", "arm"), ("body", "human")):
            seq = make_sequence(which, f"{d}/{which}", frames=args.track_frames)
            if args.compile:                   # compile (or load) the kernels before timing
                track_sequence(seq, model=model, progress=False, frames="0:4")
            res = track_sequence(seq, model=model, progress=False)
            t = res["time_per_frame"][1:]
            out[f"{which}_frames_per_second"] = round(len(t) / max(sum(t), 1e-9), 3)
            out[f"{which}_init_seconds"] = res["time_per_frame"][0]
    return out


def cpu_info() -> dict:
    """The CPU's model name and clock (MHz) from /proc/cpuinfo where there is one: numbers from
    different machines differ by up to 2x for the same code (README, Benchmarks)."""
    info = {"cpu": platform.processor() or platform.machine(), "cpu_mhz": None}
    try:
        for line in open("/proc/cpuinfo"):
            k, _, v = line.partition(":")
            if k.strip() == "model name":
                info["cpu"] = v.strip()
            elif k.strip() == "cpu MHz" and info["cpu_mhz"] is None:
                info["cpu_mhz"] = round(float(v), 1)
    except (OSError, ValueError):
        pass
    try:                                   # this machine's load when the run started (our own other jobs;
        info["loadavg_1min"] = round(os.getloadavg()[0], 2)   # a shared host's contention does not show)
    except (AttributeError, OSError):
        info["loadavg_1min"] = None
    return info


SECTIONS = {"model": bench_model, "render": bench_render, "cost": bench_cost, "optim": bench_optim,
            "track": bench_track}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--only", default=",".join(SECTIONS), help="comma-separated sections: " + ", ".join(SECTIONS))
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's own)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--track-frames", type=int, default=16, help="frames per experiment in the track section")
    ap.add_argument("--compile", action="store_true",
                    help="torch.compile the cost's elementwise kernels (torchtrack.fused); compile time not counted")
    ap.add_argument("--keep-memory", choices=("on", "off"), default="on",
                    help="keep freed memory mapped (torchtrack.memory; on: as the torchtrack command runs)")
    args = ap.parse_args()
    from torchtrack.memory import keep_freed_memory
    kept = keep_freed_memory(args.keep_memory == "on") and args.keep_memory == "on"
    if args.compile:
        from torchtrack import fused
        fused.enable(True)
    if args.threads:
        torch.set_num_threads(args.threads)
    sync = (lambda: torch.cuda.synchronize()) if args.device.startswith("cuda") else (lambda: None)
    res = {"torch": torch.__version__, "device": args.device, "threads": torch.get_num_threads(),
           "machine": platform.machine(), **cpu_info(), "repeats": args.repeats, "compiled": args.compile, "keep_memory": kept}
    for name in args.only.split(","):
        res[name] = SECTIONS[name](args, sync)
    print(json.dumps(res))


if __name__ == "__main__":
    main()
