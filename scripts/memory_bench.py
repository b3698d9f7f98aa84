#!/usr/bin/env python
"""One cost evaluation of a large pool with freed memory kept mapped and with malloc's defaults,
alternating in one process (``torchtrack.memory.keep_freed_memory``); prints one JSON object.

    python scripts/memory_bench.py [--pools 1000,200,7] [--repeats 8] [--threads 2]

For each pool size B: the median milliseconds of ``Objective(x)`` (bench.py's rendered frame and
perturbed pool, in inference mode) with the memory kept and with glibc's defaults, and the median
of the per-pair ratios kept / default (below 1: keeping is faster), the two settings taking turns
call by call so that the shared machine's swings hit both alike; also the minor page faults per
call in each setting.
"""
from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pools", default="1000,200,7")
    ap.add_argument("--repeats", type=int, default=8)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    from bench import _rendered_pair, cpu_info

    from torchtrack import BodyModel
    from torchtrack.cost import Objective
    from torchtrack.image import FeatureConfig, compute_features
    from torchtrack.memory import keep_freed_memory
    if not keep_freed_memory(False):
        sys.exit("memory_bench: mallopt is not available here (not Linux with glibc)")
    cam, prev, img, xp, x = _rendered_pair()
    f = compute_features(img, prev, FeatureConfig())
    m = BodyModel("human")
    L = m.layout
    obj = Objective(m, cam, f, x_prev=xp[None])
    out = {"torch": torch.__version__, "threads": torch.get_num_threads(), **cpu_info(), "repeats": args.repeats}
    for B in (int(b) for b in args.pools.split(",")):
        g = torch.Generator().manual_seed(0)
        X = x.expand(B, -1).clone()
        X[:, L.mask("joint")] += 0.05 * torch.randn(B, int(L.mask("joint").sum()), generator=g)
        X = L.clamp(X)
        t, flt = {True: [], False: []}, {True: [], False: []}
        reps = args.repeats if B > 100 else 10 * args.repeats
        with torch.inference_mode():
            for i in range(reps):
                for kept in ((True, False) if i % 2 else (False, True)):
                    keep_freed_memory(kept)
                    obj(X)                                    # one call to settle into the setting
                    a = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
                    s = time.perf_counter()
                    obj(X)
                    t[kept].append(time.perf_counter() - s)
                    flt[kept].append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - a)
        keep_freed_memory(False)
        out[f"B{B}"] = {"kept_ms": round(1e3 * statistics.median(t[True]), 2),
                        "default_ms": round(1e3 * statistics.median(t[False]), 2),
                        "median_ratio": round(statistics.median(a / b for a, b in zip(t[True], t[False])), 3),
                        "kept_page_faults": statistics.median(flt[True]),
                        "default_page_faults": statistics.median(flt[False])}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
