"""``torchtrack compare``: every method on every sequence, each seed, the same initialisation.

Protocol (HumanEva's for stochastic trackers): each (sequence, method) runs once per seed; the
table gives mean ± std over seeds of root-relative MPJPE, PA-MPJPE, mean 2D joint error, the share
of frames under 10 px, time per frame (initialisation left out) and cost evaluations per frame
(hypotheses costed, a linearised evaluation counting one). mht and single are deterministic:
they run once and their result stands for every seed (std 0).

Budgets (``--budget``): ``evaluations`` gives every method the cost evaluations per frame that
mht used on that sequence (condensation: that many particles; apf: that many over its layers;
css: the samples per hypothesis that come closest); ``time`` gives every method mht's wall time
per frame, through a timing of the cost at two pool sizes on the sequence's second frame
(particles = what that time buys; css keeps its evaluation budget: its evaluations are
linearised, as most of mht's are, so equal evaluations are about equal time). ``--sweep 0.5,1,2`` runs each budget
multiplied by those factors (mht: k scaled) for the accuracy-against-time plot.

Writes ``OUT/<sequence>/<method>-seed<k>.json`` (``track``'s result.json), sweep runs under
``OUT/<sequence>/sweep/``, ``OUT/summary.json``, ``OUT/summary.md``,
``OUT/<sequence>/error_over_time.png`` and ``OUT/accuracy_vs_time.png``.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from .data.sequence import load_gt
from .errors import InputError
from .eval.metrics import evaluate
from .track.run import METHODS, paper_defaults, track_sequence, write_result

DETERMINISTIC = ("mht", "single")
METRICS = ("mpjpe_mm", "pa_mpjpe_mm", "error_2d_px", "frames_under_10px", "time_per_frame_s", "evaluations_per_frame")


def _time_per_eval(seq, cache, seed, model: str = "human"):
    """(a, b): seconds of one cost call of B hypotheses ≈ a + b B, on the sequence's second frame."""
    import torch

    from .cost import Objective
    from .data.sequence import Sequence
    from .image import FeatureConfig, compute_features
    from .model import BodyModel
    s = Sequence(seq)
    i0, i1 = s.frame(0), s.frame(min(1, len(s) - 1))
    f = compute_features(i1, i0, FeatureConfig())
    pool = next(iter(cache.values()))[0] if cache else None
    m = BodyModel(_model_for_timing(model, seq))
    if pool is None or pool.shape[1] != m.dim:
        pool = m.layout.vector(batch=1)
    obj = Objective(m, s.camera.gravity_aligned()[0], f, x_prev=pool[:1])   # the world track uses
    g = torch.Generator().manual_seed(seed)
    t = {}
    for B in (16, 128):
        x = m.layout.clamp(pool[:1] + 0.05 * torch.randn(B, m.dim, generator=g) * m.layout.mask("joint"))
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            obj(x)
            best = min(best, time.perf_counter() - t0)
        t[B] = best
    b = max((t[128] - t[16]) / 112, 1e-6)
    return max(t[16] - 16 * b, 0.0), b


def _model_for_timing(model: str, seq) -> str:
    """The model ``track`` builds for ``model`` on ``seq`` (``arm``: the clicked arm)."""
    from .data.sequence import load_init
    from .track.run import choose_model
    return choose_model(model, load_init(Path(seq) / "init.json"))


def _settings(method, factor, budget, ref, k, iters, layers, time_model):
    """track_sequence keyword arguments of ``method`` for budget × factor."""
    if method == "mht":
        return {"hypotheses": max(1, int(round(k * factor)))}
    if method == "single":
        return {}
    E = ref["evaluations"] * factor
    if method in ("condensation", "apf"):
        calls = layers if method == "apf" else 1
        if budget == "time":
            a, b = time_model
            n = (ref["time"] * factor / calls - a) / b
        elif budget == "evaluations":
            n = E / calls
        else:
            n = 200 * factor
        return {"particles": max(8, int(round(n)))}
    if method == "css":
        if budget is None:
            return {"samples": max(1, int(round(3 * factor)))}
        # css's evaluations are linearised, as most of mht's are: equal evaluations ≈ equal time
        # (k (iterations + 1) for the pool, 4 per sample: 3 iterations + the start)
        return {"samples": max(1, int(round((E - k * (iters + 1)) / (k * 4.0))))}
    raise ValueError(method)


