"""Motion capture readers: BVH (any channel order, 3- and 6-channel joints, End Sites, degrees)
and CMU's Acclaim ASF/AMC, with forward kinematics to world joint positions.

Both give a ``Motion``: joint names, parents, and per-frame world positions ``(T, J, 3)`` in the
file's own units and axes (float64, numpy: this is file I/O, not a hot path). Euler angles are
turned into rotation matrices before anything else, so angles that wrap around ±180° between
frames are harmless.

BVH conventions (Biovision, as written by the CMU, Daz, MotionBuilder, 3ds Max, Bandai Namco and
FAIR exporters): a joint's rotation channels, in the order its ``CHANNELS`` line lists them,
compose as ``R = R_c1 R_c2 R_c3`` (intrinsic rotations); a joint with position channels takes its
translation from them (they replace its ``OFFSET``); world = parent world · [R | t]. An End Site
becomes an extra joint named ``<parent>_end``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError


def axis_rotation(axis: str, deg: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about ``axis`` ('X', 'Y' or 'Z') by ``deg`` degrees (...)."""
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    if axis == "X":
        m = [[o, z, z], [z, c, -s], [z, s, c]]
    elif axis == "Y":
        m = [[c, z, s], [z, o, z], [-s, z, c]]
    elif axis == "Z":
        m = [[c, -s, z], [s, c, z], [z, z, o]]
    else:
        raise ValueError(axis)
    return np.stack([np.stack(r, -1) for r in m], -2)


@dataclass
class Motion:
    """A motion-capture clip as world joint positions.

    Attributes:
        names: J joint names (End Sites as ``<parent>_end``); parents: J indices (-1: root).
        positions: (T, J, 3) world positions, file units and axes.
        frame_time: seconds per frame as the file says (CMU files often say 120 fps wrongly).
        path: the file read; meta: anything else (units line, channel layout).
    """

    names: list[str]
    parents: list[int]
    positions: np.ndarray
    frame_time: float
    path: Path | None = None
    meta: dict = field(default_factory=dict)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time if self.frame_time > 0 else 0.0

    def __len__(self) -> int:
        return self.positions.shape[0]

    def index(self, name: str) -> int:
        return self.names.index(name)


# ------------------------------------------------------------------------------------------ BVH
@dataclass
class _Joint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[str]
    first: int          # index of its first channel in a motion row


