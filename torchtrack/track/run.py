"""Tracking a sequence end to end: read frames, initialise from the clicks, run the tracker,
write ``result.json`` (and an overlay video).

``result.json``::

    {"joints": [names], "joints3d": T x J x 3 (camera coordinates, m), "joints2d": T x J x 2 (px),
     "frames": [frame indices], "model": name,
     "parameters": {"names": [...], "values": T x D},           the per-frame estimate
     "hypotheses": [{"cost": [k], "sigmas": [k x ns], "x": [k x D], "parent": [k]}, ...]
                                                                 every frame's pool; parent[i]: the row
                                                                 of the previous frame's x that row i
                                                                 descends from (mht, single; null at
                                                                 the first frame and for css and the
                                                                 particle filters)
     "time_per_frame": [seconds, initialisation left out], "evaluations_per_frame": [hypotheses costed],
     "settings": {...}, "init": {...}, "init_seconds": s,
     "still_pixels": n,                                          with a background: the frame-0 pixels
                                                                 where it holds the body (``still_body``)
     "joint_offsets": {"names", "offsets_m": J x 3, "carriers", "clicked", "residual_px", "after_px",
                       "length_m"}}                              the offsets the reported joints carry
                                                                 (``offsets.fit_joint_offsets``; absent
                                                                 with ``joint_offsets=False``)

The parameters' root pose is in the gravity-aligned world of ``Camera.gravity_aligned``:
``settings["world_rotation"]`` Q maps camera.json's world to it (the identity for a y-down world).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import torch

from ..cost import CostConfig
from ..data.sequence import Sequence
from ..errors import InputError, read_image, read_json
from ..image import FeatureConfig, compute_features, median_background
from ..model import JOINTS15, BodyModel
from ..progress import Progress
from .hypotheses import MHTConfig, MultipleHypothesisTracker, carry
from .initialize import CLICK_WEIGHTS, InitConfig, initialize_from_clicks
from .offsets import fit_joint_offsets, offset_carriers, offset_joints
from .particles import CovarianceScaledTracker, CSSConfig, ParticleTracker, PFConfig

METHODS = ("mht", "single", "css", "condensation", "apf")
# the per-frame estimate: ``frame``, the least-cost hypothesis of each frame (Fig. 4, online);
# ``lineage``, the history of the last frame's least-cost hypothesis, followed back through the
# pool's parents once the sequence is tracked (offline; mht and single, whose pools have lineages)
ESTIMATES = ("frame", "lineage")
PAPER_DEFAULTS = {"arm": dict(hypotheses=3, directions=1, factor=1), "human": dict(hypotheses=7, directions=3, factor=1)}

# the DIS flow each model kind tracks with (preset, variational refinement iterations; None: the
# preset's own). Measured over 15 body sequences from motion capture: ``medium`` without
# refinement 13.0 -> 9.1 px mean 2D error against ``ultrafast`` (the refinement smooths away a
# fast hand's motion); on four arm sequences it was worse (25.0 -> 29.9 px) and slower.
FLOW_DEFAULTS = {"arm": ("ultrafast", None), "human": ("medium", 0)}

# σ (radians) of the cost's pull of the joint angles to the rest pose (``CostConfig.pose_sigma``)
# per model kind. Each limb bone has two depth branches with one image; the pull picks the less
# extreme. Arm: on the §6 arm experiment with seeds 0–3 (torso facing the camera) σ = 0 / 1 / 0.5
# / 0.3 / 0.2 / 0.15 gave 120 / 110 / 94 / 63 / 68 / 107 mm mean MPJPE. Body: on the 15 body
# sequences of scripts/track_set.py (ten, heldout) σ = 0 / 1 gave 138.2 / 132.5 mm, 8.0 / 7.2 px
# (0.5 and 2 worse); the real NTU clip's drinking arm is followed further (by eye).
POSE_DEFAULTS = {"arm": 0.3, "human": 1.0}

# k of eq. 5 (``CostConfig.k_occ``: an occluded node costs k ν_node, k < 1) per model kind, for
# tracking (and an arm's initialisation; a body's keeps the cost's default 0.1: at 0.4 the
# proportions test's forearm came out 5.3 % off). At 0.1 hiding a limb behind another part cost
# almost nothing, and fast limbs were "tracked" into hiding (one leg drawn over the other, the real
# leg left unexplained). Measured in session 9 with scripts/track_set.py --set all --jitter 1 (15
# body sequences, 4 arm sequences, each tracked twice): k = 0.1 / 0.4 gave bodies 138.1 / 134.2 mm,
# 8.64 / 7.48 px, 43 / 55 % of frames under 5 px (0.6: 137.8 mm, 7.78 px, 60 %); arms k = 0.1 / 0.6
# 60.0 / 53.6 mm, 3.93 / 3.40 px (0.4: 59.3 mm). The body keeps 0.4: at 0.6 nodes passing behind
# the other leg make a knee's cost jump by 37 % of its range in one degree (tests/test_cost.py).
OCCLUSION_DEFAULTS = {"arm": 0.6, "human": 0.4}

# σ (pixels) of the flow term's ρ (``CostConfig.sigma_flow``) per model kind. The arm's flow is DIS
# ``ultrafast`` (``FLOW_DEFAULTS``), whose error on a thin fast limb is about twice the body's
# ``medium`` (session 15, against the rendered truth at interior nodes: median 0.48 / 1.35 / 1.95 px
# for motions of 0–2 / 2–5 / 5–10 px, medium 0.24 / 0.66 / 1.71; both read a limb's motion short,
# ultrafast by 24–57 %, medium by 14–21 %), and at σ = 3 that short flow held the arm back where it
# turned fast (README, "The arm's flow σ"). Measured with
# scripts/track_set.py --set arms --jitter 2 --jitter-px 0.5 (4 arm sequences × 3 click sets): σ = 3
# / 9 gave 67.7 / 48.3 mm MPJPE, 6.73 / 4.55 px, 73 / 85 % of frames under 5 px (9 better in 10 of
# the 12 runs; 4.5, 6, 12, 18 tried once each: 57.2, 44.1, 61.0, 89.8 mm); on three other real
# backgrounds (scripts/arm_backgrounds.py, 6 sequences) 108.9 / 86.1 mm, 21.4 / 16.1 px; --set mocap_arms
# 136.8 / 141.0 mm, 29.6 / 29.5 px. The body keeps 3: on its four experiment seeds 9 gave 79.2 mm,
# 3.89 px against 78.7, 4.15 (one run each), no clear gain.
FLOW_SIGMA_DEFAULTS = {"arm": 9.0, "human": 3.0}


def tracking_cost(kind: str, **fields) -> CostConfig:
    """The ``CostConfig`` ``track`` uses for a model kind (``arm`` or ``human``): the per-kind
    defaults above (``POSE_DEFAULTS``, ``OCCLUSION_DEFAULTS``, ``FLOW_SIGMA_DEFAULTS``), then
    ``fields`` over them."""
    return CostConfig(**{"pose_sigma": POSE_DEFAULTS[kind], "k_occ": OCCLUSION_DEFAULTS[kind],
                         "sigma_flow": FLOW_SIGMA_DEFAULTS[kind], "flow_seen": FLOW_SEEN[kind], **fields})

# frames with a longer side above this are tracked resampled to it (``track_sequence(max_size=)``;
# 0: at their own size). Off by default: on five motion-capture clips rendered at 1280x960, tracking
# resampled to 640x480 was 1.8x faster but less accurate (mean MPJPE 93.6 -> 103.6 mm, 2D error
# 11.0 -> 11.2 px; better on two, worse on three), and the real NTU clip's arm by eye worse.
MAX_SIZE = 0

# pools of at most this many surface nodes in all (hypotheses or particles × the model's nodes) are
# tracked with the descriptors of the next frame computed in a background thread and torch on one
# thread (``track_sequence(pipeline=)``). Measured (`python scripts/bench.py --only track`, 2 cores):
# the arm (3 × 392 nodes, dispatch-bound) 13.9 -> 17.0–19.3 frames/s with the faster kinematics; the
# body (7 × 2472) lost with it in every thread split tried (4.1 -> 2.5–3.6 frames/s: its tensor
# operations use both cores).
PIPELINE_NODES = 5000
# the most frames ``track --background median`` takes its per-pixel median over (evenly spaced)
BACKGROUND_FRAMES = 48
# ``--background auto``: the fewest frames a median is taken over, and the median pixel flow (px a
# frame) under which the camera counts as still
BACKGROUND_MIN_FRAMES = 10
STILL_CAMERA_PX = 0.5
# what ``track`` takes the empty scene from when not told (``--background``; session 22: the median
# where the camera is still, measured in the README's *Session 22*)
BACKGROUND_DEFAULT = "auto"

# σ (metric units: 0.1 rad, 5 cm of root) of the Gaussian prior around each hypothesis' predicted
# pose while it is optimised (``MHTConfig.dynamics``; 0 is the paper). Session 8, every sequence
# tracked twice (`python scripts/track_set.py --out DIR --set all|bodies --jitter 1|2`, clicks moved
# by 0.001 px the second time): 0 / 1 gave the 15 body sequences 139.8 / 136.2 mm, 8.38 / 7.62 px,
# the four arm seeds 60.1 / 59.9 mm, 4.33 / 3.88 px, and the body experiment's four seeds (three
# runs each) 76.1 ± 6.0 / 72.0 ± 1.7 mm, 5.21 / 5.14 px: the sampled hypotheses no longer wander
# along the directions the image cannot fix.
DYNAMICS = 1.0

# α of the forward-backward flow test that grows with the motion (``FeatureConfig.fb_relative``,
# Sundaram, Brox & Keutzer 2010: κ = exp(−e² / (1 px² + α (|w|² + |ŵ|²)))), for tracking; a fixed
# 1 px threshold (α = 0, ``FeatureConfig``'s own default and ``torchtrack features``') gives a limb
# moving 10–20 px a frame a flow confidence near 0 wherever DIS's round trip errs by 2 px. Session
# 17, three runs per set (README, *Session 17*): the arm seeds 70.0 → 51.5 mm, 9.66 → 4.90 px; the
# foreign bodies 146.1 → 143.2 mm, 14.43 → 13.12 px; the body experiment's seeds level.
FB_RELATIVE = 0.03

# the reported joints' offsets calibrated on the click frame (``track_sequence(joint_offsets=)``,
# ``offsets.fit_joint_offsets``; session 24): click residuals are shrunk by OFFSET_FLOOR px (click
# noise) and an offset is at most MAX_OFFSET m. Measured on the foreign set (`python scripts/track_set.py
# --out DIR --set foreign`): 126.8 -> 125.0 mm, 9.67 -> 7.92 px, 29.1 -> 48.7 % of frames under 5 px
# (the README's *Session 24*).
OFFSET_FLOOR = 1.0
MAX_OFFSET = 0.1

# the weight of the silhouette mismatch in mht's sample scores (``MHTConfig.silhouette``), per model
# kind (session 24, README *Session 24*: on the foreign bodies 0 / 0.1 / 0.25 gave 7.92 / 6.55 / 7.00 px,
# on the body experiment's seeds 3.13 / 3.28 / 3.39 px). An arm's model covers the arm alone, not the
# person's foreground, so it scores without it.
SILHOUETTE = {"human": 0.1, "arm": 0.0}
# the weight of the chamfer term in mht's sample scores (``MHTConfig.chamfer_score``, ``Objective.
# chamfer_of``: the foreground's outline points to each sample's nearest contour), per model kind
# (session 26, README *Session 26*: over jittered clicks, 0 / 1 on the foreign bodies 6.99 / 6.67 px,
# 46.3 / 51.6 % of frames under 5 px; on the body experiment's seeds 3.43 / 3.54 px, 85.2 / 84.8 %).
# An arm's model covers the arm alone, so it scores without it, as without the silhouette.
CHAMFER_SCORE = {"human": 1.0, "arm": 0.0}
# the limb search's samples per limb (``MHTConfig.limb_search``: the best hypothesis's limbs redrawn
# over their ranges, session 28), per model kind, and its Gaussian half's σ (radians)
LIMB_SEARCH = {"human": 0, "arm": 0}
LIMB_SIGMA = 0.5
# what picks mht's per-frame estimate among the optimised pool (``MHTConfig.estimate_by``), per model kind
# (session 28, README *Session 28*): a body's by the sample score (its silhouette and chamfer shares see a
# limb the full cost prefers lost): over jittered clicks the foreign bodies 108.7 → 107.4 mm, 7.61 → 7.33 px,
# 48.2 → 51.0 % of frames under 5 px, the body experiment's seeds 72.1 → 71.7 mm, 3.16 → 3.12 px,
# 87.7 → 88.7 %; an arm's score is its edge-only cost alone (no foreground shares), not measured: the paper's
ESTIMATE_BY = {"human": "score", "arm": "cost"}

# whether the flow term keeps only the nodes the previous pose showed (``CostConfig.flow_seen``: a
# node hidden there reads its occluder's flow at its previous image point), per model kind, for
# tracking; ``CostConfig``'s own default stays the paper's every node. Session 18 (README, *Session
# 18*): the arm seeds over four click sets 58.0 → 49.1 mm, 6.38 → 4.23 px (the lost seed better from
# all four); for a body level on three sets (the body experiment's seeds, the foreign bodies,
# heldout) and worse on one run of ``ten``'s bodies (130.7 → 136.7 mm, 8.15 → 8.91 px): off there.
FLOW_SEEN = {"arm": True, "human": False}
# the optimiser's trial steps per iteration (``OptimOptions.trial_scales``, ``--trial-scales``): the
# damped Newton step and its half, linearised in one batched call (a parallel backtracking line
# search; session 19). Measured with scripts/track_set.py --set arms --jitter 2 (4 arm sequences × 3
# click sets): (1,) 52.1 ± 5.1 mm, 4.88 px; (1, 0.5) 41.2 ± 2.9 mm, 2.45 px (the seed that loses its
# arm, arm_s2, better from all three click sets: 109.7 / 70.5 / 111.8 → 54.2 / 69.7 / 39.9 mm).
TRIAL_SCALES = {"arm": (1.0, 0.5), "human": (1.0,)}
# the optimiser's relative decrease test (``OptimOptions.ftol``, ``--ftol``): a hypothesis whose
# accepted step lowers its cost by less than ftol (1 + |f|) stops, and the frame's optimisation ends
# when all have (1e-12: effectively never before ``iterations``)
FTOL = {"arm": 1e-12, "human": 1e-12}
# the settings of mht's and single's optimiser runs, which css and the particle filters do not use
OPTIMISER_SETTINGS = ("trial_scales", "trial_pick", "ftol")
# the metric of the eigenproblem whose most uncertain directions mht samples
# (``MHTConfig.sample_metric``; ``track --sample-metric``; ``layout`` is the paper's) and the
# separation of the kept hypotheses' 3D joints (``MHTConfig.min_joint_separation``, metres RMS;
# 0 is the paper's): a body samples the directions that move its joints most and keeps a pool
# that differs in its joints (session 16, README "A pool that differs in its joints")
SAMPLE_METRIC_DEFAULTS = {"arm": "layout", "human": "joints"}
JOINT_SEPARATION_DEFAULTS = {"arm": 0.0, "human": 0.02}


def paper_defaults(name: str) -> dict:
    """The paper's k, ns, pf for a model name (arm models: the arm's; else the body's)."""
    return PAPER_DEFAULTS["arm" if str(name).startswith("arm") else "human"]