def compare(sequences, methods=("mht", "single", "css", "condensation", "apf"), seeds: int = 1, out="compare",
            budget: str | None = "evaluations", sweep=(1.0,), frames: str | None = None, layers: int = 5,
            iterations: int = 6, progress: bool = True, model: str = "human") -> dict:
    """Run the comparison and write its files (see the module doc); returns summary.json's dict.
    ``model``: ``human`` (default), ``arm`` (the arm that each sequence's init.json clicks), or
    any model ``track`` takes; k is the paper's for it (7 body, 3 arm)."""
    for m in methods:
        if m not in METHODS:
            raise InputError(f"unknown method '{m}' (known: {', '.join(METHODS)})", None, "--methods")
    if budget not in (None, "evaluations", "time"):
        raise InputError(f"expected evaluations or time, got '{budget}'", None, "--budget")
    if seeds < 1:
        raise InputError(f"must be ≥ 1, got {seeds}", None, "--seeds")
    out = Path(out)
    seqs = [Path(s) for s in sequences]
    for s in seqs:
        if not (s / "gt.json").is_file():
            raise InputError("compare needs ground truth: no gt.json", s / "gt.json")
    sweep = sorted(set([1.0] + [float(f) for f in sweep]))
    rows, budget_points = {}, {}
    for s in seqs:
        gt = load_gt(s / "gt.json")
        name = s.name
        d = out / name
        d.mkdir(parents=True, exist_ok=True)
        cache: dict = {}
        k = paper_defaults(model)["hypotheses"]
        ref = None
        time_model = None
        runs = {}
        for factor in [1.0] + [f for f in sweep if f != 1.0]:        # the reference (mht at 1) first
            for method in (["mht"] + [m for m in methods if m != "mht"]):
                if method not in methods and not (method == "mht" and budget):
                    continue
                if factor != 1.0 and method == "single":
                    continue
                if budget == "time" and time_model is None and method not in DETERMINISTIC:
                    time_model = _time_per_eval(s, cache, 0, model)
                kw = _settings(method, factor, budget, ref, k, iterations, layers, time_model)
                results = []
                for seed in range(seeds if method not in DETERMINISTIC else 1):
                    res = track_sequence(s, model=model, method=method, frames=frames, seed=seed, progress=progress,
                                         init_cache=cache, iterations=iterations, layers=layers, **kw)
                    ev = evaluate(res, gt)
                    results.append((seed, res, ev))
                if method in DETERMINISTIC:
                    results = [(seed, results[0][1], results[0][2]) for seed in range(seeds)]
                for seed, res, ev in results:
                    where = d if factor == 1.0 else d / "sweep"
                    tag = f"{method}-seed{seed}" if factor == 1.0 else f"{method}-x{factor:g}-seed{seed}"
                    write_result(res, where / f"{tag}.json")
                stats = _stats([(res, ev) for _, res, ev in results])
                stats["settings"] = kw
                runs[(method, factor)] = (stats, results)
                if method == "mht" and factor == 1.0:
                    ref = {"evaluations": stats["evaluations_per_frame"][0], "time": stats["time_per_frame_s"][0]}
                if method in methods:
                    budget_points.setdefault(method, []).append(
                        (stats["time_per_frame_s"][0], stats["mpjpe_mm"][0], stats["error_2d_px"][0], factor))
        rows[name] = {m: runs[(m, 1.0)][0] for m in methods}
        _plot_over_time(d / "error_over_time.png", name, runs, methods)
    summary = {"sequences": [str(s) for s in seqs], "methods": list(methods), "seeds": seeds, "budget": budget,
               "sweep": sweep, "frames": frames, "model": model, "results": rows,
               "accuracy_vs_time": {m: [{"time_per_frame_s": t, "mpjpe_mm": e, "error_2d_px": e2, "budget_factor": f}
                                         for t, e, e2, f in pts] for m, pts in budget_points.items()}}
    overall = {}
    for m in methods:
        overall[m] = {k_: round(float(np.mean([rows[n][m][k_][0] for n in rows])), 3) for k_ in METRICS}
    summary["mean_over_sequences"] = overall
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "summary.md").write_text(_markdown(summary))
    _plot_budget(out / "accuracy_vs_time.png", budget_points)
    return summary


