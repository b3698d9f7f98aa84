"""Command line: ``torchtrack info | render | features | cost-slice | track | evaluate | experiment | synth | compare``.

Bad input ends with one line ``torchtrack: error: <file>: field '<f>': <what>`` on stderr and
exit status 2; nothing half-written is left behind.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path


from .errors import InputError, read_json


def _model(name):
    from .model import BodyModel
    return BodyModel(name)


def cmd_info(args) -> int:
    m = _model(args.model)
    L = m.layout
    counts = {g: int(L.mask(g).sum()) for g in ("x_a", "x_d", "x_i")}
    parts = []
    for i, p in enumerate(m.part_names):
        s, e = m.part_slices[i]
        spec = m.spec["parts"][p]
        parts.append({"name": p, "link": spec["link"], "nodes": e - s, "bone": spec.get("bone"),
                      "superquadric": spec["superquadric"]})
    out = {"model": m.name, "urdf": str(m.urdf_path), "shape": str(m.shape_path),
           "dof": counts["x_a"], "dim": L.dim, "groups": counts,
           "kinematic_dof": int(L.mask("joint").sum()), "root_dof": int(L.mask("root").sum()),
           "nodes": m.n_nodes, "parts": parts, "joints": m.joint_names,
           "parameters": L.to_dict()["parameters"], "mirror_pairs": L.to_dict()["mirror_pairs"]}
    print(json.dumps(out, indent=None if args.compact else 1))
    return 0


def load_poses(path, layout):
    """Poses from JSON: ``{"poses": [{name: value, ...}, ...]}`` (named values, radians and
    metres, over the default pose) or ``{"names": [...], "poses": [[...], ...]}`` (full vectors in
    that name order, as ``poses.json`` of a rendered sequence). Optional ``"degrees": true``
    makes angle values degrees. Returns (T, D) float32."""
    import torch
    path = Path(path)
    d = read_json(path, "poses")
    if not isinstance(d, dict) or not isinstance(d.get("poses"), list) or not d["poses"]:
        raise InputError("expected a non-empty list", path, "poses")
    deg = bool(d.get("degrees", False))
    names = d.get("names")
    out = []
    for t, p in enumerate(d["poses"]):
        if isinstance(p, dict):
            items = list(p.items())
        elif isinstance(p, list) and isinstance(names, list) and len(p) == len(names):
            items = list(zip(names, p))
        else:
            raise InputError("expected an object {name: value} or a list as long as 'names'", path, f"poses[{t}]")
        x = layout.default.clone()
        for k, v in items:
            if k not in layout._index:
                raise InputError(f"unknown parameter name '{k}'", path, f"poses[{t}].{k}")
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise InputError(f"expected a finite number, got {v!r}", path, f"poses[{t}].{k}")
            i = layout.index(k)
            v = float(v)
            if deg and layout.kinds[i] in ("joint", "root") and not k.startswith("root_t"):
                v = math.radians(v)
            lo, hi = float(layout.lower[i]), float(layout.upper[i])
            if not lo - 1e-9 <= v <= hi + 1e-9:
                raise InputError(f"{v:g} outside the bounds [{lo:g}, {hi:g}]", path, f"poses[{t}].{k}")
            x[i] = v
        out.append(x)
    return torch.stack(out).float()


def cmd_render(args) -> int:
    import cv2

    from .camera import Camera
    from .data.synth import Renderer, demo_poses
    from .model import BodyModel
    from .progress import Progress

    model = BodyModel(args.model)
    if args.camera:
        cam = Camera.load(args.camera)
    else:
        cam = Camera.default(args.width, args.height, fov_deg=args.fov)
    if args.poses:
        poses = load_poses(args.poses, model.layout)
        labels = [f"pose {i}" for i in range(len(poses))]
    else:
        labels, poses = demo_poses(model.layout)
        if args.distance is not None:
            poses[:, model.layout.index("root_tz")] = args.distance
    r = Renderer(model, cam, background=args.background, noise=args.noise, seed=args.seed)
    out = Path(args.out)
    images = []
    with Progress(len(poses), "render") as bar:
        r.write_sequence(out, poses, init_noise_px=args.click_noise, progress=bar.update,
                         on_frame=images.append, labels=labels)
    from .viz import grid
    sheet = grid(images, cols=2 if len(images) in (2, 4) else 3)
    image_path = Path(args.image) if args.image else out / "montage.png"
    cv2.imwrite(str(image_path), sheet)
    print(json.dumps({"sequence": str(out), "frames": len(images), "image": str(image_path)}))
    return 0


def _features_of(seq, i, args):
    from .image import FeatureConfig, compute_features
    if not 0 <= i < len(seq):
        raise InputError(f"frame {i} out of range (the sequence has {len(seq)} frames)", seq.path, "--frame")
    frames = list(seq.frames(max(0, i - 1), i + 1))
    cfg = FeatureConfig(sigma=args.sigma, flow_preset=args.flow_preset)
    prev = frames[0] if i > 0 else None
    scene = None
    if getattr(args, "background", None):
        from .track.run import scene_background
        scene = scene_background(seq, range(len(seq)), args.background)[0]
    return frames[-1], compute_features(frames[-1], prev, cfg, background=scene)


def cmd_features(args) -> int:
    import time

    import cv2

    from .data.sequence import Sequence
    from .viz import feature_images, grid
    seq = Sequence(args.seq, video=args.video, camera=args.camera)
    t = time.perf_counter()
    frame, f = _features_of(seq, args.frame, args)
    ms = 1e3 * (time.perf_counter() - t)
    imgs = feature_images(f, frame)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, img in imgs.items():
        cv2.imwrite(str(out / f"{name}.png"), img)
        written.append(str(out / f"{name}.png"))
    order = [k for k in ("original", "motion_boundary", "edges", "flow_x", "flow", "outlier") if k in imgs]
    cv2.imwrite(str(out / "figure2.png"), grid([imgs[k] for k in order], cols=3))
    print(json.dumps({"frame": args.frame, "flow": f.has_flow, "edge_scale": float(f.edge_scale),
                      "milliseconds": round(ms, 2), "images": written + [str(out / "figure2.png")]}))
    return 0


def _poses_of(seq_path: Path, model, pose_file=None):
    import torch
    if pose_file:
        return load_poses(pose_file, model.layout)
    p = Path(seq_path) / "poses.json"
    d = read_json(p, "poses (give --pose for a sequence without poses.json)")
    names = d.get("names")
    if names != model.layout.names:
        raise InputError(f"parameter names do not match the '{model.name}' model", p, "names")
    try:
        return torch.tensor(d["poses"], dtype=torch.float32)
    except (KeyError, TypeError, ValueError):
        raise InputError("expected T x D numbers", p, "poses") from None


def cmd_cost_slice(args) -> int:
    import cv2
    import numpy as np
    import torch

    from .cost import CostConfig, Objective
    from .data.sequence import Sequence
    from .model import BodyModel
    from .viz import line_plot
    seq = Sequence(args.seq, video=args.video, camera=args.camera)
    model = BodyModel(args.model)
    poses = _poses_of(seq.path, model, args.pose)
    i = args.frame
    if not 0 <= i < len(poses):
        raise InputError(f"no pose for frame {i} ({len(poses)} poses)", args.pose or seq.path / "poses.json")
    frame, f = _features_of(seq, i, args)
    x_prev = poses[i - 1:i] if i > 0 and f.has_flow else None
    obj = Objective(model, seq.camera, f, CostConfig(robust=args.robust), x_prev=x_prev)
    L = model.layout
    names = args.param.split(",")
    for n in names:
        L.index(n)
    delta = np.linspace(-args.range, args.range, args.steps)
    curves, out = {}, {}
    for n in names:
        j = L.index(n)
        angle = L.kinds[j] in ("joint", "root") and not n.startswith("root_t")
        d = np.radians(delta) if angle else delta / 100.0          # degrees, or centimetres
        x = poses[i].expand(len(d), -1).clone()
        x[:, j] = x[:, j] + torch.tensor(d, dtype=x.dtype)
        x = L.clamp(x)
        c = (obj.edge_cost(x) if args.edge_only else obj(x)).double().numpy()
        curves[n] = c
        out[n] = {"delta": delta.round(4).tolist(), "unit": "deg" if angle else "cm", "cost": c.round(6).tolist(),
                  "argmin": float(delta[int(np.argmin(c))])}
    img = line_plot(delta, curves, title=f"cost through frame {i}'s pose ({args.robust})",
                    xlabel="offset (deg, or cm for translations)", ylabel="f(x)", vlines=(0.0,))
    cv2.imwrite(str(args.out), img)
    print(json.dumps({"plot": str(args.out), "slices": out}))
    return 0


def _scales(text: str) -> tuple:
    """``--trial-scales``: comma-separated positive numbers (the first is the reference step, normally 1)."""
    try:
        v = tuple(float(t) for t in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers such as 1,0.5, got {text!r}") from None
    if not v or not all(math.isfinite(t) and t > 0 for t in v):
        raise argparse.ArgumentTypeError(f"every scale must be a positive number, got {text!r}")
    return v


def _proportions(path):
    """The ``--proportions`` file's object (name → value), or None without the option."""
    if path is None:
        return None
    d = read_json(path, "proportions")
    if isinstance(d, dict) and isinstance(d.get("proportions"), dict):
        d = d["proportions"]
    if not isinstance(d, dict):
        raise InputError(f"must hold an object of proportion name → value, got {type(d).__name__}", path)
    return d