def choose_model(model: str, init) -> str:
    """``arm`` follows the arm whose shoulder, elbow and wrist are clicked (``arm`` or ``arm_left``)."""
    if model != "arm":
        return model
    sides = [s for s in "rl" if all(f"{s}_{j}" in init.joints2d for j in ("shoulder", "elbow", "wrist"))]
    if not sides:
        raise InputError("--model arm needs clicks of a shoulder, an elbow and a wrist of one side "
                         f"(r_ or l_); init.json has {', '.join(init.joints2d)}", None, "joints2d")
    return "arm" if sides[0] == "r" else "arm_left"


def parse_frames(spec: str | None, n: int) -> range:
    if not spec:
        return range(n)
    try:
        a, b = (spec.split(":") + [""])[:2]
        a = int(a) if a else 0
        b = int(b) if b else n
    except ValueError:
        raise InputError(f"expected A:B, got '{spec}'", None, "--frames") from None
    if not 0 <= a < b <= n:
        raise InputError(f"range {a}:{b} is not within the {n} frames", None, "--frames")
    return range(a, b)


def track_sequence(seq_path, model: str = "human", method: str = "mht", hypotheses: int | None = None,
                   directions: int | None = None, factor: int | None = None, frames: str | None = None,
                   seed: int = 0, video=None, camera=None, init=None, overlay=None, iterations: int = 6,
                   progress: bool = True, cost: CostConfig | None = None, velocity: float = 1.0,
                   particles: int | None = None, layers: int = 5, survival: float = 0.5, diffusion: float = 0.5,
                   samples: int = 3, css_scale: float = 4.0, init_cache: dict | None = None,
                   flow_preset: str | None = None, flow_refinement: int | None = None, dynamics: float | None = None, memory: float = 0.0, jumps: int = 0,
                   flow_proposal: int = 0, fb_relative: float | None = None, estimate: str = "frame",
                   sample_flow_from: str = "parent", flow_support: float = 0.0, flow_seen: bool | None = None,
                   trial_scales: tuple | None = None, trial_pick: str = "least", arm_root: str = "fixed",
                   root_dynamics: float = 0.0, ftol: float | None = None,
                   pf_start: str = "best", pose_sigma: float | None = None, max_size: int = MAX_SIZE,
                   k_occ: float | None = None, upright_sigma: float | None = None,
                   track_upright_sigma: float | None = None,
                   pipeline: bool | None = None, colour_edges: bool = False,
                   proportions: dict | None = None, proportions_source=None,
                   size_prior: float | None = None, sigma_flow: float | None = None, aspect_sigma: float | None = None,
                   sample_metric: str | None = None, min_joint_separation: float | None = None,
                   background: str | None = None, foreground_edges: bool = False,
                   init_pose_robust: float | None = None, joint_offsets: bool = True,
                   offset_floor: float | None = None, max_offset: float | None = None,
                   silhouette: float | None = None, outline: float | None = None, spill: float | None = None,
                   click_weights: dict | None = None,
                   chamfer: float | None = None, chamfer_score: float | None = None,
                   limb_search: int | None = None, limb_sigma: float | None = None,
                   estimate_by: str | None = None) -> dict:
    """Track ``seq_path`` (a sequence folder) and return the result dict (see the module doc).

    ``method``: ``mht`` (Fig. 4), ``single`` (the optimiser alone), ``css`` (covariance scaled
    sampling: ``samples`` per hypothesis, covariance × ``css_scale``²), ``condensation`` or
    ``apf`` (``particles`` per layer, default 200; ``layers``, ``survival`` α, ``diffusion`` σ_0
    in metric units; no velocity prediction: the diffusion is their motion model).
    ``init_cache``: a dict shared between calls on the same sequence, so that every method starts
    from the same initialisation (``torchtrack compare``).
    ``pose_sigma``: σ (radians) of the cost's pull of the joint angles to the rest pose
    (``CostConfig.pose_sigma``; default ``POSE_DEFAULTS`` per model kind: 0.3 for an arm, 1 for a
    body; or ``cost``'s when ``cost`` is given).
    ``k_occ``: eq. 5's k, an occluded node costs k ν_node (``CostConfig.k_occ``; default
    ``OCCLUSION_DEFAULTS`` per model kind: 0.6 for an arm, 0.4 for a body; or ``cost``'s).
    ``sigma_flow``: σ (pixels) of the flow term (``CostConfig.sigma_flow``; default
    ``FLOW_SIGMA_DEFAULTS`` per model kind: 9 for an arm, 3 for a body; or ``cost``'s).
    ``upright_sigma``: σ (radians) of the initialisation's pull of the root's pitch and roll to
    upright (``InitConfig.upright_sigma``; default ``initialize.BODY_UPRIGHT_SIGMA`` = 0.5 for a body; an arm's
    torso is held upright anyway).
    ``track_upright_sigma``: σ (radians) of the same pull in the tracking cost
    (``CostConfig.upright_sigma``; default 0: none).
    ``max_size``: frames whose longer side exceeds this many pixels are tracked resampled to it
    (the camera and clicks with them; ``joints2d`` and the overlay stay in the frames' own pixels;
    0, the default: track at full size; see ``MAX_SIZE``).
    ``dynamics``: σ (metric units) of a Gaussian prior around each hypothesis' predicted pose while
    it is optimised (mht, single; default ``DYNAMICS`` = 1; 0: none, as the paper).
    ``background``: ``median`` (the per-pixel median of the tracked frames, ``median_background``),
    ``auto`` (that median where the camera is still and there are enough frames, ``scene_background``),
    the path of an image of the empty scene at the frames' size, or ``none`` (the paper): each
    frame gets foreground maps against it (``foreground_map``), which the cost reads
    (``CostConfig.flow_foreground``; a body that stood still at frame 0 keeps its flow there,
    ``still_body``); None: ``BACKGROUND_DEFAULT`` (``auto``). ``foreground_edges``: with a background, edges on the
    foreground's outline weigh as motion boundaries too (``FeatureConfig.foreground_edges``).
    ``pipeline``: compute the next frame's descriptors in a background thread while this one is
    tracked, torch on one thread meanwhile (default: for pools of at most ``PIPELINE_NODES`` nodes
    in all, i.e. the arm's; ``settings["pipeline"]`` says which ran). The results are the same.
    ``colour_edges``: the edge term reads the colour image's gradient (``FeatureConfig.colour_edges``,
    Di Zenzo's) rather than the grey image's (the default, the paper's).
    ``proportions``: the subject's known proportions (x_i name → value, any subset; e.g. from
    ``torchtrack.ik.fit_proportions``), made the model's defaults (``BodyModel.set_proportions``;
    ``proportions_source`` is the file named in its errors) and held through the initialisation
    (``InitConfig.hold_proportions``) and the tracking; None: fitted to the clicks (§5).
    ``size_prior``: the body size the initialisation's proportion prior pulls to, a fraction of
    the model's defaults (``InitConfig.size``; default ``initialize.BODY_SIZE`` = 0.9 for a body,
    1 for an arm; a monocular view cannot tell a body's size, so this sets its depth).
    ``aspect_sigma``: σ (relative) of the initialisation's prior keeping each part's cross-section
    aspect a2 / a1 at the model's default (``InitConfig.aspect_sigma``; default
    ``initialize.ASPECT_SIGMA``; 0: none).
    ``init_pose_robust``: c of the initialisation's robust (Cauchy) pull of the joint angles to
    rest (``InitConfig.pose_robust``; default ``initialize.BODY_POSE_ROBUST`` = 3 for a body, 0 for
    an arm; 0: quadratic, as before session 23).
    ``silhouette``: the weight of the silhouette mismatch (``Objective.silhouette_of``) in mht's
    sample scores where the frames have a foreground map (``MHTConfig.silhouette``; default
    ``SILHOUETTE`` per model kind; 0: the edge-only score, the paper's).
    ``outline``: the weight of the outline term in the cost (``CostConfig.outline_weight``: each
    visible contour point pulled to the foreground's outline along its normal where the frames have
    a foreground map; None: the cost's own, 0, off; session 26 measured it mixed).
    ``click_weights``: joint name → weight of that click in a body's initialisation
    (``InitConfig.click_weights``; None: ``initialize.CLICK_WEIGHTS``, the thorax and head at 0.01;
    names must be the 15 joints', weights finite and ≥ 0).
    ``spill``: the weight of the spill term in the cost (``CostConfig.spill_weight``: each visible
    interior node on the background pushed back onto the foreground, by its distance to it, where
    the frames have a foreground map; default ``SPILL`` per model kind; 0: off).
    ``chamfer``: the weight of the chamfer term (``CostConfig.chamfer_weight``: the foreground's
    outline points each pulling the nearest visible contour; None: the cost's own, 0, off).
    ``chamfer_score``: the weight of that term in mht's sample scores only (``MHTConfig.chamfer_score``,
    ``Objective.chamfer_of``; default ``CHAMFER_SCORE`` per model kind, 1 for a body, 0 for an arm;
    0: none).
    ``joint_offsets``: the reported joints (``joints3d``, ``joints2d``, the overlay's) carry offsets
    calibrated on the click frame, where each clicked joint of the frame's estimate is moved onto
    its click by a small 3D offset fixed in the part that carries it
    (``offsets.fit_joint_offsets``; the result's ``joint_offsets`` holds them); they change the
    reported joints only, not the poses tracked. ``offset_floor`` (px; default ``OFFSET_FLOOR`` = 1):
    each click residual is shrunk by this much first (click noise); ``max_offset`` (m; default
    ``MAX_OFFSET`` = 0.1): the longest offset. False: the model's own joint centres, as before
    session 24.
    ``estimate``: ``frame`` (each frame's least-cost hypothesis, Fig. 4) or ``lineage`` (offline:
    the history of the last frame's least-cost hypothesis, followed back through the pool's
    parents; ``estimate_rows`` and ``estimate_cost`` in the result say which row of each frame's
    pool it took; mht and single only).
    ``flow_proposal``: mht replaces its pool's last row each frame by its first fitted to the flow
    alone for this many iterations (``MHTConfig.flow_proposal``; 0: none).
    ``fb_relative``: α of the forward-backward threshold that grows with the motion
    (``FeatureConfig.fb_relative``; default ``FB_RELATIVE`` = 0.03; 0: a fixed 1 px, the paper's).
    ``sample_flow_from``: whose image points a kept sample's flow term moves (``parent``, its
    optimum; ``own``, its own pose; ``MHTConfig.sample_flow_from``).
    ``flow_support``: mht's flow term weighs each part of a hypothesis's previous pose by that
    part's edge support there to this power (``MHTConfig.flow_support``; 0: off).
    ``flow_seen``: the flow term keeps only the nodes the previous pose showed
    (``CostConfig.flow_seen``; default ``FLOW_SEEN`` per model kind, on for an arm and off for a body,
    or ``cost``'s; False: every node, the paper).
    ``trial_scales``: mht's and single's optimiser tries these multiples of each damped Newton step
    in one batched call and takes each hypothesis's accepted trial of least cost
    (``OptimOptions.trial_scales``; default ``TRIAL_SCALES`` per model kind: (1, 0.5) for an arm,
    (1,) for a body; (1,): the one step of eq. 11).
    ``arm_root``: what an arm model tracks of its root after the initialisation: ``fixed`` (the
    paper's 7-DOF arm, the shoulder's place and the torso's orientation held), ``translate`` (the
    shoulder's position tracked too, for a torso that moves), ``free`` (the whole root).
    ``root_dynamics``: σ (metric units; 1 = 5 cm) of mht's dynamical prior on the root's
    translation, where it is tracked (``MHTConfig.root_dynamics``; 0: ``dynamics``' σ).
    ``flow_preset`` / ``flow_refinement``: the DIS optical flow (``FLOW_DEFAULTS`` per model kind
    when the preset is not given: a body ``medium`` without variational refinement, an arm
    ``ultrafast``; a preset given alone keeps its own refinement)."""
    if method not in METHODS:
        raise InputError(f"unknown method '{method}' (known: {', '.join(METHODS)})", None, "--method")
    dynamics = DYNAMICS if dynamics is None else dynamics
    checks = [("--particles", particles is None or particles >= 1, particles), ("--layers", layers >= 1, layers),
              ("--survival", 0 < survival < 1, survival), ("--diffusion", diffusion >= 0, diffusion),
              ("--samples", samples >= 1, samples), ("--css-scale", css_scale > 0, css_scale),
              ("--dynamics", dynamics >= 0, dynamics), ("--memory", 0 <= memory < 1, memory),
              ("--iterations", iterations >= 1, iterations), ("--jumps", jumps >= 0, jumps),
              ("--estimate-by", estimate_by in (None, "cost", "score"), estimate_by),
              ("--limb-search", limb_search is None or limb_search >= 0, limb_search),
              ("--limb-sigma", limb_sigma is None or (math.isfinite(limb_sigma) and limb_sigma > 0), limb_sigma),
              ("--estimate", estimate in ESTIMATES, estimate),
              ("--sample-flow-from", sample_flow_from in ("parent", "own"), sample_flow_from),
              ("--flow-proposal", flow_proposal >= 0, flow_proposal),
              ("--flow-support", flow_support >= 0, flow_support),
              ("--trial-pick", trial_pick in ("least", "first"), trial_pick),
              ("--arm-root", arm_root in ("fixed", "translate", "free"), arm_root),
              ("--root-dynamics", root_dynamics >= 0, root_dynamics),
              ("--ftol", ftol is None or (math.isfinite(ftol) and ftol >= 0), ftol),
              ("--trial-scales", trial_scales is None or (len(trial_scales) >= 1 and all(
                  isinstance(t, (int, float)) and math.isfinite(t) and t > 0 for t in trial_scales)), trial_scales),
              ("--fb-relative", fb_relative is None or fb_relative >= 0, fb_relative),
              ("--flow-preset", flow_preset in (None, "ultrafast", "fast", "medium"), flow_preset),
              ("--flow-refinement", flow_refinement is None or flow_refinement >= 0, flow_refinement),
              ("--pf-start", pf_start in ("best", "pool"), pf_start),
              ("--pose-sigma", pose_sigma is None or pose_sigma >= 0, pose_sigma),
              ("--k-occ", k_occ is None or k_occ >= 0, k_occ),
              ("--sigma-flow", sigma_flow is None or sigma_flow > 0, sigma_flow),
              ("--upright-sigma", upright_sigma is None or upright_sigma > 0, upright_sigma),
              ("--size-prior", size_prior is None or 0.55 <= size_prior <= 1.45, size_prior),
              ("--aspect-sigma", aspect_sigma is None or aspect_sigma >= 0, aspect_sigma),
              ("--init-pose-robust", init_pose_robust is None or (math.isfinite(init_pose_robust)
                                                                  and init_pose_robust >= 0), init_pose_robust),
              ("--offset-floor", offset_floor is None or (math.isfinite(offset_floor) and offset_floor >= 0),
               offset_floor),
              ("--silhouette", silhouette is None or (math.isfinite(silhouette) and silhouette >= 0), silhouette),
              ("--outline", outline is None or (math.isfinite(outline) and outline >= 0), outline),
              ("--spill", spill is None or (math.isfinite(spill) and spill >= 0), spill),
              ("--chamfer", chamfer is None or (math.isfinite(chamfer) and chamfer >= 0), chamfer),
              ("--chamfer-score", chamfer_score is None or (math.isfinite(chamfer_score) and chamfer_score >= 0),
               chamfer_score),
              ("--max-offset", max_offset is None or (math.isfinite(max_offset) and max_offset >= 0), max_offset),
              ("--track-upright-sigma", track_upright_sigma is None or track_upright_sigma >= 0, track_upright_sigma),
              ("--max-size", isinstance(max_size, int) and max_size >= 0, max_size),
              ("--sample-metric", sample_metric in (None, "layout", "joints"), sample_metric),
              ("--min-joint-separation", min_joint_separation is None or min_joint_separation >= 0,
               min_joint_separation)]
    for opt, ok, v in checks:
        if not ok or (isinstance(v, float) and v != v):
            raise InputError(f"invalid value {v!r}", None, opt)
    if click_weights is not None:
        for k, v in click_weights.items():
            if k not in JOINTS15:
                raise InputError(f"unknown joint {k!r} (known: {', '.join(JOINTS15)})", None, "--click-weight")
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"invalid weight {v!r} for {k}", None, "--click-weight")
    if estimate == "lineage" and method not in ("mht", "single"):
        raise InputError(f"'lineage' needs --method mht or single (the {method} pool has no lineages)", None,
                         "--estimate")
    torch.manual_seed(seed)
    seq = Sequence(seq_path, video=video, camera=camera)
    # the model stands upright along world −y: track in that world, whatever camera.json's is
    # (joints3d, joints2d are camera-frame and do not change; the parameters' root is in it)
    cam, world_q = seq.camera.gravity_aligned()
    seq.frame(0)                                   # frames must match the camera before clicks are read
    from ..data.sequence import check_joint_names, load_init
    init_path = Path(init) if init else seq.path / "init.json"
    ini = load_init(init_path, None, cam)
    # the working size: frames larger than max_size are tracked resampled (faster; the cost's pixel
    # parameters, the edge window, σ's, the z-buffer, were chosen on frames of 640 × 480)
    work = min(1.0, max_size / max(cam.width, cam.height)) if max_size else 1.0
    size = (max(1, round(cam.width * work)), max(1, round(cam.height * work)))
    cam_full, cam = cam, (cam.resized(*size) if work < 1 else cam)
    if work < 1:
        ini.joints2d = {k: cam_full.resample_pixels(uv, *size) for k, uv in ini.joints2d.items()}
    name = choose_model(model, ini)
    m = BodyModel(name)
    if proportions is not None:
        m.set_proportions(proportions, proportions_source)
    kind = "arm" if name.startswith("arm") else "human"     # the paper's k, ns, pf, the flow, the free columns
    if kind == "arm":                              # an arm uses its own clicks; the others must be body joints
        check_joint_names(ini, list(JOINTS15), init_path)
        body_clicks = {k: v for k, v in ini.joints2d.items() if k not in m.joint_names}   # the torso's
        ini.joints2d = {k: v for k, v in ini.joints2d.items() if k in m.joint_names}
    else:
        body_clicks = None
        check_joint_names(ini, m.joint_names, init_path)
    if len(ini.joints2d) < 3:
        raise InputError(f"at least 3 clicked joints are needed, got {len(ini.joints2d)}",
                         init_path, "joints2d")
    rng = parse_frames(frames, len(seq))
    if ini.frame != rng.start:
        raise InputError(f"the clicks are on frame {ini.frame} but tracking starts at frame {rng.start}",
                         init_path, "frame")
    d = PAPER_DEFAULTS[kind]
    if flow_preset is None:
        flow_preset, default_refinement = FLOW_DEFAULTS[kind]
        flow_refinement = default_refinement if flow_refinement is None else flow_refinement
    if cost is None:
        cost = tracking_cost(kind)
    if sigma_flow is not None:
        cost = replace(cost, sigma_flow=sigma_flow)
    if pose_sigma is not None:
        cost = replace(cost, pose_sigma=pose_sigma)
    if k_occ is not None:
        cost = replace(cost, k_occ=k_occ)
    if flow_seen is not None:
        cost = replace(cost, flow_seen=bool(flow_seen))
    if track_upright_sigma is not None:
        cost = replace(cost, upright_sigma=track_upright_sigma)
    if outline is not None:
        cost = replace(cost, outline_weight=float(outline))
    if chamfer is not None:
        cost = replace(cost, chamfer_weight=float(chamfer))
    if spill is not None:
        cost = replace(cost, spill_weight=float(spill))
    # the initialisation's cost: an arm's takes the tracking k, a body's keeps the defaults (k = 0.1)
    init_cost = CostConfig(k_occ=cost.k_occ) if kind == "arm" else None
    init_cfg = InitConfig(upright_sigma=upright_sigma, hold_proportions=proportions is not None, size=size_prior,
                          aspect_sigma=aspect_sigma, pose_robust=init_pose_robust,
                          click_weights=None if click_weights is None else dict(click_weights))
    cfg = MHTConfig(hypotheses=hypotheses or d["hypotheses"], directions=directions or d["directions"],
                    factor=factor or d["factor"], iterations=iterations, sample=method == "mht", velocity=velocity,
                    dynamics=dynamics, memory=memory, jumps=jumps, flow_proposal=flow_proposal,
                    sample_flow_from=sample_flow_from, flow_support=flow_support,
                    trial_scales=tuple(float(t) for t in (TRIAL_SCALES[kind] if trial_scales is None else trial_scales)),
                    trial_pick=trial_pick, root_dynamics=root_dynamics,
                    ftol=float(FTOL[kind] if ftol is None else ftol),
                    sample_metric=sample_metric or SAMPLE_METRIC_DEFAULTS[kind],
                    min_joint_separation=float(JOINT_SEPARATION_DEFAULTS[kind] if min_joint_separation is None
                                               else min_joint_separation),
                    silhouette=float(SILHOUETTE[kind] if silhouette is None else silhouette),
                    chamfer_score=float(CHAMFER_SCORE[kind] if chamfer_score is None else chamfer_score),
                    limb_search=int(LIMB_SEARCH[kind] if limb_search is None else limb_search),
                    limb_sigma=float(LIMB_SIGMA if limb_sigma is None else limb_sigma), seed=int(seed),
                    estimate_by=ESTIMATE_BY[kind] if estimate_by is None else estimate_by)
    if method == "single":
        cfg.hypotheses = 1
    particle = method in ("condensation", "apf")
    if particle:
        cfg.velocity = 0.0
    gen = torch.Generator().manual_seed(seed)
    # the arm's root (the shoulder's place and the torso's orientation) is fixed after the
    # initialisation: the paper's 7-DOF arm (``arm_root="fixed"``); ``translate`` also tracks the
    # shoulder's position (a torso that moves), ``free`` the whole root; the body tracks all of x_a
    free = m.layout.mask("x_a") if kind != "arm" else {
        "fixed": m.layout.mask("joint"),
        "translate": m.layout.mask("joint") | m.layout.root_translation(),
        "free": m.layout.mask("x_a")}[arm_root]
    if method == "css":
        tracker = CovarianceScaledTracker(m, cam, CSSConfig(hypotheses=cfg.hypotheses, samples=samples, scale=css_scale,
                                                            iterations=iterations), cost, free=free, generator=gen)
    elif particle:
        pcfg = PFConfig(particles=particles or 200, layers=layers, survival=survival, diffusion=diffusion,
                        hypotheses=cfg.hypotheses, start=pf_start)
        tracker = ParticleTracker(m, cam, method, pcfg, cost, free=free, generator=gen)
    else:
        tracker = MultipleHypothesisTracker(m, cam, cfg, cost, free=free)
    fcfg = FeatureConfig(flow_preset=flow_preset, flow_refinement=flow_refinement, colour_edges=bool(colour_edges),
                         foreground_edges=bool(foreground_edges),
                         fb_relative=FB_RELATIVE if fb_relative is None else fb_relative)
    if background is None:
        background = BACKGROUND_DEFAULT
    offset_floor = OFFSET_FLOOR if offset_floor is None else float(offset_floor)
    max_offset = MAX_OFFSET if max_offset is None else float(max_offset)
    scene, scene_used = scene_background(seq, rng, background, size if work < 1 else None)
    out = {"model": m.name, "joints": m.joint_names, "frames": [], "joints3d": [], "joints2d": [],
           "parameters": {"names": m.layout.names, "values": []}, "hypotheses": [], "time_per_frame": [],
           "settings": {"method": method, "hypotheses": cfg.hypotheses, "directions": cfg.directions,
                        "factor": cfg.factor, "iterations": cfg.iterations, "velocity": cfg.velocity, "seed": seed,
                        "frames": [rng.start, rng.stop], "robust": cost.robust, "pose_sigma": cost.pose_sigma,
                        "k_occ": cost.k_occ, "sigma_flow": cost.sigma_flow, "upright_sigma": init_cfg.upright(m),
                        "track_upright_sigma": cost.upright_sigma,
                        "flow_preset": flow_preset, "flow_refinement": flow_refinement,
                        "colour_edges": bool(colour_edges), "dynamics": dynamics, "memory": memory, "jumps": jumps,
                        "flow_proposal": flow_proposal, "fb_relative": fcfg.fb_relative, "estimate": estimate,
                        "sample_flow_from": sample_flow_from, "flow_support": flow_support,
                        "flow_seen": cost.flow_seen, "trial_scales": list(cfg.trial_scales), "trial_pick": cfg.trial_pick,
                        "ftol": cfg.ftol,
                        "arm_root": arm_root if kind == "arm" else None, "root_dynamics": root_dynamics,
                        "sample_metric": cfg.sample_metric, "min_joint_separation": cfg.min_joint_separation,
                        "silhouette": cfg.silhouette, "chamfer_score": cfg.chamfer_score, "outline": cost.outline_weight,
                        "chamfer": cost.chamfer_weight, "spill": cost.spill_weight,
                        "limb_search": cfg.limb_search, "limb_sigma": cfg.limb_sigma, "estimate_by": cfg.estimate_by,
                        "world_rotation": world_q.double().tolist(),
                        "max_size": max_size, "work_size": list(size),
                        "proportions": None if proportions is None else dict(proportions),
                        "size_prior": init_cfg.body_size(m), "aspect_sigma": init_cfg.aspect(m),
                        "init_pose_robust": init_cfg.robust_pose(m),
                        "click_weights": None if m.is_arm else dict(init_cfg.click_weights if init_cfg.click_weights
                                                                    is not None else CLICK_WEIGHTS),
                        "joint_offsets": bool(joint_offsets), "offset_floor": offset_floor,
                        "max_offset": max_offset,
                        "background": background, "background_used": scene_used,
                        "flow_foreground": cost.flow_foreground,
                        "foreground_edges": bool(foreground_edges)}}
    if method == "css":
        out["settings"].update(samples=samples, css_scale=css_scale)
        for key in (*OPTIMISER_SETTINGS, "silhouette", "chamfer_score"):   # CSS runs its own optimiser settings and scores
            out["settings"].pop(key)
    if particle:
        out["settings"].update(particles=pcfg.particles, layers=layers if method == "apf" else 1,
                               survival=survival, diffusion=diffusion, velocity=0.0, start=pf_start)
        for key in ("directions", "factor", "sample_metric", "min_joint_separation", "flow_support", "silhouette",
                    "chamfer_score", *OPTIMISER_SETTINGS):                         # mht's (and single's) alone
            out["settings"].pop(key)
    out["evaluations_per_frame"] = []
    writer = None
    pool, prev_pool, last, velocity, pool_score = None, None, None, None, None
    lineage = None                                # the previous frame's row each pool row descends from
    pools = []                                    # every frame's optimised pool (unrounded)
    offsets = None                                # (J, 3) the reported joints' offsets (``joint_offsets``)
    still = None                                  # (H, W) bool: where the background holds the body (``still_body``)
    deferred = estimate == "lineage"              # the estimate (and its overlay) once every frame is in
    camd = cam_full.to(dtype=m.dtype)             # the output's pixels: the frames' own
    # small pools are dispatch-bound on one core: the next frame's descriptors are then computed in
    # a background thread on the other, and torch keeps to one thread (``PIPELINE_NODES``)
    n_rows = (pcfg.particles if particle else cfg.hypotheses) * m.n_nodes
    threaded = n_rows <= PIPELINE_NODES if pipeline is None else bool(pipeline)
    out["settings"]["pipeline"] = threaded
    threads = torch.get_num_threads()
    if threaded and m.device.type == "cpu":
        torch.set_num_threads(1)
    frames_in = None
    try:
        with Progress(len(rng), f"track ({method}, k={cfg.hypotheses})", enabled=progress) as bar:
            frames_in = _prefetch(seq.frames(rng.start, rng.stop), None if work == 1 else size, fcfg, threaded,
                                  scene)
            for t in rng:
                t0 = time.perf_counter()                  # the wait for this frame's descriptors counts
                item = next(frames_in, None)
                if item is None:
                    break
                full, _, feats = item
                if pool is None:
                    ti = time.perf_counter()
                    # one initialisation for every method: the paper's pool size (or more), cut to k
                    k_init = max(cfg.hypotheses, d["hypotheses"])
                    key = (name, k_init, rng.start, None if init_cost is None else init_cost.k_occ, init_cfg.upright(m),
                           init_cfg.body_size(m), init_cfg.aspect(m), init_cfg.robust_pose(m),
                           None if proportions is None else tuple(sorted(proportions.items())))
                    if init_cache is not None and key in init_cache:
                        pool, info = init_cache[key]
                        pool = pool.clone()
                    else:
                        pool, info = initialize_from_clicks(m, cam, feats, ini, k=k_init, body_clicks=body_clicks,
                                                            cost=init_cost, config=init_cfg)
                        if init_cache is not None:
                            init_cache[key] = (pool.clone(), info)
                    if not particle:
                        pool = pool[:cfg.hypotheses]
                    out["init"] = info
                    if feats.foreground is not None:           # the background holds a body that stood still
                        still = still_body(m, cam, pool[0], feats.foreground)
                        out["still_pixels"] = int(still.sum())
                    out["init_seconds"] = round(time.perf_counter() - ti, 3)
                    t0 += time.perf_counter() - ti                  # time_per_frame leaves the initialisation out
                    prev_pool = None
                    if particle:
                        tracker.start(pool)
                feats = feats.with_still(still)
                # the tracking itself needs no autograd: inference mode skips its per-operation
                # bookkeeping, which is most of a small pool's cost (see README, Benchmarks)
                with torch.inference_mode():
                    start = pool
                    if velocity is not None and cfg.velocity:
                        pool = m.layout.clamp(pool + cfg.velocity * velocity)         # constant-velocity prediction
                    if particle:
                        r = tracker.step(feats, None if last is None else last[None])
                    else:
                        r = tracker.step(pool, feats, prev_pool, pool_score)
                    pool_score = r.extra.get("next_score")
                    out["evaluations_per_frame"].append(int(r.extra.get("evaluations", 0)))
                    best = r.x[r.best]
                    if "parent" in r.extra:                              # mht, single: per-hypothesis motion
                        pool, prev_pool, velocity = carry(m.layout, r, start)
                    else:                                                # css, particle filters: the estimate's
                        velocity = None if last is None else m.layout.difference(best, last)   # headings modulo 2π
                        pool = m.layout.canonical(r.next_pool)
                        prev_pool = _parents(pool, r.x, m.layout)
                    last = best
                    if joint_offsets and offsets is None:        # the click frame: calibrate them
                        offsets, report = fit_joint_offsets(m, cam, best, ini.joints2d, offset_floor, max_offset)
                        out["joint_offsets"] = _offsets_record(m, offsets, report)
                    j = offset_joints(m, best[None], offsets)[0]
                    jc = camd.to_camera(j)
                    uv, _ = camd.project(j)
                    out["frames"].append(t)
                    out["joints3d"].append(jc.double().numpy().round(5).tolist())
                    out["joints2d"].append(uv.double().numpy().round(3).tolist())
                    out["parameters"]["values"].append(best.double().numpy().round(6).tolist())
                    out["hypotheses"].append({"cost": r.cost.double().numpy().round(6).tolist(),
                                              "sigmas": r.sigmas.double().numpy().round(5).tolist(),
                                              "x": r.x.double().numpy().round(5).tolist(), "parent": lineage})
                    pools.append(r.x.clone())
                    lineage = r.extra["parent"].tolist() if "parent" in r.extra else None
                    out["time_per_frame"].append(round(time.perf_counter() - t0, 4))
                    if overlay and not deferred:
                        writer = _overlay_frame(writer, overlay, cam.fps, full, m, camd, best,
                                                f"frame {t}  cost {float(r.cost[r.best]):.4f}", offsets)
                bar.update(fps=f"{1.0 / max(out['time_per_frame'][-1], 1e-6):.2f}")
        if deferred and pools:
            with torch.inference_mode():
                X, offsets = _lineage_estimate(out, pools, m, camd, (cam, ini.joints2d, offset_floor, max_offset)
                                               if joint_offsets else None)
                if overlay:
                    for full, x, t, c in zip(seq.frames(rng.start, rng.stop), X, out["frames"], out["estimate_cost"]):
                        writer = _overlay_frame(writer, overlay, cam.fps, full, m, camd, x,
                                                f"frame {t}  cost {c:.4f}  (lineage)", offsets)
    finally:
        if frames_in is not None:
            frames_in.close()                    # (stops the background thread after an error)
        torch.set_num_threads(threads)
        if writer is not None:
            writer.release()
    return out