def _stats(pairs) -> dict:
    vals = {k: [] for k in METRICS}
    for res, ev in pairs:
        t = res["time_per_frame"]
        e = res.get("evaluations_per_frame") or [0]
        vals["mpjpe_mm"].append(ev["mpjpe_mm"])
        vals["pa_mpjpe_mm"].append(ev["pa_mpjpe_mm"])
        vals["error_2d_px"].append(ev["error_2d_px"])
        vals["frames_under_10px"].append(ev["frames_under_10px"])
        vals["time_per_frame_s"].append(float(np.mean(t[1:] if len(t) > 1 else t)))
        vals["evaluations_per_frame"].append(float(np.mean(e[1:] if len(e) > 1 else e)))
    return {k: [round(float(np.mean(v)), 4), round(float(np.std(v)), 4)] for k, v in vals.items()}


def _markdown(summary) -> str:
    heads = ["MPJPE (mm)", "PA-MPJPE (mm)", "2D (px)", "frames < 10 px", "s / frame", "evals / frame"]
    lines = [f"Budget: {summary['budget'] or 'each method its defaults'}; seeds: {summary['seeds']}; "
             f"frames: {summary['frames'] or 'all'}. Mean ± std over seeds.", ""]
    for name, rows in summary["results"].items():
        lines += [f"### {name}", "", "| method | " + " | ".join(heads) + " |", "|---" * (len(heads) + 1) + "|"]
        for m, st in rows.items():
            cells = []
            for k in METRICS:
                mu, sd = st[k]
                if k == "frames_under_10px":
                    cells.append(f"{100 * mu:.0f} % ± {100 * sd:.0f}")
                elif k in ("time_per_frame_s",):
                    cells.append(f"{mu:.3f} ± {sd:.3f}")
                elif k == "evaluations_per_frame":
                    cells.append(f"{mu:.0f}")
                else:
                    cells.append(f"{mu:.1f} ± {sd:.1f}")
            lines.append(f"| {m} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["### mean over sequences", "", "| method | " + " | ".join(heads) + " |", "|---" * (len(heads) + 1) + "|"]
    for m, st in summary["mean_over_sequences"].items():
        lines.append(f"| {m} | {st['mpjpe_mm']:.1f} | {st['pa_mpjpe_mm']:.1f} | {st['error_2d_px']:.1f} | "
                     f"{100 * st['frames_under_10px']:.0f} % | {st['time_per_frame_s']:.3f} | "
                     f"{st['evaluations_per_frame']:.0f} |")
    return "\n".join(lines) + "\n"


def _plot_over_time(path, name, runs, methods):
    import cv2

    from .viz import line_plot
    a, b = {}, {}
    fr = None
    for m in methods:
        res = runs[(m, 1.0)][1]
        a[m] = np.mean([ev["per_frame"]["error_2d_px"] for _, _, ev in res], 0)
        b[m] = np.mean([ev["per_frame"]["mpjpe_mm"] for _, _, ev in res], 0)
        fr = res[0][1].get("frames") or list(range(len(a[m])))
    img = np.concatenate([line_plot(fr, a, f"{name}: mean 2D joint error", "frame", "px"),
                          line_plot(fr, b, f"{name}: root-relative MPJPE", "frame", "mm")], 0)
    cv2.imwrite(str(path), img)


def _plot_budget(path, points):
    import cv2

    from .viz import line_plot
    if not points:
        return
    # one curve per method: MPJPE (mean over sequences) against time per frame, one point per factor
    series, xs = {}, {}
    for m, pts in points.items():
        by_f = {}
        for t, e, _, f in pts:
            by_f.setdefault(f, []).append((t, e))
        fs = sorted(by_f)
        xs[m] = [float(np.mean([t for t, _ in by_f[f]])) for f in fs]
        series[m] = [float(np.mean([e for _, e in by_f[f]])) for f in fs]
    img = line_plot(xs, series, "accuracy against time budget (mean over sequences)", "seconds per frame",
                    "MPJPE (mm)", markers=True)
    cv2.imwrite(str(path), img)
