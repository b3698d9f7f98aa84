#!/usr/bin/env python
"""Track a set of sequences made from the motion-capture clips and print per-sequence and mean
errors as JSON: how session 5 judged tracking changes (README, "Tracking").

    python scripts/track_set.py --out DIR [--set ten|heldout|arms|bodies|mocap_arms|far|foreign|foreign_high|foreign_own|foreign_arms|all] [--frames 40]
                                [--jitter N [--jitter-px 0.001]] [--true-proportions]
                                [--set-kw velocity=1.0 --set-kw flow_preset='"medium"' ...]
                                [--cost-kw sigma_flow=6.0 ...]

Makes (once, under DIR/seq) the sequences of the chosen set with `torchtrack synth` (clips from
../shared/data/mocap, or MOCAP=path) or `make_sequence` (the §6 experiments), tracks each with
`track_sequence` (mht unless ``--set-kw method='"single"'``; keyword values are Python literals),
scores it with `evaluate`, and prints one JSON object: per sequence MPJPE (mm), 2D error (px),
the share of frames under 5 px and frames/s, and the means over the body sequences and over the arm
sequences; also ``best_in_pool_mm``, the MPJPE of the pool's member nearest the truth on each frame
(what a perfect choice among the hypotheses would give: how much the choice, rather than the pool,
loses); ``lineage`` per run and ``lineage_body`` / ``lineage_arm`` (the mean over the sequences and
their jittered runs) score the same tracking with ``track --estimate lineage`` (session 17); and
with ``--keep`` each result.json under DIR/result. The sets: ``ten`` (the comparison's four, the two §6 experiments, Bandai punch,
raise-both-hands and bow, FAIR jumping), ``heldout`` (Bandai kick, walk-turn-left and
wave-right-hand, CMU jumping jacks, martial 04 and 16_15), ``arms`` (the arm experiment with seeds
0-3), ``bodies`` (the body experiment with seeds 0-3: mht against ``--set-kw method='"single"'``), ``mocap_arms`` (nine of the body sequences, each tracked with ``--model arm`` on the arm
that moves more, from the sequence's full clicks), ``far`` (six of the clips seen from 9 m), ``foreign`` (eight clips rendered as a body
that is not the tracker's: ``synth --body skeleton``), ``foreign_own`` (the same eight with the
tracker's own body), ``foreign_arms`` (the arm that moves more of each of those eight foreign bodies,
tracked with ``--model arm``), ``all`` (the first three).
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from kwargs_cli import parse_kw

MOCAP = Path(os.environ.get("MOCAP", Path(__file__).resolve().parents[2] / "shared" / "data" / "mocap"))
SYNTH = {   # name: (clip under MOCAP, azimuth, extra synth options)
    "walk_07_03": ("cmu/daz_friendly/07_03.bvh", 60, []),
    "dance_05_15": ("cmu/daz_friendly/05_15.bvh", 30, []),
    "jump_13_32": ("cmu/daz_friendly/13_32.bvh", 90, []),
    "wave_fair": ("fair_animated_drawings/wave_hello.bvh", 20, ["--start", "200"]),
    "punch": ("bandai_namco/dataset-1_punch_normal_001.bvh", 30, []),
    "raise": ("bandai_namco/dataset-2_raise-up-both-hands_normal_001.bvh", 45, []),
    "bow": ("bandai_namco/dataset-1_bow_normal_001.bvh", 70, []),
    "fjump": ("fair_animated_drawings/jumping.bvh", 20, []),
    "kick": ("bandai_namco/dataset-1_kick_normal_001.bvh", 50, []),
    "turn": ("bandai_namco/dataset-2_walk-turn-left_normal_001.bvh", 10, []),
    "bwave": ("bandai_namco/dataset-2_wave-right-hand_normal_001.bvh", 35, []),
    "jjacks": ("cmu/3dsmax_friendly/jumping_jacks.bvh", 15, []),
    "martial": ("cmu/daz_friendly_aclstm/martial_04.bvh", 40, []),
    "c1615": ("cmu/daz_friendly/16_15.bvh", 75, []),
}
# the same clips seen from 9 m (a body ~100 px tall in 640x480: weak perspective, where the
# clicks' depth cues are weakest; session 11)
FAR = ("walk_07_03", "punch", "raise", "bow", "kick", "jjacks")
SYNTH.update({f"{n}_far": (SYNTH[n][0], SYNTH[n][1], SYNTH[n][2] + ["--distance", "9"]) for n in FAR})
# a body that is not the tracker's (``synth --body skeleton``: capsules on the clip's own joints,
# its own bone lengths and joint centres as the truth; build and clothes from the seed; session 12)
FOREIGN = ("walk_07_03", "jump_13_32", "wave_fair", "punch", "raise", "bow", "kick", "jjacks")
SYNTH.update({f"{n}_fb": (SYNTH[n][0], SYNTH[n][1], SYNTH[n][2] + ["--body", "skeleton", "--seed", str(k)])
              for k, n in enumerate(FOREIGN)})
# the same foreign bodies seen from a camera 1.5 m above the motion's centre instead of 0.3 (looking
# down on them; session 13)
SYNTH.update({f"{n}_fbh": (SYNTH[n][0], SYNTH[n][1], SYNTH[n][2] + ["--body", "skeleton", "--seed", str(k),
                                                                     "--elevation", "1.5"])
              for k, n in enumerate(FOREIGN)})
EXPERIMENTS = {"body6": ("body", 0), "arm6": ("arm", 0), "arm_s1": ("arm", 1), "arm_s2": ("arm", 2), "arm_s3": ("arm", 3),
               "body_s1": ("body", 1), "body_s2": ("body", 2), "body_s3": ("body", 3)}
SETS = {"ten": ["walk_07_03", "dance_05_15", "jump_13_32", "wave_fair", "body6", "arm6", "punch", "raise", "bow", "fjump"],
        "heldout": ["kick", "turn", "bwave", "jjacks", "martial", "c1615"],
        "arms": ["arm6", "arm_s1", "arm_s2", "arm_s3"],
        "bodies": ["body6", "body_s1", "body_s2", "body_s3"]}
# the arm of a full-body sequence (the one that moves more, relative to its shoulder), tracked with
# --model arm from the sequence's full clicks
SETS["mocap_arms"] = [f"{n}:arm" for n in ("bwave", "punch", "raise", "wave_fair", "dance_05_15", "jump_13_32", "bow",
                                           "fjump", "walk_07_03")]
SETS["far"] = [f"{n}_far" for n in FAR]
SETS["foreign"] = [f"{n}_fb" for n in FOREIGN]
SETS["foreign_high"] = [f"{n}_fbh" for n in FOREIGN]
SETS["foreign_own"] = list(FOREIGN)                 # the same clips with the tracker's own body
# the foreign bodies' arms (the one that moves more), tracked with --model arm (session 19)
SETS["foreign_arms"] = [f"{n}_fb:arm" for n in FOREIGN]
SETS["all"] = list(dict.fromkeys(SETS["ten"] + SETS["heldout"] + SETS["arms"]))


def pool_mpjpe(model, camera, x, gt, t: int):
    """(B,) root-relative MPJPE (mm; root: the model's first joint) of poses x (B, D), in the world
    of ``camera``, against frame t of the ground truth ``gt`` (``load_gt``)."""
    import torch
    G = torch.tensor(gt.joints3d[t][[gt.joints.index(n) for n in model.joint_names]], dtype=torch.float64)
    J = camera.to_camera(model.joints(x)).double()
    return ((J - J[:, :1]) - (G - G[:1])[None]).norm(dim=-1).mean(-1) * 1000


def best_in_pool(res: dict, seq: Path, gt) -> float:
    """Mean over frames of the least root-relative MPJPE (mm) of any hypothesis in the frame's pool
    (``gt``: the sequence's ``load_gt``)."""
    import torch

    from torchtrack import BodyModel, Camera
    m = BodyModel(res["model"])
    cam = Camera.load(seq / "camera.json").gravity_aligned()[0]          # the world track works in
    errs = [float(pool_mpjpe(m, cam, torch.tensor(h["x"], dtype=m.dtype), gt, t).min())
            for t, h in zip(res["frames"], res["hypotheses"])]
    return round(float(np.mean(errs)), 2)


def lineage_eval(res: dict, seq: Path, gt) -> dict:
    """MPJPE (mm), 2D error (px) and the share of frames under 5 px of the lineage estimate
    (``track --estimate lineage``) of a result tracked with the per-frame one: the same tracking,
    the history of the last frame's least-cost hypothesis instead (None without lineages)."""
    import torch

    from torchtrack import BodyModel, Camera
    from torchtrack.eval.metrics import evaluate
    from torchtrack.track.run import _lineage_estimate
    H = res["hypotheses"]
    if len(H) < 2 or H[1].get("parent") is None:
        return None
    m = BodyModel(res["model"])
    cam = Camera.load(seq / "camera.json").gravity_aligned()[0]          # the world track works in
    lin = {**res, "parameters": dict(res["parameters"])}
    cal = None
    if res["settings"].get("joint_offsets"):     # the offsets calibrated on the lineage's first pose, as track does
        s = res["settings"]
        clicks = json.loads((seq / "init.json").read_text())["joints2d"]
        cal = (cam, {k: v for k, v in clicks.items() if k in m.joint_names}, s["offset_floor"], s["max_offset"])
    _lineage_estimate(lin, [torch.tensor(h["x"], dtype=m.dtype) for h in H], m, cam, cal)
    ev = evaluate(lin, gt)
    return {k: ev[k] for k in ("mpjpe_mm", "error_2d_px", "frames_under_5px")}


def make(name: str, out: Path, frames: int) -> Path:
    seq = out / name
    if (seq / "gt.json").is_file():
        return seq
    if name in EXPERIMENTS:
        from torchtrack.data.experiments import make_sequence
        which, seed = EXPERIMENTS[name]
        make_sequence(which, seq, seed=seed)           # the experiments' own lengths (40 body, 60 arm)
        return seq
    clip, azimuth, extra = SYNTH[name]
    if not (MOCAP / clip).is_file():
        sys.exit(f"track_set: {MOCAP / clip} not found (set MOCAP=path to ../shared/data/mocap)")
    subprocess.run([sys.executable, "-m", "torchtrack", "synth", "--bvh", str(MOCAP / clip), "--out", str(seq),
                    "--frames", str(frames), "--azimuth", str(azimuth), "--quiet", *extra], check=True,
                   stdout=subprocess.DEVNULL)
    return seq


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="folder for the sequences (made once, reused)")
    ap.add_argument("--set", default="ten", choices=sorted(SETS))
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--keep", action="store_true", help="write each result.json under DIR/result")
    ap.add_argument("--set-kw", action="append", default=[], metavar="KEY=VALUE",
                    help="a track_sequence keyword (VALUE a Python literal), repeatable")
    ap.add_argument("--cost-kw", action="append", default=[], metavar="KEY=VALUE",
                    help="a CostConfig field (VALUE a Python literal), repeatable; the rest as track sets them "
                         "(run.tracking_cost: the per-kind defaults)")
    ap.add_argument("--jitter", type=int, default=0, metavar="N",
                    help="also track every sequence N more times, each click moved by a random "
                         "offset of --jitter-px: the set means' spread under changes that should not "
                         "matter (session 8: a few px and ~15 mm)")
    ap.add_argument("--jitter-px", type=float, default=1e-3)
    ap.add_argument("--true-proportions", action="store_true",
                    help="an oracle: track with the proportions fitted to each sequence's ground-truth joints "
                         "(torchtrack.ik.fit_proportions) held, instead of fitting them to the clicks")
    args = ap.parse_args()
    from torchtrack.data.sequence import load_gt
    from torchtrack.eval.metrics import evaluate
    from torchtrack.track.run import track_sequence
    kw, cost_kw = parse_kw(args.set_kw, "track_set", "--set-kw"), parse_kw(args.cost_kw, "track_set", "--cost-kw")
    if cost_kw:
        from torchtrack.cost import CostConfig
        from torchtrack.track.run import tracking_cost
        unknown = sorted(set(cost_kw) - set(CostConfig.__dataclass_fields__))
        if unknown:
            sys.exit(f"track_set: --cost-kw {unknown[0]!r}: not a CostConfig field")
    out = Path(args.out) / "seq"
    rows = {}
    for name in SETS[args.set]:
        base, _, arm = name.partition(":")
        seq = make(base, out, args.frames)
        model = "arm" if name.startswith("arm") else "human"
        if arm:                                  # the arm that moves more, relative to its shoulder
            g = json.loads((seq / "gt.json").read_text())
            j, p3 = g["joints"], np.asarray(g["joints3d"])
            motion = {s: np.ptp(p3[:, j.index(f"{s}_wrist")] - p3[:, j.index(f"{s}_shoulder")], 0).sum() for s in "lr"}
            model = "arm" if motion["r"] >= motion["l"] else "arm_left"
        gt = load_gt(seq / "gt.json")
        if args.true_proportions:
            from torchtrack import BodyModel
            from torchtrack.ik import fit_proportions
            mo = BodyModel(model)
            kw["proportions"] = fit_proportions(mo, gt.joints3d, gt.joints)
        if cost_kw:                              # track's per-kind defaults, then the overrides
            kw["cost"] = tracking_cost("arm" if model.startswith("arm") else "human", **cost_kw)
        res = track_sequence(seq, model=model, progress=False, **kw)
        ev = evaluate(res, gt)
        t = res["time_per_frame"]
        rows[name] = {"mpjpe_mm": ev["mpjpe_mm"], "error_2d_px": ev["error_2d_px"],
                      "frames_under_5px": ev["frames_under_5px"], "frames_per_second": round(len(t) / sum(t), 2),
                      "best_in_pool_mm": best_in_pool(res, seq, gt)}
        lin = lineage_eval(res, seq, gt)
        if lin is not None:
            rows[name]["lineage"] = lin
        for j in range(args.jitter):                # the same, from clicks moved by ~jitter-px
            with tempfile.TemporaryDirectory() as tmp:
                ini = json.loads((seq / "init.json").read_text())
                g = np.random.default_rng(1000 + j)
                ini["joints2d"] = {k: [float(u) + float(d) for u, d in zip(v, g.uniform(-1, 1, 2) * args.jitter_px)]
                                   for k, v in ini["joints2d"].items()}
                (Path(tmp) / "init.json").write_text(json.dumps(ini))
                rj = track_sequence(seq, model=model, progress=False, init=Path(tmp) / "init.json", **kw)
            ej = evaluate(rj, gt)
            rows[name].setdefault("jitter", []).append({k: ej[k] for k in ("mpjpe_mm", "error_2d_px", "frames_under_5px")})
            lin = lineage_eval(rj, seq, gt)
            if lin is not None:
                rows[name]["jitter"][-1]["lineage"] = lin
        if args.keep:
            from torchtrack.track.run import write_result
            (Path(args.out) / "result").mkdir(parents=True, exist_ok=True)
            write_result(res, Path(args.out) / "result" / f"{name.replace(':', '_')}.json")
        print(f"{name:12s} {ev['mpjpe_mm']:7.1f} mm {ev['error_2d_px']:6.2f} px", file=sys.stderr, flush=True)
    kw.pop("proportions", None)
    kw.pop("cost", None)
    summary = {"set": args.set, "settings": {k: repr(v) for k, v in kw.items()}, "cost_settings": cost_kw,
               "sequences": rows,
               "true_proportions": args.true_proportions}
    is_arm = {n: n.startswith("arm") or n.endswith(":arm") for n in rows}
    for kind, names in (("body", [n for n in rows if not is_arm[n]]), ("arm", [n for n in rows if is_arm[n]])):
        if names:
            summary[f"mean_{kind}"] = {k: round(sum(rows[n][k] for n in names) / len(names), 3)
                                       for k in ("mpjpe_mm", "error_2d_px", "frames_under_5px", "best_in_pool_mm")}
            if all("lineage" in rows[n] for n in names):      # the same runs, the lineage estimate
                runs = [[rows[n]["lineage"]] + [j["lineage"] for j in rows[n].get("jitter", [])] for n in names]
                summary[f"lineage_{kind}"] = {k: round(float(np.mean([r[k] for rr in runs for r in rr])), 3)
                                              for k in ("mpjpe_mm", "error_2d_px", "frames_under_5px")}
            if args.jitter:      # the set mean of each jittered run, and over all runs with the first
                runs = [[rows[n]] + rows[n]["jitter"] for n in names]
                per = [{k: round(float(np.mean([r[i][k] for r in runs])), 3)
                        for k in ("mpjpe_mm", "error_2d_px", "frames_under_5px")}
                       for i in range(args.jitter + 1)]
                summary[f"jitter_{kind}"] = {"runs": per, **{f"{k}_{f}": round(float(fn([q[k] for q in per])), 3)
                                                             for k in ("mpjpe_mm", "error_2d_px", "frames_under_5px")
                                                             for f, fn in (("mean", np.mean), ("std", np.std))}}
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