def _click_weights(items):
    """``--click-weight JOINT=W`` items as a dict (joint → weight), or None without the option."""
    if items is None:
        return None
    out = {}
    for kv in items:
        k, sep, v = kv.partition("=")
        try:
            w = float(v)
        except ValueError:
            w = None
        if not sep or not k or w is None:
            raise InputError(f"expected JOINT=W, got {kv!r}", None, "--click-weight")
        out[k] = w
    return out


def cmd_track(args) -> int:
    from .track.run import track_sequence, write_result
    res = track_sequence(args.seq, model=args.model, method=args.method, hypotheses=args.hypotheses,
                         directions=args.directions, factor=args.factor, frames=args.frames, seed=args.seed,
                         video=args.video, camera=args.camera, init=args.init, overlay=args.overlay,
                         iterations=args.iterations, progress=not args.quiet, velocity=args.velocity,
                         particles=args.particles, layers=args.layers, survival=args.survival,
                         diffusion=args.diffusion, samples=args.samples, css_scale=args.css_scale,
                         flow_preset=args.flow_preset, flow_refinement=args.flow_refinement, dynamics=args.dynamics, memory=args.memory, jumps=args.jumps, pose_sigma=args.pose_sigma, k_occ=args.k_occ, sigma_flow=args.sigma_flow, upright_sigma=args.upright_sigma, track_upright_sigma=args.track_upright_sigma, colour_edges=args.colour_edges,
                         proportions=_proportions(args.proportions), proportions_source=args.proportions,
                         pf_start=args.pf_start, max_size=args.max_size, size_prior=args.size_prior, aspect_sigma=args.aspect_sigma,
                         init_pose_robust=args.init_pose_robust, click_weights=_click_weights(args.click_weight),
                         joint_offsets=args.joint_offsets == "on",
                         offset_floor=args.offset_floor, max_offset=args.max_offset, silhouette=args.silhouette, outline=args.outline, chamfer=args.chamfer, spill=args.spill,
                         chamfer_score=args.chamfer_score, limb_search=args.limb_search, limb_sigma=args.limb_sigma,
                         estimate_by=args.estimate_by,
                         sample_metric=args.sample_metric, min_joint_separation=args.min_joint_separation,
                         estimate=args.estimate, flow_proposal=args.flow_proposal, fb_relative=args.fb_relative,
                         flow_support=args.flow_support, flow_seen=args.flow_seen, trial_scales=args.trial_scales,
                         trial_pick=args.trial_pick, arm_root=args.arm_root,
                         root_dynamics=args.root_dynamics, ftol=args.ftol, background=args.background,
                         foreground_edges=args.foreground_edges)
    write_result(res, args.out)
    t = res["time_per_frame"]
    print(json.dumps({"result": str(args.out), "model": res["model"], "frames": len(t),
                      "frames_per_second": round(len(t) / max(sum(t), 1e-9), 3), "init": res.get("init")}))
    return 0