def _overlay_frame(writer, path, fps, frame, model, camera, x, text, offsets=None):
    """Draw the model at x (D,) over ``frame`` into the overlay video at ``path`` (opened on the
    first frame), its joints with ``offsets`` (J, 3) (``offsets.offset_joints``); returns the writer."""
    from ..viz import draw_overlay
    img = draw_overlay(frame, model, camera, x, text, offsets=offsets)
    if writer is None:
        writer = _video_writer(path, fps, img.shape[1], img.shape[0])
    writer.write(img)
    return writer


def _lineage_estimate(out: dict, pools: list, model, camera, calibrate=None):
    """Replace ``out``'s per-frame estimate (joints3d, joints2d, parameters) by the lineage of the
    last frame's least-cost hypothesis (``hypotheses.lineage_rows``, on ``out["hypotheses"]``'s
    costs and parents; ``pools``: each frame's pool (k_t, D)); ``estimate_rows`` says which row of
    each frame's pool it took, ``estimate_cost`` its cost there. ``calibrate``: None (the model's
    joints), or (camera, clicks, floor, max_offset) of ``fit_joint_offsets``, whose offsets are
    calibrated on the lineage's first pose and carried by its joints (``out["joint_offsets"]``).
    Returns the poses (T, D) and the offsets (J, 3) or None."""
    from .hypotheses import lineage_rows
    rows = lineage_rows([h["cost"] for h in out["hypotheses"]], [h["parent"] for h in out["hypotheses"]])
    X = torch.stack([p[i] for p, i in zip(pools, rows)])                          # (T, D)
    offsets = None
    if calibrate is not None:
        offsets, report = fit_joint_offsets(model, calibrate[0], X[0], *calibrate[1:])
        out["joint_offsets"] = _offsets_record(model, offsets, report)
    j = offset_joints(model, X, offsets)
    uv, _ = camera.project(j)
    out["joints3d"] = camera.to_camera(j).double().numpy().round(5).tolist()
    out["joints2d"] = uv.double().numpy().round(3).tolist()
    out["parameters"]["values"] = X.double().numpy().round(6).tolist()
    out["estimate_rows"] = rows
    out["estimate_cost"] = [h["cost"][i] for h, i in zip(out["hypotheses"], rows)]
    return X, offsets


