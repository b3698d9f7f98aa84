#!/usr/bin/env python
"""Write the URDF and shape files under models/ from the specification below.

    python scripts/make_models.py [--out models]

The committed files are this script's output; ``tests/test_models.py`` checks that they match.

Frames. Body frame (every link at zero angles): x = subject's left, y = up, z = forward.
World frame: a level OpenCV-like frame, y down (gravity), x and z horizontal. The root is
3 prismatic joints (world x, y, z) and 3 revolute joints, yaw about the world vertical y first,
then pitch (x) and roll (z), so that the Euler singularity (pitch = ±90°) is a body lying down,
not a body turning. A fixed rotation of π about x follows, so that all-zero root angles give an
upright body facing −z, i.e. facing a camera at the world origin that looks along +z.

Mirroring. A left-side revolute axis is the right-side axis a mapped by −M a, M = diag(−1, 1, 1)
(a prismatic one by M a), so that equal values on both sides give mirror-image poses and left
and right joints share their limits.

Joint limits (degrees) are the American Academy of Orthopaedic Surgeons' normal ranges of
motion, as tabulated in C. C. Norkin and D. J. White, *Measurement of Joint Motion: A Guide to
Goniometry*, 4th ed., F. A. Davis, 2009, Appendix A (AAOS, *Joint Motion: Method of Measuring
and Recording*, 1965). Where a 3-DOF Euler chain needs more than a single-plane range (shoulder
adduction across the body) the widening is noted beside the value.

Default proportions (metres) follow D. A. Winter, *Biomechanics and Motor Control of Human
Movement*, 4th ed., Wiley, 2009, Table 4.1 (segment lengths as fractions of stature H, after
Drillis & Contini), for H = 1.75 m; prior intervals are ±25 % (hard bounds ±45 %): the motion-capture subjects
retargeted to this skeleton come out at 0.77–1.2 of these defaults (clavicles, upper arms, neck).
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

D = math.pi / 180
LIMB_DOWN = "down"   # canonical superquadric z along the part's −y (limbs hanging)
AXIS_UP = "up"
AXIS_FWD = "forward"

# (name, axis for the RIGHT side or a central joint, lower deg, upper deg, source note)
SPINE = [("spine_flex", (1, 0, 0), -25, 80, "thoracolumbar extension 25 / flexion 80"),
         ("spine_lat", (0, 0, 1), -35, 35, "thoracolumbar lateral flexion 35"),
         ("spine_rot", (0, 1, 0), -45, 45, "thoracolumbar rotation 45")]
NECK = [("neck_flex", (1, 0, 0), -45, 45, "cervical extension 45 / flexion 45"),
        ("neck_lat", (0, 0, 1), -45, 45, "cervical lateral flexion 45"),
        ("neck_rot", (0, 1, 0), -60, 60, "cervical rotation 60")]
SHOULDER = [("shoulder_flex", (-1, 0, 0), -60, 180, "extension 60 / flexion 180"),
            ("shoulder_abd", (0, 0, -1), -45, 180,
             "abduction 180; adduction widened to 45 for cross-body reach (horizontal adduction 135)"),
            ("shoulder_rot", (0, -1, 0), -70, 90, "internal rotation 70 / external rotation 90")]
ELBOW = [("elbow_flex", (-1, 0, 0), 0, 150, "elbow flexion 150")]
FOREARM = [("forearm_rot", (0, -1, 0), -80, 80, "pronation 80 / supination 80")]
WRIST1 = [("wrist_flex", (-1, 0, 0), -70, 80, "wrist extension 70 / flexion 80")]
WRIST2 = [("wrist_flex", (-1, 0, 0), -70, 80, "wrist extension 70 / flexion 80"),
          ("wrist_dev", (0, 0, -1), -20, 30, "radial deviation 20 / ulnar deviation 30")]
HIP = [("hip_flex", (-1, 0, 0), -30, 120, "hip extension 30 / flexion 120"),
       ("hip_abd", (0, 0, -1), -30, 45, "hip adduction 30 / abduction 45"),
       ("hip_rot", (0, -1, 0), -45, 45, "hip internal rotation 45 / external rotation 45")]
KNEE = [("knee_flex", (1, 0, 0), 0, 135, "knee flexion 135")]
ANKLE = [("ankle_flex", (-1, 0, 0), -50, 20, "plantarflexion 50 / dorsiflexion 20")]

H = 1.75
# name: (default, axis (right side), note)
PROPORTIONS = {
    "spine_length": (0.40, (0, 1, 0), "spine joint to base of neck (thorax)"),
    "neck_length": (0.10, (0, 1, 0), "base of neck to head base"),
    "head_height": (0.22, (0, 1, 0), "head base to skull tip (0.130 H)"),
    "clavicle_width": (0.18, (-1, 0, 0), "half biacromial breadth (0.259 H / 2 ≈ 0.23, minus joint offset)"),
    "clavicle_drop": (0.04, (0, -1, 0), "shoulder joint below the base of the neck"),
    "hip_width": (0.09, (-1, 0, 0), "half distance between hip joint centres (0.191 H / 2 ≈ 0.17 breadth)"),
    "hip_drop": (0.0, (0, -1, 0), "hip joint centre below the pelvis origin"),
    "upper_arm_length": (0.186 * H, (0, -1, 0), "0.186 H"),
    "forearm_length": (0.146 * H, (0, -1, 0), "0.146 H"),
    "hand_length": (0.108 * H, (0, -1, 0), "0.108 H"),
    "thigh_length": (0.245 * H, (0, -1, 0), "0.245 H"),
    "shin_length": (0.246 * H, (0, -1, 0), "0.246 H (knee to ankle)"),
    "foot_length": (0.152 * H, (0, 0, 1), "0.152 H (heel to toe; ankle to toe here)"),
}

# part: (link, axis, centre offset c0 (m, part frame), bone proportion or None, fraction of bone,
#        a1, a2, a3, eps1, eps2, taper_x, taper_y, bend_k, bend_alpha, n_eta, n_omega)
PARTS = {
    "pelvis": ("pelvis", AXIS_UP, (0, 0.05, 0), None, 0.0, 0.15, 0.10, 0.11, 0.6, 0.8, 0, 0, 0, 0, 10, 16),
    "torso": ("torso", AXIS_UP, (0, -0.02, 0), "spine_length", 0.5, 0.16, 0.10, 0.24, 0.5, 0.8, -0.15, -0.1, 0, 0, 14, 20),
    "head": ("head_base", AXIS_UP, (0, 0, 0.01), "head_height", 0.5, 0.075, 0.095, 0.115, 0.9, 1.0, -0.15, 0, 0, 0, 12, 16),
    "upper_arm": ("upper_arm", LIMB_DOWN, (0, 0, 0), "upper_arm_length", 0.5, 0.048, 0.048, 0.17, 0.8, 1.0, -0.25, -0.2, 0, 0, 12, 16),
    "forearm": ("forearm", LIMB_DOWN, (0, 0, 0), "forearm_length", 0.5, 0.038, 0.034, 0.135, 0.8, 1.0, -0.3, -0.3, 0, 0, 12, 12),
    "hand": ("hand", LIMB_DOWN, (0, 0, 0), "hand_length", 0.5, 0.042, 0.018, 0.095, 0.6, 0.7, -0.2, 0, 0, 0, 8, 12),
    "thigh": ("thigh", LIMB_DOWN, (0, 0, 0), "thigh_length", 0.5, 0.075, 0.075, 0.225, 0.8, 1.0, -0.35, -0.35, 0, 0, 14, 16),
    "shin": ("shin", LIMB_DOWN, (0, 0, 0), "shin_length", 0.5, 0.052, 0.052, 0.22, 0.8, 1.0, -0.35, -0.35, 0, 0, 14, 12),
    "foot": ("foot", AXIS_FWD, (0, -0.045, -0.03), "foot_length", 0.5, 0.045, 0.035, 0.13, 0.6, 0.8, -0.2, -0.2, 0, 0, 8, 12),
}


def mirror_axis(a, revolute: bool):
    ax, ay, az = a
    return (ax, -ay, -az) if revolute else (-ax, ay, az)


class URDF:
    def __init__(self, name: str):
        self.name = name
        self.links = ["world"]
        self.joints: list[str] = []
        self.count = 0

    def link(self, name: str) -> str:
        self.links.append(name)
        return name

    def joint(self, name, jtype, parent, child, axis=(1, 0, 0), lower=0.0, upper=0.0, xyz=(0, 0, 0),
              rpy=(0, 0, 0), note=""):
        self.link(child)
        f = lambda v: " ".join(f"{c:.10g}" for c in v)  # noqa: E731
        s = f'  <joint name="{name}" type="{jtype}">\n'
        if note:
            s = f"  <!-- {note} -->\n" + s
        s += f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
        s += f'    <origin xyz="{f(xyz)}" rpy="{f(rpy)}"/>\n'
        if jtype != "fixed":
            s += f'    <axis xyz="{f(axis)}"/>\n'
            s += f'    <limit lower="{lower:.10g}" upper="{upper:.10g}" effort="0" velocity="0"/>\n'
        s += "  </joint>\n"
        self.joints.append(s)
        return child

    def chain(self, parent, specs, side, final_link, prefix=""):
        """Revolute chain on zero-length links; returns the last link (named final_link)."""
        cur = parent
        for i, (jn, axis, lo, hi, note) in enumerate(specs):
            a = mirror_axis(axis, True) if side == "l" else axis
            child = final_link if i == len(specs) - 1 else f"{prefix}{jn}_link"
            cur = self.joint(f"{prefix}{jn}", "revolute", cur, child, a, lo * D, hi * D,
                             note=f"AAOS (Norkin & White App. A): {note}")
        return cur

    def prismatic(self, parent, prop, side, child, prefix=""):
        default, axis, note = PROPORTIONS[prop]
        a = mirror_axis(axis, False) if side == "l" else axis
        lo, hi = (-0.1, 0.1) if default == 0 else (0.55 * default, 1.45 * default)
        return self.joint(f"{prefix}{prop}", "prismatic", parent, child, a, lo, hi,
                          note=f"internal proportion x_i: {note}")

    def root(self, child):
        n = self.joint("root_tx", "prismatic", "world", "root_tx_link", (1, 0, 0), -50, 50)
        n = self.joint("root_ty", "prismatic", n, "root_ty_link", (0, 1, 0), -50, 50)
        n = self.joint("root_tz", "prismatic", n, "root_tz_link", (0, 0, 1), -50, 50)
        n = self.joint("root_yaw", "revolute", n, "root_yaw_link", (0, 1, 0), -4 * math.pi, 4 * math.pi,
                       note="root: yaw about the world vertical (y down), wide to allow turning")
        n = self.joint("root_pitch", "revolute", n, "root_pitch_link", (1, 0, 0), -1.45, 1.45)
        n = self.joint("root_roll", "revolute", n, "root_roll_link", (0, 0, 1), -1.45, 1.45)
        return self.joint("root_align", "fixed", n, child, rpy=(math.pi, 0, 0),
                          note="body frame (x left, y up, z forward) into the world (y down)")

    def text(self, header: str) -> str:
        links = "".join(f'  <link name="{n}"/>\n' for n in self.links)
        return (f'<?xml version="1.0"?>\n<!--\n{header}\n-->\n<robot name="{self.name}">\n'
                + links + "".join(self.joints) + "</robot>\n")


def arm_chain(u: URDF, parent: str, side: str, wrist=WRIST1, forearm_twist=False, prefix=None):
    p = f"{side}_" if prefix is None else prefix
    n = u.chain(parent, SHOULDER, side, f"{p}upper_arm", p)
    n = u.prismatic(n, "upper_arm_length", side, f"{p}elbow", p)
    n = u.chain(n, ELBOW, side, f"{p}elbow_link" if forearm_twist else f"{p}forearm", p)
    if forearm_twist:
        n = u.chain(n, FOREARM, side, f"{p}forearm", p)
    n = u.prismatic(n, "forearm_length", side, f"{p}wrist", p)
    n = u.chain(n, wrist, side, f"{p}hand", p)
    u.prismatic(n, "hand_length", side, f"{p}hand_tip", p)


def leg_chain(u: URDF, parent: str, side: str):
    p = f"{side}_"
    n = u.prismatic(parent, "hip_width", side, f"{p}hip_width_link", p)
    n = u.prismatic(n, "hip_drop", side, f"{p}hip", p)
    n = u.chain(n, HIP, side, f"{p}thigh", p)
    n = u.prismatic(n, "thigh_length", side, f"{p}knee", p)
    n = u.chain(n, KNEE, side, f"{p}shin", p)
    n = u.prismatic(n, "shin_length", side, f"{p}ankle", p)
    n = u.chain(n, ANKLE, side, f"{p}foot", p)
    u.prismatic(n, "foot_length", side, f"{p}toe", p)


def human() -> tuple[str, dict]:
    u = URDF("human")
    u.root("pelvis")
    n = u.joint("spine_base", "fixed", "pelvis", "spine_base", xyz=(0, 0.10, 0),
                note="lumbar spine joint 10 cm above the hip-centre level")
    n = u.chain(n, SPINE, "c", "torso")
    n = u.prismatic(n, "spine_length", "c", "thorax")
    for side in "lr":
        m = u.prismatic("thorax", "clavicle_width", side, f"{side}_clavicle", f"{side}_")
        m = u.prismatic(m, "clavicle_drop", side, f"{side}_shoulder", f"{side}_")
        arm_chain(u, m, side)
    n = u.chain("thorax", NECK, "c", "neck")
    n = u.prismatic(n, "neck_length", "c", "head_base")
    u.prismatic(n, "head_height", "c", "head_top")
    for side in "lr":
        leg_chain(u, "pelvis", side)
    parts = {}
    for name in ("pelvis", "torso", "head"):
        parts[name] = PARTS[name]
    for side in "lr":
        for name in ("upper_arm", "forearm", "hand", "thigh", "shin", "foot"):
            parts[f"{side}_{name}"] = PARTS[name]
    joints = {"pelvis": "pelvis", "thorax": "thorax", "head": "head_top"}
    for side in "lr":
        for j, link in (("shoulder", "upper_arm"), ("elbow", "forearm"), ("wrist", "hand"),
                        ("hip", "thigh"), ("knee", "shin"), ("ankle", "foot")):
            joints[f"{side}_{j}"] = f"{side}_{link}"
    order = ["pelvis", "thorax", "head", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow",
             "r_wrist", "l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle"]
    return u, parts, {k: joints[k] for k in order}


def arm(side: str) -> tuple[str, dict]:
    u = URDF("arm" if side == "r" else "arm_left")
    u.root(f"{side}_shoulder")
    arm_chain(u, f"{side}_shoulder", side, wrist=WRIST2, forearm_twist=True)
    parts = {f"{side}_{n}": PARTS[n] for n in ("upper_arm", "forearm", "hand")}
    joints = {f"{side}_shoulder": f"{side}_upper_arm", f"{side}_elbow": f"{side}_elbow",
              f"{side}_wrist": f"{side}_hand"}
    return u, parts, joints


def shape_file(u: URDF, parts: dict, joints: dict, doc: str) -> dict:
    props = {}
    for name, (default, _axis, note) in PROPORTIONS.items():
        for pre in ("", "l_", "r_"):
            full = pre + name
            if f'name="{full}"' in "".join(u.joints):
                lo, hi = (-0.03, 0.05) if default == 0 else (0.75 * default, 1.25 * default)
                props[full] = {"default": round(default, 5), "prior": [round(lo, 5), round(hi, 5)],
                               "note": note}
    out_parts = {}
    for pname, spec in parts.items():
        side = pname[:2] if pname[:2] in ("l_", "r_") else ""
        link, axis, c0, bone, frac, *sq, n_eta, n_omega = spec
        if side == "l_":
            c0 = (-c0[0], c0[1], c0[2])
        out_parts[pname] = {
            "link": side + link, "axis": axis, "center": list(c0),
            "bone": (side + bone) if bone and (side + bone) in props else (bone if bone in props else None),
            "bone_fraction": frac,
            "superquadric": dict(zip(("a1", "a2", "a3", "eps1", "eps2", "taper_x", "taper_y",
                                      "bend_k", "bend_alpha"), sq)),
            "resolution": [n_eta, n_omega],
        }
    return {"doc": doc, "proportions": props, "parts": out_parts, "joints": joints}


HEADER = __doc__.strip().replace("--", "- -")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent.parent / "models"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name, (u, parts, joints) in {"human": human(), "arm": arm("r"), "arm_left": arm("l")}.items():
        (out / f"{name}.urdf").write_text(u.text(HEADER))
        doc = (f"Superquadric parts and internal proportions of the '{name}' model; written by "
               "scripts/make_models.py. Sizes in metres, bend_k in 1/m, angles in radians.")
        (out / f"{name}.shape.json").write_text(json.dumps(shape_file(u, parts, joints, doc), indent=1) + "\n")
        print(f"wrote {out / name}.urdf and .shape.json")


if __name__ == "__main__":
    main()