def cmd_evaluate(args) -> int:
    from .data.sequence import load_gt
    from .eval.metrics import evaluate
    from .track.run import load_result
    res = load_result(args.result)
    gt = load_gt(args.gt)
    ev = evaluate(res, gt, args.result)
    if args.plot:
        import cv2
        import numpy as np

        from .viz import line_plot
        fr = res.get("frames") or list(range(len(res["joints3d"])))
        a = line_plot(fr, {"MPJPE (mm)": ev["per_frame"]["mpjpe_mm"]}, "root-relative 3D error", "frame", "mm")
        b = line_plot(fr, {"2D error (px)": ev["per_frame"]["error_2d_px"]}, "mean 2D joint error", "frame", "px")
        cv2.imwrite(str(args.plot), np.concatenate([a, b], 0))
    if not args.per_frame:
        ev.pop("per_frame")
    print(json.dumps(ev))
    return 0


def cmd_proportions(args) -> int:
    """x_i of the model fitted to a subject's 3D joints (a sequence's gt.json or a BVH clip), as a
    ``track --proportions`` file."""
    import numpy as np
    import torch

    from .ik import fit_joints_3d, fit_proportions, spread_frames
    if (args.gt is None) == (args.bvh is None):
        raise InputError("give one of --gt and --bvh", None, "--gt")
    m = _model(args.model)
    if args.frames < 1:
        raise InputError(f"must be ≥ 1, got {args.frames}", None, "--frames")
    if args.gt is not None:
        from .data.sequence import load_gt
        gt = load_gt(args.gt)
        names = [n for n in m.joint_names if n in gt.joints]
        J = np.asarray(gt.joints3d)[:, [gt.joints.index(n) for n in names]]
        source, where = args.gt, "joints"
    else:
        from .mocap.bvh import read_bvh
        from .mocap.retarget import skeleton_targets, to_world
        from .model import JOINTS15
        targets, family = skeleton_targets(read_bvh(args.bvh))
        W = to_world(targets, family, args.units).joints
        # a BVH's Head joint is the skull base, the model's head the skull top: left out
        names = [n for n in m.joint_names if n in JOINTS15 and n != "head"]
        J = W[:, [JOINTS15.index(n) for n in names]]
        source, where = args.bvh, None
    if len(names) < 3:
        raise InputError(f"at least 3 of the {m.name} model's joints are needed ({', '.join(m.joint_names)}), "
                         f"found {len(names)}", source, where)
    p = fit_proportions(m, J, names, frames=args.frames)
    check = _model(args.model)
    check.set_proportions(p)
    T = torch.as_tensor(J, dtype=m.dtype)
    pick = spread_frames(T.shape[0], args.frames)
    r = fit_joints_3d(check, T[pick], names, free=("x_a",))
    idx = [check.joint_names.index(n) for n in names]
    err = float((check.joints(r.x)[:, idx] - T[pick]).norm(dim=-1).mean()) * 1000
    out = {"model": m.name, "source": str(source), "joints": names, "frames_fitted": int(len(pick)),
           "fit_error_mm": round(err, 2), "proportions": p}       # unrounded: a bound stays within it
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(json.dumps({k: v for k, v in out.items() if k != "proportions"} | {"out": str(args.out)}))
    return 0