def _offsets_record(model, offsets: torch.Tensor, report: dict) -> dict:
    """What result.json keeps of the joint offsets: per joint its offset (m, in the frame of the
    part that carries it), and per clicked joint the click residual before and after (px)."""
    return {"names": model.joint_names, "offsets_m": offsets.double().numpy().round(5).tolist(),
            "carriers": [model.joint_names[i] if i >= 0 else "root" for i in offset_carriers(model)],
            "clicked": report["joints"], "residual_px": [round(v, 3) for v in report["residual_px"]],
            "after_px": [round(v, 3) for v in report["after_px"]],
            "length_m": [round(v, 5) for v in report["length_m"]]}


def _prefetch(frames, size, fcfg, background: bool = True, scene: np.ndarray | None = None):
    """Yield (frame, working image, its ``FrameFeatures`` with flow from the previous one) for each
    frame of the iterator ``frames``, resampled to ``size`` (w, h) (or not, when None), with
    foreground maps against ``scene`` (the empty scene at the working size) if given. With
    ``background``, frame t + 1 is read and its descriptors computed in a background thread while
    frame t is tracked (OpenCV and torch kernels release the interpreter lock). Errors (a bad frame)
    surface when their frame is reached."""
    from concurrent.futures import ThreadPoolExecutor

    it = iter(frames)

    def load(prev):
        try:
            full = next(it)
        except StopIteration:
            return None
        img = full if size is None else cv2.resize(full, size, interpolation=cv2.INTER_AREA)
        prev_img, prev_fg = (None, None) if prev is None else (prev[1], prev[2].foreground)
        return full, img, compute_features(img, prev_img, fcfg, background=scene, prev_foreground=prev_fg).prepare()

    if not background:
        item = load(None)
        while item is not None:
            yield item
            item = load(item)
        return
    with ThreadPoolExecutor(max_workers=1) as pool:
        job = pool.submit(load, None)
        while True:
            item = job.result()
            if item is None:
                return
            job = pool.submit(load, item)
            yield item


