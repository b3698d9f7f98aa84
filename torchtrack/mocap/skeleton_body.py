"""A body that is not the tracker's: capsules and an elliptic torso built on a motion-capture
skeleton's own joints, for testing the tracker on bodies it was not made from.

``torchtrack synth`` normally retargets the tracker's own body model onto the clip and renders it
(with a shape mismatch), so the rendered body, its joints and its proportions are the model's.
The tracker will be judged on other bodies. ``SkeletonBody`` renders the clip's skeleton as it is:
its bone lengths (Bandai's short upper arms, CMU's wide hips, whatever the file has), its joint
centres as the ground truth, and surfaces of another family (tapered capsules on each bone, a
torso whose elliptic cross-sections follow the hip and shoulder lines, a neck, a head, hands and
feet) with its own clothing colours, textures and girth drawn from a seed, supersampled 2× (the
model renderer is not anti-aliased). Nothing of the tracker's model is used: no superquadrics, no
kinematic tree, no prior intervals.

Ground-truth joints are the skeleton's: the pelvis is the hip joints' midpoint, the thorax the
neck joint, the shoulders, elbows, wrists, hips, knees and ankles the mocap joints, and the head
the top of the rendered head (the skull base, the mocap Head joint, plus the head's height along
the neck → head direction), which is what the tracker's ``head`` joint means.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from ..camera import Camera
from ..model import JOINTS15
from ..raster import rasterize

J = {n: i for i, n in enumerate(JOINTS15)}
HEAD_TOP = 0.155            # skull base → top of the head (m), along the neck → skull-base direction

# clothing palettes (RGB 0..1), one drawn per seed
SHIRTS = ((0.70, 0.15, 0.15), (0.15, 0.45, 0.25), (0.85, 0.80, 0.70), (0.25, 0.25, 0.30), (0.80, 0.55, 0.15))
TROUSERS = ((0.12, 0.15, 0.30), (0.30, 0.28, 0.22), (0.08, 0.08, 0.08), (0.55, 0.50, 0.42))
SKINS = ((0.90, 0.72, 0.60), (0.62, 0.45, 0.33), (0.40, 0.28, 0.20), (0.95, 0.80, 0.70))


@dataclass
class Build:
    """The body's girth and clothing: ``girth`` scales every radius; ``loose`` further widens the
    clothed parts (shirt, trousers); colours are RGB 0..1; ``sleeves``: 'long' (shirt to the wrist)
    or 'short' (to mid upper arm: bare forearms)."""

    girth: float = 1.0
    loose: float = 1.0
    shirt: tuple = SHIRTS[0]
    trousers: tuple = TROUSERS[0]
    skin: tuple = SKINS[0]
    sleeves: str = "short"

    @classmethod
    def draw(cls, seed: int) -> "Build":
        g = np.random.default_rng(1000 + seed)
        return cls(girth=float(g.uniform(0.85, 1.25)), loose=float(g.uniform(1.0, 1.25)),
                   shirt=SHIRTS[g.integers(len(SHIRTS))], trousers=TROUSERS[g.integers(len(TROUSERS))],
                   skin=SKINS[g.integers(len(SKINS))], sleeves=("short", "long")[int(g.integers(2))])

    def to_dict(self) -> dict:
        return {"girth": round(self.girth, 4), "loose": round(self.loose, 4), "shirt": self.shirt,
                "trousers": self.trousers, "skin": self.skin, "sleeves": self.sleeves}


def _unit(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def _perp(a: np.ndarray, d: np.ndarray) -> np.ndarray:
    """a made perpendicular to the unit vector d and unit (another perpendicular if a ∥ d)."""
    p = a - (a @ d) * d
    if np.linalg.norm(p) < 1e-6:
        e = np.eye(3)[int(np.argmin(np.abs(d)))]
        p = e - (e @ d) * d
    return _unit(p)


def skeleton_ground_truth(joints: np.ndarray) -> np.ndarray:
    """(T, 15, 3) the rendered body's joints from the skeleton's ``joints`` (T, 15, 3): the same,
    but the head is the top of the head (the skull base plus ``HEAD_TOP`` along neck → skull base)."""
    P = np.asarray(joints, np.float64)
    G = P.copy()
    G[:, J["head"]] = P[:, J["head"]] + HEAD_TOP * _unit(P[:, J["head"]] - P[:, J["thorax"]])
    return G


class _Surface:
    """Accumulates closed tube surfaces: rings of M points (centre, two half-axes, a frame) joined
    into quads, each end closed by a pole; per-vertex colour and texture coordinates."""

    def __init__(self, M: int = 20):
        self.M = M
        self.v, self.f, self.col, self.tex = [], [], [], []
        self.n = 0

    def tube(self, centres, a, b, ra, rb, colour, s, kind: int, pole0, pole1):
        """centres (R, 3); a, b (R, 3) unit half-axis directions; ra, rb (R,) half-sizes; s (R,)
        axial texture coordinate (m); pole0, pole1 (3,) points closing the ends."""
        M, R = self.M, len(centres)
        ang = np.arange(M) * 2 * math.pi / M
        ring = (centres[:, None] + np.cos(ang)[None, :, None] * (ra[:, None, None] * a[:, None])
                + np.sin(ang)[None, :, None] * (rb[:, None, None] * b[:, None]))          # (R, M, 3)
        arc = ang[None] * (0.5 * (ra + rb))[:, None]
        v = np.concatenate([ring.reshape(-1, 3), pole0[None], pole1[None]])
        tex = np.concatenate([np.stack([np.repeat(s, M), arc.reshape(-1)], -1),
                              [[s[0], 0.0], [s[-1], 0.0]]])
        idx = np.arange(R * M).reshape(R, M)
        nxt = np.roll(idx, -1, axis=1)
        q0, q1, q2, q3 = idx[:-1], nxt[:-1], nxt[1:], idx[1:]
        f = np.concatenate([np.stack([q0, q1, q2], -1).reshape(-1, 3), np.stack([q0, q2, q3], -1).reshape(-1, 3)])
        p0, p1 = R * M, R * M + 1
        f0 = np.stack([np.full(M, p0), idx[0, np.arange(M)], idx[0, (np.arange(M) + 1) % M]], -1)[:, [0, 2, 1]]
        f1 = np.stack([np.full(M, p1), idx[-1, (np.arange(M) + 1) % M], idx[-1, np.arange(M)]], -1)[:, [0, 2, 1]]
        f = np.concatenate([f, f0, f1])
        self.v.append(v)
        self.f.append(f + self.n)
        self.col.append(np.tile(np.asarray(colour, np.float64), (len(v), 1)))
        self.tex.append(np.concatenate([tex, np.full((len(v), 1), float(kind))], -1))
        self.n += len(v)

    def capsule(self, p0, p1, r0, r1, a_ref, colour, kind: int, K: int = 5, L: int = 6):
        """A tapered capsule from p0 (radius r0) to p1 (radius r1): hemispherical ends of K rings,
        L rings along the bone; ``a_ref`` orients the rings (texture)."""
        d = p1 - p0
        length = max(float(np.linalg.norm(d)), 1e-6)
        d = d / length
        a = _perp(a_ref, d)
        b = np.cross(d, a)
        phis = np.linspace(0, math.pi / 2, K + 1)[1:]
        cs, rs, ss = [], [], []
        for ph in phis:                                        # bottom cap, from the pole up
            cs.append(p0 - d * r0 * math.cos(ph)); rs.append(r0 * math.sin(ph)); ss.append(-r0 * math.cos(ph))
        for t in np.linspace(0, 1, L + 2)[1:-1]:
            cs.append(p0 + d * length * t); rs.append(r0 + (r1 - r0) * t); ss.append(length * t)
        for ph in phis[::-1]:                                  # top cap, towards the pole
            cs.append(p1 + d * r1 * math.cos(ph)); rs.append(r1 * math.sin(ph)); ss.append(length + r1 * math.cos(ph))
        cs, rs, ss = np.array(cs), np.array(rs), np.array(ss)
        R = len(cs)
        self.tube(cs, np.tile(a, (R, 1)), np.tile(b, (R, 1)), rs, rs, colour, ss, kind,
                  p0 - d * r0, p1 + d * r1)

    def arrays(self):
        v = np.concatenate(self.v)
        f = np.concatenate(self.f)
        return v, f, np.concatenate(self.col), np.concatenate(self.tex)


def _vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])      # area-weighted
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    return _unit(n)


class SkeletonBody:
    """Render a skeleton's motion ``joints`` (T, 15, 3), world metres (y down, ``JOINTS15``
    order, ``to_world``'s output) as a clothed body of ``build`` through ``camera``."""

    def __init__(self, joints: np.ndarray, camera: Camera, build: Build | None = None, background=None,
                 noise: float = 2.5, blur: float = 0.5, supersample: int = 2, seed: int = 0,
                 light=(-0.3, 0.7, 1.0), ambient: float = 0.4):
        self.joints = np.asarray(joints, np.float64)
        self.camera = camera.to(dtype=torch.float64)
        self.build = build or Build.draw(seed)
        W, H = self.camera.width, self.camera.height
        self.background = background if background is not None else np.full((H, W, 3), 128, np.uint8)
        self.noise, self.blur, self.ss, self.ambient = float(noise), float(blur), int(supersample), float(ambient)
        self.rng = np.random.default_rng(seed + 7)
        ld = np.asarray(light, np.float64)
        Rw = self.camera.R.numpy()
        self.light_world = -(Rw.T @ (ld / np.linalg.norm(ld)))
        self._a = {}                                    # each part's ring orientation, carried over frames

    # ---------------------------------------------------------------- geometry

    @staticmethod
    def _forward(P):
        """The body's forward unit vector at one frame (left × up, from the hips and shoulders)."""
        up = _unit(P[J["thorax"]] - P[J["pelvis"]])
        left = _perp(P[J["l_hip"]] - P[J["r_hip"]] + P[J["l_shoulder"]] - P[J["r_shoulder"]], up)
        return np.cross(left, up)

    def _carry(self, key, ref, d):
        """The ring orientation of part ``key``: last frame's made perpendicular to the new axis d
        (texture moves with the part), ``ref`` at the first frame."""
        a = _perp(self._a.get(key, ref), d)
        self._a[key] = a
        return a

    def mesh(self, t: int):
        """Vertices (V, 3) world, faces (F, 3), colours (V, 3), texture coordinates (V, 3) of frame t."""
        P = self.joints[t]
        bd = self.build
        g, lo = bd.girth, bd.girth * bd.loose
        S = _Surface()
        fwd = self._forward(P)

        def cap(key, p0, p1, r0, r1, col, kind, ref=fwd):
            d = _unit(p1 - p0)
            S.capsule(p0, p1, r0, r1, self._carry(key, ref, d), col, kind)

        for s in ("l", "r"):
            sh, el, wr = P[J[f"{s}_shoulder"]], P[J[f"{s}_elbow"]], P[J[f"{s}_wrist"]]
            hp, kn, an = P[J[f"{s}_hip"]], P[J[f"{s}_knee"]], P[J[f"{s}_ankle"]]
            if bd.sleeves == "long":
                cap(s + "ua", sh, el, 0.050 * lo, 0.042 * lo, bd.shirt, 0)
                cap(s + "fa", el, wr, 0.040 * lo, 0.033 * lo, bd.shirt, 0)
            else:
                mid = sh + 0.6 * (el - sh)
                cap(s + "ua", sh, mid, 0.052 * lo, 0.047 * lo, bd.shirt, 0)
                cap(s + "ub", mid, el, 0.040 * g, 0.036 * g, bd.skin, 2)
                cap(s + "fa", el, wr, 0.036 * g, 0.026 * g, bd.skin, 2)
            fa = _unit(wr - el)
            cap(s + "hd", wr, wr + 0.085 * fa, 0.026 * g, 0.022 * g, bd.skin, 2)
            cap(s + "th", hp, kn, 0.078 * lo, 0.054 * lo, bd.trousers, 1)
            cap(s + "sh", kn, an, 0.052 * lo, 0.040 * lo, bd.trousers, 1)
            shin = _unit(an - kn)
            foot = _unit(_perp(fwd, shin) + 0.35 * shin)
            cap(s + "ft", an + 0.02 * shin, an + 0.02 * shin + 0.17 * foot, 0.036 * g, 0.032 * g, (0.1, 0.1, 0.1), 1)
        # neck and head
        skull = P[J["head"]]
        nk = _unit(skull - P[J["thorax"]])
        cap("nk", P[J["thorax"]] - 0.02 * nk, skull, 0.048 * g, 0.042 * g, bd.skin, 2)
        cap("hd", skull + 0.045 * nk, skull + (HEAD_TOP - 0.085) * nk, 0.085, 0.085, bd.skin, 2)
        # torso: elliptic rings from below the hips to the neck, following the hip and shoulder lines
        pel, thx = P[J["pelvis"]], P[J["thorax"]]
        hipl = P[J["l_hip"]] - P[J["r_hip"]]
        shl = P[J["l_shoulder"]] - P[J["r_shoulder"]]
        hw, sw = 0.5 * np.linalg.norm(hipl), 0.5 * np.linalg.norm(shl)
        axis = thx - pel
        ts = np.array([-0.16, -0.05, 0.15, 0.40, 0.62, 0.80, 0.92, 1.0])
        halfw = np.array([hw + 0.050, hw + 0.070, hw + 0.045, 0.80 * hw + 0.20 * sw + 0.03, sw * 0.95,
                          sw * 0.98, sw * 0.85, 0.06]) * lo
        halfd = np.array([0.075, 0.100, 0.095, 0.090, 0.105, 0.100, 0.085, 0.05]) * lo
        w = np.clip(ts / 0.9, 0, 1)[:, None]                   # hip line → shoulder line
        lines = _unit((1 - w) * _unit(hipl) + w * _unit(shl))
        centres = pel[None] + ts[:, None] * axis[None]
        s_ax = _unit(axis)
        a = np.stack([_perp(x, s_ax) for x in lines])
        b = np.cross(s_ax[None], a)                            # (a, b, axis) right-handed: outward faces
        # the torso as two tubes (trousers, shirt) so each has one colour
        for lo_i, hi_i, col, kind in ((0, 3, bd.trousers, 1), (2, 8, bd.shirt, 0)):
            sl = slice(lo_i, hi_i)
            c = centres[sl]
            S.tube(c, a[sl], b[sl], halfw[sl], halfd[sl], col, ts[sl] * np.linalg.norm(axis), kind,
                   c[0] - 0.03 * s_ax, c[-1] + 0.02 * s_ax)
        v, f, col, tex = S.arrays()
        return v, f, col, tex

    # ---------------------------------------------------------------- rendering
    def render(self, t: int) -> np.ndarray:
        """Frame t: BGR uint8 (H, W, 3). Frames must be rendered in order (the textures' ring
        orientations are carried from frame to frame)."""
        return self.render_frame(t)[0]

    def render_frame(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        """Frame t: the image, BGR uint8 (H, W, 3), and the body's coverage of each pixel (H, W),
        0..1 (the share of its supersamples on the body)."""
        v, f, col, tex = self.mesh(t)
        n = _vertex_normals(v, f)
        cam = self.camera
        s = self.ss
        W, H = cam.width, cam.height
        vt = torch.from_numpy(v)
        uv, z = cam.project(vt)
        uv = (uv + 0.5) * s - 0.5                               # pixel centres of the supersampled grid
        tri = v[f]
        fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        front = (fn * (cam.center.numpy() - tri.mean(1))).sum(-1) > 0
        ff = torch.from_numpy(f[front]).long()
        r = rasterize(uv, z, ff, W * s, H * s)
        attr = torch.from_numpy(np.concatenate([n, col, tex], 1)).float()
        m = r.mask
        fid = r.face[m]
        a = (attr[ff[fid]] * r.bary[m].float().unsqueeze(-1)).sum(1).numpy()     # (P, 9) covered pixels only
        mask = m.numpy()
        nn = a[:, :3] / np.maximum(np.linalg.norm(a[:, :3], axis=-1, keepdims=True), 1e-9)
        lam = np.clip(nn @ self.light_world.astype(np.float32), 0, None)
        ax, arc, kind = a[:, 6], a[:, 7], np.round(a[:, 8])
        # textures: woven checks on the shirt, twill on the trousers, faint mottling on skin
        shirt = 0.85 + 0.09 * np.sign(np.sin(2 * math.pi * ax / 0.045)) * np.sign(np.sin(2 * math.pi * arc / 0.045))
        twill = 0.88 + 0.08 * np.sin(2 * math.pi * (ax + arc) / 0.02)
        skin = 0.95 + 0.04 * np.sin(2 * math.pi * ax / 0.13) * np.cos(2 * math.pi * arc / 0.09)
        tx = np.where(kind == 0, shirt, np.where(kind == 1, twill, skin))
        shade = (self.ambient + (1 - self.ambient) * lam) * tx
        rgb = np.zeros((H * s, W * s, 3), np.float32)
        rgb[mask] = np.clip(a[:, 3:6] * shade[:, None], 0, 1)
        fg = rgb[..., ::-1] * 255
        fg = cv2.resize(fg, (W, H), interpolation=cv2.INTER_AREA)          # box-filtered coverage
        cov = cv2.resize(mask.astype(np.float32), (W, H), interpolation=cv2.INTER_AREA)[..., None]
        img = self.background.astype(np.float32) * (1 - cov) + fg
        if self.blur > 0:
            img = cv2.GaussianBlur(img, (0, 0), self.blur)
        if self.noise > 0:
            img = img + self.rng.normal(0, self.noise, img.shape).astype(np.float32)
        return np.clip(img, 0, 255).round().astype(np.uint8), cov[..., 0]