def read_bvh(path) -> Motion:
    """Read a BVH file and run its forward kinematics.

    Raises ``InputError`` naming the file and what is wrong (no HIERARCHY, a bad CHANNELS line,
    rows whose length is not the channel count, non-finite values).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", path)
    try:
        text = path.read_text(errors="replace")
    except OSError as e:
        raise InputError(f"cannot read ({e.strerror})", path) from None
    tokens_lines = text.replace("\r", "").split("\n")
    if not any(l.strip().upper().startswith("HIERARCHY") for l in tokens_lines[:5]):
        raise InputError("not a BVH file (no HIERARCHY line at the top)", path)
    joints: list[_Joint] = []
    stack: list[int] = []
    pending: tuple[str, int] | None = None
    n_ch = 0
    i = 0
    motion_at = None
    for i, raw in enumerate(tokens_lines):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        t = line.split()
        key = t[0].upper()
        if key == "HIERARCHY":
            continue
        if key in ("ROOT", "JOINT"):
            if len(t) < 2:
                raise InputError(f"line {i + 1}: {t[0]} without a name", path, "HIERARCHY")
            pending = (" ".join(t[1:]), stack[-1] if stack else -1)
        elif key == "END":
            parent = stack[-1] if stack else -1
            if parent < 0:
                raise InputError(f"line {i + 1}: End Site outside a joint", path, "HIERARCHY")
            pending = (joints[parent].name + "_end", parent)
        elif key == "{":
            if pending is None:
                raise InputError(f"line {i + 1}: '{{' without a joint", path, "HIERARCHY")
            joints.append(_Joint(pending[0], pending[1], np.zeros(3), [], n_ch))
            stack.append(len(joints) - 1)
            pending = None
        elif key == "}":
            if not stack:
                raise InputError(f"line {i + 1}: unbalanced '}}'", path, "HIERARCHY")
            stack.pop()
        elif key == "OFFSET":
            try:
                joints[stack[-1]].offset = np.array([float(v) for v in t[1:4]])
            except (ValueError, IndexError):
                raise InputError(f"line {i + 1}: bad OFFSET {' '.join(t[1:])!r}", path, "OFFSET") from None
        elif key == "CHANNELS":
            try:
                n = int(t[1])
            except (ValueError, IndexError):
                raise InputError(f"line {i + 1}: bad CHANNELS line", path, "CHANNELS") from None
            ch = t[2:2 + n]
            ok = len(ch) == n and all(re.fullmatch(r"[XYZ](position|rotation)", c, re.I) for c in ch)
            if not ok or not stack:
                raise InputError(f"line {i + 1}: bad channels {' '.join(t[2:])!r}", path, "CHANNELS")
            j = joints[stack[-1]]
            j.channels = [c[0].upper() + c[1:].lower() for c in ch]
            j.first = n_ch
            n_ch += n
        elif key == "MOTION":
            motion_at = i
            break
        else:
            raise InputError(f"line {i + 1}: unexpected {t[0]!r} in the hierarchy", path, "HIERARCHY")
    if motion_at is None or not joints:
        raise InputError("no MOTION section" if joints else "no joints", path)
    if stack:
        raise InputError("unbalanced braces in the hierarchy", path, "HIERARCHY")
    frames, frame_time, rows = None, None, []
    for k in range(motion_at + 1, len(tokens_lines)):
        line = tokens_lines[k].strip()
        if not line:
            continue
        low = line.lower()
        if low.startswith("frames:"):
            frames = int(line.split(":")[1])
        elif low.startswith("frame time:"):
            frame_time = float(line.split(":")[1])
        else:
            vals = line.split()
            if len(vals) != n_ch:
                raise InputError(f"line {k + 1}: {len(vals)} values, the hierarchy has {n_ch} channels",
                                 path, "MOTION")
            rows.append(vals)
    if frame_time is None:
        raise InputError("missing 'Frame Time:'", path, "MOTION")
    try:
        data = np.array(rows, dtype=np.float64).reshape(len(rows), n_ch)
    except ValueError:
        raise InputError("non-numeric values in the motion rows", path, "MOTION") from None
    if not len(data):
        raise InputError("no motion rows", path, "MOTION")
    if not np.isfinite(data).all():
        bad = int(np.argwhere(~np.isfinite(data))[0, 0])
        raise InputError(f"non-finite value in motion row {bad}", path, "MOTION")
    pos = _bvh_fk(joints, data)
    meta = {"channels": {j.name: j.channels for j in joints if j.channels}, "frames_header": frames,
            "offsets": {j.name: j.offset.tolist() for j in joints}}
    return Motion([j.name for j in joints], [j.parent for j in joints], pos, float(frame_time), path, meta)


def _bvh_fk(joints: list[_Joint], data: np.ndarray) -> np.ndarray:
    T = data.shape[0]
    Rw = np.zeros((len(joints), T, 3, 3))
    pw = np.zeros((len(joints), T, 3))
    for j, jt in enumerate(joints):
        R = np.broadcast_to(np.eye(3), (T, 3, 3)).copy()
        t = np.broadcast_to(jt.offset, (T, 3)).copy()
        pos_ch = [c for c in jt.channels if c.endswith("position")]
        if pos_ch:
            t = np.zeros((T, 3)) + (jt.offset if len(pos_ch) < 3 else 0.0)
            for k, c in enumerate(jt.channels):
                if c.endswith("position"):
                    t[:, "XYZ".index(c[0])] = data[:, jt.first + k]
        for k, c in enumerate(jt.channels):
            if c.endswith("rotation"):
                R = R @ axis_rotation(c[0], data[:, jt.first + k])
        if jt.parent < 0:
            Rw[j], pw[j] = R, t
        else:
            P = Rw[jt.parent]
            Rw[j] = P @ R
            pw[j] = pw[jt.parent] + np.einsum("tij,tj->ti", P, t)
    return pw.transpose(1, 0, 2)


# -------------------------------------------------------------------------------------- ASF/AMC
def read_asf_amc(asf_path, amc_path) -> Motion:
    """Read a CMU Acclaim skeleton (ASF) and motion (AMC) and run their forward kinematics.

    Joints are the root and every bone's end point (named after the bone). Positions are in the
    ASF's length units (CMU: ``length 0.45``, the same units as the CMU BVH conversions).
    """
    asf_path, amc_path = Path(asf_path), Path(amc_path)
    for p in (asf_path, amc_path):
        if not p.is_file():
            raise InputError("no such file", p)
    bones: dict[str, dict] = {}
    root_order, root_axis = ["TX", "TY", "TZ", "RX", "RY", "RZ"], "XYZ"
    hierarchy: dict[str, list[str]] = {}
    section, cur = None, None
    for raw in asf_path.read_text(errors="replace").replace("\r", "").split("\n"):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith(":"):
            section = line.split()[0][1:].lower()
            continue
        t = line.split()
        if section == "root":
            if t[0] == "order":
                root_order = [v.upper() for v in t[1:]]
            elif t[0] == "axis":
                root_axis = t[1].upper()
        elif section == "bonedata":
            if t[0] == "begin":
                cur = {"dof": [], "axis": np.zeros(3), "order": "XYZ"}
            elif t[0] == "end":
                bones[cur["name"]] = cur
            elif t[0] == "name":
                cur["name"] = t[1]
            elif t[0] == "direction":
                cur["direction"] = np.array([float(v) for v in t[1:4]])
            elif t[0] == "length":
                cur["length"] = float(t[1])
            elif t[0] == "axis":
                cur["axis"], cur["order"] = np.array([float(v) for v in t[1:4]]), t[4].upper()
            elif t[0] == "dof":
                cur["dof"] = [v.lower() for v in t[1:]]
        elif section == "hierarchy":
            if t[0] in ("begin", "end"):
                continue
            hierarchy[t[0]] = t[1:]
    parent = {c: p for p, cs in hierarchy.items() for c in cs}
    order = ["root"]
    k = 0
    while k < len(order):
        order += hierarchy.get(order[k], [])
        k += 1
    # AMC frames
    frames: list[dict] = []
    for raw in amc_path.read_text(errors="replace").replace("\r", "").split("\n"):
        line = raw.strip()
        if not line or line.startswith(("#", ":")):
            continue
        t = line.split()
        if len(t) == 1 and t[0].isdigit():
            frames.append({})
            continue
        if not frames:
            raise InputError(f"motion values before the first frame number: {line[:40]!r}", amc_path)
        frames[-1][t[0]] = np.array([float(v) for v in t[1:]])
    T = len(frames)
    if not T:
        raise InputError("no frames", amc_path)

    def euler(values: dict[str, np.ndarray], axis_order: str) -> np.ndarray:
        # Acclaim: rotations about fixed axes applied in axis_order (XYZ: first X), R = Rz Ry Rx
        R = np.broadcast_to(np.eye(3), (T, 3, 3)).copy()
        for a in axis_order:
            if a in values:
                R = axis_rotation(a, values[a]) @ R
        return R

    def axis_matrix(angles, order_):
        vals = {a: np.full(1, v) for a, v in zip("XYZ", angles)}
        R = np.eye(3)
        for a in order_:
            R = axis_rotation(a, vals[a])[0] @ R
        return R

    Rw, pw = {}, {}
    root_vals = np.stack([f.get("root", np.zeros(6)) for f in frames])
    tr = np.zeros((T, 3))
    rot = {}
    for k, ch in enumerate(root_order):
        if ch.startswith("T"):
            tr[:, "XYZ".index(ch[1])] = root_vals[:, k]
        else:
            rot[ch[1]] = root_vals[:, k]
    C = axis_matrix(np.zeros(3), root_axis)
    Rw["root"] = C @ euler(rot, "XYZ") @ C.T
    pw["root"] = tr
    for name in order[1:]:
        b = bones[name]
        C = axis_matrix(b["axis"], b["order"])
        vals = {}
        if b["dof"]:
            v = np.stack([f.get(name, np.zeros(len(b["dof"]))) for f in frames])
            for k, d in enumerate(b["dof"]):
                if d.startswith("r"):
                    vals[d[1].upper()] = v[:, k]
        M = Rw[parent[name]] @ C @ euler(vals, "XYZ") @ C.T
        Rw[name] = M
        pw[name] = pw[parent[name]] + b["length"] * np.einsum("tij,j->ti", M, b["direction"])
    pos = np.stack([pw[n] for n in order], 1)
    return Motion(order, [-1] + [order.index(parent[n]) for n in order[1:]], pos, 1.0 / 120.0,
                  amc_path, {"asf": str(asf_path)})