def scene_background(seq, rng: range, spec: str | None, size: tuple | None = None):
    """The image of the empty scene that ``track --background`` names, at the working ``size`` (w, h)
    (None: the frames' own), and what was used, for the settings: none for None or ``none``;
    ``median``: the per-pixel median of the frames of ``rng`` (at most ``BACKGROUND_FRAMES`` of
    them, evenly spaced; ``median_background``); ``auto``: that median where it can be a background
    (at least ``BACKGROUND_MIN_FRAMES`` frames, and a still camera: the median pixel's flow between
    consecutive frames, over a few pairs, under ``STILL_CAMERA_PX``), else None; otherwise the path
    of an image file of the frames' size. Returns (BGR uint8 image or None, str or None)."""
    if spec is None or spec == "none":
        return None, None
    if spec in ("median", "auto"):
        if spec == "auto" and len(rng) < BACKGROUND_MIN_FRAMES:
            return None, f"auto: none ({len(rng)} frames, fewer than {BACKGROUND_MIN_FRAMES})"
        step = max(1, -(-len(rng) // BACKGROUND_FRAMES))
        # every step-th frame and the one after it: the first of each pair for the median, the pairs
        # for ``camera_motion`` (step 1: every frame, in consecutive pairs)
        frames = [f for i, f in enumerate(seq.frames(rng.start, rng.stop)) if i % step < 2]
        bg = median_background(frames if step == 1 else frames[::2])
        if spec == "auto":
            moved = camera_motion(frames)
            if moved >= STILL_CAMERA_PX:
                return None, f"auto: none (the camera moves: median flow {moved:.2f} px a frame)"
        used = spec if spec == "median" else "auto: median"
    else:
        bg = read_image(spec, "background image")
        W, H = seq.camera.width, seq.camera.height
        if bg.shape[:2] != (H, W):
            raise InputError(f"the background is {bg.shape[1]}x{bg.shape[0]}, the frames {W}x{H}", spec)
        used = str(spec)
    return (bg if size is None else cv2.resize(bg, size, interpolation=cv2.INTER_AREA)), used


def camera_motion(frames, pairs: int = 6) -> float:
    """The camera's motion in ``frames`` (a list of images, read in consecutive pairs: frames[2i] and
    frames[2i + 1]): over up to ``pairs`` such pairs, evenly spaced, the median of the per-pair
    median pixel flow magnitude (DIS ``ultrafast``, pixels a frame). The person covers less than
    half of the frame, so the median pixel is background: about 0 for a still camera."""
    from ..image import _dis, to_grey
    idx = np.unique(np.linspace(0, max(0, len(frames) // 2 - 1), pairs).round().astype(int))
    dis = _dis("ultrafast")
    mags = []
    for i in idx:
        if 2 * i + 1 >= len(frames):
            continue
        f = dis.calc(to_grey(frames[2 * i]), to_grey(frames[2 * i + 1]), None)
        mags.append(float(np.median(np.sqrt((f * f).sum(-1)))))
    return float(np.median(mags)) if mags else 0.0


def still_body(model, camera, x: torch.Tensor, foreground: torch.Tensor) -> torch.Tensor:
    """(H, W) bool: the pixels the body covers in pose x (D,) (its mesh rasterised through
    ``camera``) where ``foreground`` (H, W), taken against the scene's background, is under ½:
    a body that stood still while the background was taken (``median_background`` holds it), so
    that the foreground map there says nothing (``FrameFeatures.with_still``)."""
    from ..raster import rasterize
    v, _, faces, _, _ = model.mesh(x[None])
    uv, z = camera.project(v[0])
    mask = rasterize(uv, z, faces, camera.width, camera.height).mask
    return mask.to(foreground.device) & (foreground < 0.5)


def _parents(pool: torch.Tensor, optimised: torch.Tensor, layout) -> torch.Tensor:
    """For each next-frame hypothesis, the optimised hypothesis it came from (nearest, headings
    modulo 2π), whose image points the flow term moves to the next frame."""
    d = (layout.difference(pool.unsqueeze(1), optimised.unsqueeze(0)) ** 2).sum(-1)
    return optimised[d.argmin(1)]


def _video_writer(path, fps, w, h):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fourcc = cv2.VideoWriter_fourcc(*("mp4v" if path.suffix.lower() in (".mp4", ".m4v", ".mov") else "MJPG"))
    wr = cv2.VideoWriter(str(path), fourcc, float(fps), (w, h))
    if not wr.isOpened():
        raise InputError("cannot open the overlay video for writing", path)
    return wr


def write_result(result: dict, path) -> None:
    """Write result.json atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(result))
    tmp.replace(path)


def load_result(path) -> dict:
    path = Path(path)
    d = read_json(path, "result")
    if not isinstance(d, dict):
        raise InputError(f"expected a JSON object, got {type(d).__name__}", path)
    for key in ("joints", "joints3d", "joints2d"):
        if key not in d:
            raise InputError("missing", path, key)
    return d