def cmd_experiment(args) -> int:
    from .data.experiments import run_experiment
    summary = run_experiment(args.which, args.out, frames=args.frames, methods=args.methods.split(","),
                             background=args.background, seed=args.seed, progress=not args.quiet)
    print(json.dumps(summary))
    return 0


def cmd_synth(args) -> int:
    from .mocap.synth import synth_from_bvh
    dist = args.distance if args.distance == "auto" else _positive(args.distance, "--distance")
    out = synth_from_bvh(args.bvh, args.out, distance=dist, azimuth=args.azimuth, elevation=args.elevation,
                         step=args.step, start=args.start, frames=args.frames, background=args.background,
                         noise=args.noise, mismatch=args.mismatch, click_noise=args.click_noise, seed=args.seed,
                         width=args.width, height=args.height, fov=args.fov, units=args.units,
                         progress=not args.quiet, body=args.body)
    print(json.dumps(out))
    return 0


def cmd_compare(args) -> int:
    from .compare import compare
    try:
        sweep = [float(f) for f in args.sweep.split(",") if f.strip()]
    except ValueError:
        raise InputError(f"expected comma-separated numbers, got {args.sweep!r}", None, "--sweep") from None
    if any(not math.isfinite(f) or f <= 0 for f in sweep):
        raise InputError(f"budget factors must be positive, got {args.sweep!r}", None, "--sweep")
    s = compare(args.seq, methods=[m.strip() for m in args.methods.split(",") if m.strip()], seeds=args.seeds,
                out=args.out, budget=None if args.budget == "none" else args.budget, sweep=sweep,
                frames=args.frames, layers=args.layers, iterations=args.iterations, progress=not args.quiet,
                model=args.model)
    print(json.dumps({"out": str(args.out), "mean_over_sequences": s["mean_over_sequences"]}))
    return 0


def _positive(v, name):
    try:
        f = float(v)
    except ValueError:
        raise InputError(f"expected a number or 'auto', got {v!r}", None, name) from None
    if not math.isfinite(f) or f <= 0:
        raise InputError(f"expected a positive number, got {v!r}", None, name)
    return f


COMPILE_HELP = ("torch.compile the cost's elementwise kernels (a warm compile costs seconds, a cold one a minute; "
                "then the cost runs 1.5-2x faster on large pools); same as TORCHTRACK_COMPILE=1")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="torchtrack", description="Robust multiple-hypothesis 3D human tracking")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("info", help="print a model as JSON (dof, parameters and bounds, parts, nodes, joints)")
    p.add_argument("--model", default="human", help="human | arm | arm_left | path to a .urdf")
    p.add_argument("--compact", action="store_true", help="one line of JSON")
    p.set_defaults(func=cmd_info)
    p = sub.add_parser("render", help="render poses of the model into a sequence folder and a montage image")
    p.add_argument("--model", default="human", help="human | arm | arm_left | path to a .urdf")
    p.add_argument("--poses", help="poses JSON (see README); default: the built-in demo poses")
    p.add_argument("--demo", action="store_true", help="render the built-in demo poses (the default)")
    p.add_argument("--out", required=True, help="output sequence folder (frames/, camera.json, gt.json, init.json)")
    p.add_argument("--image", help="montage PNG path (default OUT/montage.png)")
    p.add_argument("--camera", help="camera.json to render through (default: 50° camera at the origin)")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--fov", type=float, default=50.0, help="horizontal field of view, degrees")
    p.add_argument("--distance", type=float, help="demo poses: root depth (m)")
    p.add_argument("--background", help="background image (default: procedural clutter)")
    p.add_argument("--noise", type=float, default=2.0, help="sensor noise sigma, grey levels")
    p.add_argument("--click-noise", type=float, default=0.0, help="noise (px) on the init.json clicks")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_render)

    def seq_args(p):
        p.add_argument("seq", help="sequence folder")
        p.add_argument("--video", help="video file instead of SEQ/frames or SEQ/video.*")
        p.add_argument("--camera", help="camera.json instead of SEQ/camera.json")
        p.add_argument("--frame", type=int, default=1, help="frame index (flow needs frame >= 1)")
        p.add_argument("--sigma", type=float, default=1.5, help="Gaussian smoothing before Sobel (pixels)")
        p.add_argument("--flow-preset", default="ultrafast", choices=["ultrafast", "fast", "medium"])

    p = sub.add_parser("features", help="write images of a frame's descriptors (like the paper's Fig. 2)")
    seq_args(p)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--background", default=None, metavar="auto|median|FILE",
                   help="also the foreground map against the empty scene (as track's --background; default: none)")
    p.set_defaults(func=cmd_features)
    p = sub.add_parser("cost-slice", help="plot the cost along parameters through a pose (like Figs. 5-6)")
    seq_args(p)
    p.add_argument("--model", default="human")
    p.add_argument("--param", required=True, help="parameter name(s), comma-separated")
    p.add_argument("--pose", help="poses JSON (default SEQ/poses.json of a rendered sequence)")
    p.add_argument("--range", type=float, default=20.0, help="half-range: degrees for angles, cm for translations")
    p.add_argument("--steps", type=int, default=41)
    p.add_argument("--robust", default="lorentzian", choices=["lorentzian", "leclerc", "gaussian"])
    p.add_argument("--edge-only", action="store_true", help="the edge-only cost used to score samples")
    p.add_argument("--out", required=True, help="output PNG")
    p.set_defaults(func=cmd_cost_slice)

    p = sub.add_parser("track", help="track a sequence (multiple-hypothesis tracker of Fig. 4)")
    p.add_argument("seq", help="sequence folder (frames/ or video.*, camera.json, init.json)")
    p.add_argument("--video", help="video file instead of SEQ's frames")
    p.add_argument("--camera", help="camera.json instead of SEQ/camera.json")
    p.add_argument("--init", help="init.json instead of SEQ/init.json")
    p.add_argument("--out", required=True, help="result.json")
    p.add_argument("--model", default="human", help="human | arm (follows the clicked arm) | arm_left | PATH")
    p.add_argument("--method", default="mht",
                   help="mht (default) | single (the optimiser alone) | css | condensation | apf")
    p.add_argument("--particles", type=int, help="condensation / apf: particles (per layer), default 200")
    p.add_argument("--layers", type=int, default=5, help="apf: annealing layers M")
    p.add_argument("--survival", type=float, default=0.5, help="apf: survival rate alpha per layer")
    p.add_argument("--diffusion", type=float, default=0.5,
                   help="particle diffusion sigma per frame (metric units: 0.5 = 0.05 rad, 2.5 cm)")
    p.add_argument("--pf-start", default="best", choices=["best", "pool"],
                   help="particles start as copies of the initial pool's best hypothesis, or of all its members")
    p.add_argument("--samples", type=int, default=3, help="css: samples per hypothesis")
    p.add_argument("--css-scale", type=float, default=4.0, help="css: covariance inflation (std factor)")
    p.add_argument("--flow-preset", default=None, choices=["ultrafast", "fast", "medium"],
                   help="OpenCV DIS optical-flow preset (default: medium for a body, ultrafast for an arm)")
    p.add_argument("--flow-refinement", type=int, default=None,
                   help="DIS variational refinement iterations (default: 0 with the body's default preset, "
                        "else the preset's own)")
    p.add_argument("--dynamics", type=float, default=None,
                   help="sigma (metric units) of a prior around each predicted pose (default 1; 0: none, the paper)")
    p.add_argument("--background", default=None, metavar="auto|median|none|FILE",
                   help="the empty scene, for foreground maps of each frame: 'median' (the per-pixel median of "
                        "the tracked frames: a static camera), 'auto' (that median if the camera is still and there "
                        "are 10 frames or more, else none), an image file of the frames' size, or 'none' (the paper); "
                        "the flow term then ignores nodes whose previous image point lay on the background "
                        "(default: auto)")
    p.add_argument("--foreground-edges", action="store_true",
                   help="with --background: edges on the outline of the foreground weigh as motion boundaries")
    p.add_argument("--colour-edges", action="store_true",
                   help="edges from the colour image's gradient (Di Zenzo) instead of the grey image's (the paper)")
    p.add_argument("--jumps", type=int, default=0,
                   help="mht: the best this many hypotheses also get their limbs' depth flips as samples each frame "
                        "(kinematic jumps; 0: none, the paper)")
    p.add_argument("--limb-search", type=int, default=None, metavar="N",
                   help="mht: the best hypothesis also gets N samples per limb (shoulder and elbow, hip and knee) that "
                        "redraw that limb's angles over its range, half around the current angles, half uniformly "
                        "(0: none, the paper and the default)")
    p.add_argument("--limb-sigma", type=float, default=None, metavar="RAD",
                   help="mht: σ of the limb search's draws around the current angles (default 0.5 rad)")
    p.add_argument("--estimate-by", choices=("cost", "score"), default=None,
                   help="mht: the frame's estimate is the optimised hypothesis of least full cost (the paper; an arm's default) or of "
                        "least sample score (edge-only cost plus the silhouette's and chamfer's shares; a body's default)")
    p.add_argument("--sample-metric", choices=("layout", "joints"), default=None,
                   help="mht: the metric W of the eigenproblem whose most uncertain directions are sampled: "
                        "layout (the parameter metric, the paper; an arm's default) or joints (the 3D joints' motion; "
                        "a body's default)")
    p.add_argument("--min-joint-separation", type=float, default=None,
                   help="mht: pruning also drops samples whose 3D joints lie within this many metres (RMS) "
                        "of a kept hypothesis' (default 0.02 for a body, 0 for an arm; 0: off, the paper)")
    p.add_argument("--estimate", choices=("frame", "lineage"), default="frame",
                   help="the per-frame estimate: frame (each frame's least-cost hypothesis, the paper, online) or "
                        "lineage (the history of the last frame's least-cost hypothesis, followed back through the "
                        "pool's parents once every frame is tracked: offline; mht and single)")
    p.add_argument("--flow-proposal", type=int, default=0,
                   help="mht: the pool's last row is replaced each frame by its first fitted to the observed flow "
                        "alone for this many iterations (0: none, the paper)")
    p.add_argument("--flow-support", type=float, default=0.0,
                   help="mht: the flow term weighs each body part by its edge support in the previous frame "
                        "to this power, so that a part that lost its limb is not held there by the flow "
                        "(0: off, the paper)")
    p.add_argument("--flow-seen", action=argparse.BooleanOptionalAction, default=None,
                   help="the flow term keeps only the nodes that were visible in the previous pose (a node "
                        "hidden there reads its occluder's flow; default: on for an arm, off for a body); "
                        "--no-flow-seen: every node, the paper")
    p.add_argument("--trial-scales", type=_scales, default=None, metavar="S,S,...",
                   help="mht and single: the optimiser's trial steps per iteration, as multiples of the damped "
                        "Newton step, linearised in one batched call; each hypothesis takes one of its accepted trials "
                        "(--trial-pick) (default: run.TRIAL_SCALES per model kind; 1: the one step of eq. 11)")
    p.add_argument("--arm-root", choices=("fixed", "translate", "free"), default="fixed",
                   help="an arm model's root after the initialisation: fixed (the paper's 7-DOF arm, a still "
                        "torso), translate (the shoulder's position tracked too: a torso that moves), free (the "
                        "torso's orientation too)")
    p.add_argument("--root-dynamics", type=float, default=0.0,
                   help="sigma (metric units, 1 = 5 cm) of the dynamical prior on the root's translation around "
                        "its predicted place, where it is tracked (a body; an arm with --arm-root translate or free; "
                        "default 0: --dynamics' sigma)")
    p.add_argument("--trial-pick", choices=("least", "first"), default="least",
                   help="with several --trial-scales: each hypothesis takes its accepted trial of least cost "
                        "(least) or the first accepted in the scales' order (first: a backtracking line search)")
    p.add_argument("--fb-relative", type=float, default=None,
                   help="alpha of a forward-backward flow threshold that grows with the motion (Sundaram et al. "
                        "2010): 1 - exp(-e^2 / (1 + alpha (|w|^2 + |w'|^2))) (default 0.03; 0: a fixed 1 px)")
    p.add_argument("--memory", type=float, default=0.0,
                   help="lambda: estimate = least discounted cost along a hypothesis' lineage (0: the paper)")
    p.add_argument("--k-occ", type=float, default=None,
                   help="eq. 5's k: an occluded node costs k times an unmatched one (default: 0.6 for an arm, "
                        "0.4 for a body; the cost's own default, 0.1, made hiding a limb nearly free)")
    p.add_argument("--sigma-flow", type=float, default=None,
                   help="sigma (pixels) of the flow term's error distribution (default: 9 for an arm, whose "
                        "ultrafast flow errs more on a fast limb; 3 for a body)")
    p.add_argument("--upright-sigma", type=float, default=None,
                   help="sigma (radians) of a body initialisation's pull of the root's pitch and roll to upright "
                        "(default 0.5; 5 before session 11: hardly any)")
    p.add_argument("--size-prior", type=float, default=None, metavar="S",
                   help="the size of the body the initialisation's proportion prior pulls to, a fraction of the "
                        "model's defaults (a monocular view cannot tell a body's size; default 0.9 for a body, "
                        "the median of the motion-capture skeletons, 1 for an arm; 0.55-1.45)")
    p.add_argument("--aspect-sigma", type=float, default=None, metavar="S",
                   help="σ (relative) of the initialisation's prior keeping each part's cross-section aspect "
                        "(depth / width) at the model's default, so that a size the first view cannot see "
                        "follows the one it can (default 0: none)")
    p.add_argument("--click-weight", action="append", default=None, metavar="JOINT=W",
                   help="weight of a clicked joint in a body's initialisation (repeatable; a click's squared "
                        "error times W; default: thorax=0.01 and head=0.01, whose placement on a body differs "
                        "between skeletons and annotators, the rest 1; naming any replaces those defaults)")
    p.add_argument("--init-pose-robust", type=float, default=None, metavar="C",
                   help="c of the initialisation's robust (Cauchy) pull of the joint angles to rest: quadratic "
                        "within about c sigma, logarithmic beyond, so that a pose far from rest (arms raised) "
                        "is not bent elsewhere to fit the clicks (default 3 for a body, 0 for an arm; "
                        "0: quadratic)")
    p.add_argument("--silhouette", type=float, default=None, metavar="W",
                   help="mht scores its samples with W x the silhouette mismatch too (the foreground no part "
                        "covers plus the background the model covers, against the empty scene of "
                        "--background) where the frames have a foreground map (default 0.1 for a body, 0 "
                        "for an arm; 0: the edge-only score, the paper's)")
    p.add_argument("--outline", type=float, default=None, metavar="W",
                   help="weight of the outline term (beyond the paper): where the frames have a foreground map, "
                        "each visible contour point also costs W/2 rho(e^2), e its distance along the normal to the "
                        "foreground's outline within 24 px (default 0: off; measured mixed, see the README)")
    p.add_argument("--spill", type=float, default=None, metavar="W",
                   help="weight of the spill term (beyond the paper): where the frames have a foreground map, "
                        "each visible interior node also costs W/2 rho(D^2), D its distance in pixels to the "
                        "foreground (0 on it), so that a limb drawn over the background is pushed back onto "
                        "the person (default 0: off)")
    p.add_argument("--chamfer", type=float, default=None, metavar="W",
                   help="weight of the chamfer term (beyond the paper): where the frames have a foreground map, "
                        "each point of the foreground's outline costs W/2 rho(e^2), e its distance along the "
                        "normal of the nearest visible contour point within 30 px (default 0: off; measured "
                        "mixed, see the README)")
    p.add_argument("--chamfer-score", type=float, default=None, metavar="W",
                   help="mht scores its samples with W x the chamfer term too (each point of the foreground's "
                        "outline to the sample's nearest contour) where the frames have a foreground map "
                        "(default 1 for a body, 0 for an arm; 0: none)")
    p.add_argument("--joint-offsets", choices=("on", "off"), default="on",
                   help="on (default): the reported joints carry offsets calibrated on the click frame, each "
                        "clicked joint of that frame's estimate moved onto its click by a 3D offset fixed in "
                        "the part that carries it, so that a body whose joint centres sit elsewhere in its "
                        "silhouette than the model's is reported at its own joints; off: the model's joints")
    p.add_argument("--offset-floor", type=float, default=None, metavar="PX",
                   help="click residuals are shrunk by this many pixels before they become offsets "
                        "(click noise; default 1)")
    p.add_argument("--max-offset", type=float, default=None, metavar="M",
                   help="the longest joint offset, metres (default 0.1)")
    p.add_argument("--proportions", default=None, metavar="FILE",
                   help="JSON object of the subject's known proportions (x_i names of the model -> value, metres "
                        "for lengths; any subset; or such an object under \"proportions\"), held instead of "
                        "fitted to the clicks")
    p.add_argument("--track-upright-sigma", type=float, default=None,
                   help="sigma (radians) of the same pull in the tracking cost (default 0: none)")
    p.add_argument("--pose-sigma", type=float, default=None,
                   help="sigma (radians) of the cost's pull of the joint angles to the rest pose, which picks the "
                        "less extreme of a limb's depth branches (default: 0.3 for an arm, 1 for a body; 0: none, the paper)")
    p.add_argument("--hypotheses", type=int, help="k (paper: 7 body, 3 arm)")
    p.add_argument("--directions", type=int, help="ns (paper: 3 body, 1 arm)")
    p.add_argument("--factor", type=int, help="pf (paper: 1)")
    p.add_argument("--iterations", type=int, default=6, help="optimiser iterations per frame")
    p.add_argument("--ftol", type=float, default=None,
                   help="mht and single: a hypothesis stops when an accepted step lowers its cost by less than "
                        "ftol (1 + |f|), and a frame's optimisation when all have (default: run.FTOL per model "
                        "kind; 1e-12: all --iterations)")
    p.add_argument("--velocity", type=float, default=1.0,
                   help="constant-velocity prediction of each hypothesis by its lineage's last motion, times this (0: none, as in the paper)")
    p.add_argument("--frames", help="A:B, frames to track (default all)")
    p.add_argument("--max-size", type=int, default=0,
                   help="track frames whose longer side exceeds this many pixels resampled to it, e.g. 640: faster on "
                        "large frames (joints2d and the overlay stay full size; 0, the default: full size)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--overlay", help="write the best hypothesis over each frame to this video (.mp4 or .avi)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--compile", action="store_true", help=COMPILE_HELP)
    p.set_defaults(func=cmd_track)

    p = sub.add_parser("evaluate", help="errors of a result.json against SEQ/gt.json")
    p.add_argument("result")
    p.add_argument("gt")
    p.add_argument("--plot", help="PNG of the error over time")
    p.add_argument("--per-frame", action="store_true", help="include per-frame errors in the JSON")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("proportions", help="fit the model's proportions to a subject's 3D joints (gt.json or BVH), "
                                           "for track --proportions")
    p.add_argument("--gt", help="a sequence's gt.json (joints3d, any rigid frame with y down, e.g. camera coordinates)")
    p.add_argument("--bvh", help="a BVH clip of the subject (CMU, Bandai Namco, FAIR skeletons; the head left out)")
    p.add_argument("--units", default="auto", help="the BVH's units: auto | m | cm | mm | inch | cmu")
    p.add_argument("--model", default="human", help="human | arm | arm_left | PATH")
    p.add_argument("--frames", type=int, default=6, help="frames fitted, spread over the clip (their median)")
    p.add_argument("--out", required=True, help="proportions.json to write")
    p.set_defaults(func=cmd_proportions)

    p = sub.add_parser("synth", help="render a BVH motion-capture clip (retargeted onto the model) into a sequence")
    p.add_argument("--bvh", required=True, help="BVH file (CMU, Bandai Namco, FAIR skeletons)")
    p.add_argument("--out", required=True, help="output sequence folder")
    p.add_argument("--distance", default="auto", help="camera distance (m), or auto: the whole motion in view")
    p.add_argument("--azimuth", type=float, default=0.0, help="camera azimuth (deg) about the vertical; 0: in front")
    p.add_argument("--elevation", type=float, default=0.3, help="camera height above the motion's centre (m)")
    p.add_argument("--step", type=int, help="frame step (default: file rate / 30, e.g. 4 for 120 fps)")
    p.add_argument("--start", type=int, help="first file frame (default 4 for CMU clips, else 0)")
    p.add_argument("--frames", type=int, help="at most this many output frames")
    p.add_argument("--background", help="background image (default ../shared/data's coffee photo, else clutter)")
    p.add_argument("--noise", type=float, default=2.5, help="sensor noise sigma, grey levels")
    p.add_argument("--mismatch", type=float, default=1.0, help="shape mismatch scale (0: the fitted shape; --body model only)")
    p.add_argument("--click-noise", type=float, default=2.0, help="uniform noise (± px) on init.json's clicks")
    p.add_argument("--units", default="auto", help="auto | m | cm | mm | inch | cmu")
    p.add_argument("--body", choices=("model", "skeleton"), default="model",
                   help="model: the tracker's body retargeted onto the clip; skeleton: a body that is not the "
                        "tracker's (capsules on the clip's own joints, build and clothes from --seed)")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--fov", type=float, default=50.0, help="horizontal field of view, degrees")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("compare", help="every method on every sequence and seed, the same initialisation; tables, plots")
    p.add_argument("seq", nargs="+", help="sequence folders with gt.json")
    p.add_argument("--methods", default="mht,single,css,condensation,apf")
    p.add_argument("--seeds", type=int, default=3, help="seeds per stochastic method")
    p.add_argument("--budget", default="evaluations", choices=["evaluations", "time", "none"],
                   help="give every method mht's cost evaluations (or wall time) per frame; none: defaults")
    p.add_argument("--sweep", default="1", help="budget factors for the accuracy-against-time plot, e.g. 0.5,1,2")
    p.add_argument("--frames", help="A:B, frames to track (default all)")
    p.add_argument("--layers", type=int, default=5, help="annealing layers of apf")
    p.add_argument("--iterations", type=int, default=6, help="optimiser iterations per frame (mht, single, css)")
    p.add_argument("--model", default="human",
                   help="human | arm (the arm each sequence's init.json clicks) | arm_left | PATH; k is the paper's")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--compile", action="store_true", help=COMPILE_HELP)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("experiment", help="the paper's §6 experiments: render, track, evaluate")
    p.add_argument("which", choices=["arm", "body"])
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--frames", type=int, help="sequence length (default 40 body, 60 arm)")
    p.add_argument("--methods", default="mht,single")
    p.add_argument("--background", help="background image (default ../shared/data's coffee photo, else clutter)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_experiment)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from .memory import keep_freed_memory_from_env
    keep_freed_memory_from_env()        # large pools reuse freed pages (TORCHTRACK_KEEP_MEMORY=0: malloc's defaults)
    if getattr(args, "compile", False):
        from . import fused
        fused.enable(True)
    try:
        return args.func(args)
    except InputError as e:
        print(f"torchtrack: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("torchtrack: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
