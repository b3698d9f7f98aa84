"""Joint offsets calibrated from the clicks (beyond the paper; session 24).

The tracker fits its own body's surface to the image, and its joints are that body's joint
centres. A person is not the model: their joint centres sit elsewhere in the silhouette (wider or
lower hips, a head joint at another height, a knee lower along the leg), so on the click frame the
pose that fits the contours best puts the model's joints several pixels from where the user
clicked them, and every later frame inherits the same error. What the user clicked is the
definition of the joints they want back.

``fit_joint_offsets`` measures, on the click frame, each clicked joint's image residual against
the tracked pose and turns it into a small 3D offset fixed in the frame of the body part that
carries the joint (a shoulder's and a hip's in the torso's and pelvis' frames, an elbow's in the
upper arm's, a wrist's in the forearm's, a knee's in the thigh's, an ankle's in the shin's; the
pelvis, thorax and head in their own). ``offset_joints`` adds them to the model's joints for any
pose, so they move with the parts through the sequence. The offsets change only the joints the
tracker reports (``joints3d``, ``joints2d``), never the cost or the poses it tracks.

A click fixes two of an offset's three components; the third, along the viewing ray, is not
observed and is set to zero (the least-norm offset). Residuals under ``floor`` pixels are taken
for click noise and shrunk away (a soft threshold: the residual's length minus ``floor``), and a
longer offset than ``max_offset`` metres is shortened to it: a residual that large is mostly a pose
error of the click frame rather than a difference of bodies, and is not carried whole through the
sequence (on the foreign bodies of the README's *Session 24* the longest offset was 6 cm).
"""
from __future__ import annotations

import torch

# the joint whose part carries each joint's offset, by name (a side's prefix kept); a joint whose
# carrier is not in the model (an arm's shoulder) takes the root's frame, and a joint not named
# here (a model of another skeleton) its own frame
CARRIER = {"shoulder": "thorax", "elbow": "shoulder", "wrist": "elbow", "hip": "pelvis", "knee": "hip",
           "ankle": "knee"}
ROOT_FRAME = "root_roll_link"


def offset_carriers(model) -> list[int]:
    """Per joint of the model, the joint whose frame carries its offset (its own index for the
    pelvis, thorax, head and any joint ``CARRIER`` does not name; −1 for the root's frame, where
    the carrier is not in the model: an arm's shoulder)."""
    names = model.joint_names
    out = []
    for i, name in enumerate(names):
        side, base = (name[0], name[2:]) if name[:2] in ("l_", "r_") else ("", name)
        carrier = CARRIER.get(base)
        if carrier is None:
            out.append(i)
            continue
        cname = carrier if carrier in ("thorax", "pelvis") else f"{side}_{carrier}"
        out.append(names.index(cname) if cname in names else -1)
    return out


def offset_frames(model) -> torch.Tensor:
    """(J,) long: the chain frame (an index into ``model.frames``) whose rotation carries each of
    the model's joints' offsets (``offset_carriers``); made once per model."""
    cached = model.__dict__.get("_offset_frames")
    if cached is None:
        jf = model._joint_frame.tolist()
        root = model.chain.frame_to_idx.get(ROOT_FRAME)
        out = [jf[c] if c >= 0 else (root if root is not None else jf[i]) for i, c in enumerate(offset_carriers(model))]
        cached = model.__dict__["_offset_frames"] = torch.tensor(out, dtype=torch.long, device=model.device)
    return cached


def offset_joints(model, x: torch.Tensor, offsets: torch.Tensor | None) -> torch.Tensor:
    """(B, J, 3) world joints of poses x (B, D) with ``offsets`` (J, 3), metres in each joint's
    carrier frame (``offset_frames``), added; the model's own joints when ``offsets`` is None."""
    if offsets is None:
        return model.joints(x)
    T = model.frames(x)                                                  # (F, B, 4, 4)
    j = model.joints(x, frames=T)                                        # (B, J, 3)
    R = T[offset_frames(model), :, :3, :3].transpose(0, 1)               # (B, J, 3, 3)
    return j + (R @ offsets.to(R).unsqueeze(-1)).squeeze(-1)


def fit_joint_offsets(model, camera, x: torch.Tensor, clicks: dict, floor: float = 1.0,
                      max_offset: float = 0.1, iterations: int = 3) -> tuple[torch.Tensor, dict]:
    """Offsets (J, 3) that move the joints of pose x (D,) onto the clicks.

    Args:
        model, camera: the tracker's (the camera of the clicks' pixels, in the pose's world).
        x: (D,) the tracked pose of the click frame. clicks: joint name → (u, v) pixels; joints
            not clicked keep a zero offset.
        floor: px; each residual's length is shrunk by this much (click noise is not carried).
        max_offset: m; the longest offset (a longer one is scaled down to it).
        iterations: Gauss-Newton steps of the least-norm solve (the projection is nonlinear).

    Returns:
        offsets (J, 3) in each joint's carrier frame, and a report: the residuals before and after
        (px, per clicked joint) and each offset's length (m).
    """
    names = model.joint_names
    sel = [i for i, n in enumerate(names) if n in clicks]
    dt, dev = x.dtype, x.device
    offsets = torch.zeros(len(names), 3, dtype=dt, device=dev)
    if not sel:
        return offsets, {"joints": [], "residual_px": [], "after_px": [], "length_m": []}
    idx = torch.tensor(sel, dtype=torch.long, device=dev)
    c = torch.tensor([list(clicks[names[i]]) for i in sel], dtype=dt, device=dev)       # (S, 2)
    cam = camera.to(dtype=dt, device=dev)
    T = model.frames(x[None])
    P = model.joints(x[None], frames=T)[0].index_select(0, idx)                         # (S, 3) world
    R = T[offset_frames(model)[idx], 0, :3, :3]                                         # (S, 3, 3)
    uv0 = cam.project(P[None])[0][0]
    r0 = c - uv0
    n0 = r0.norm(dim=-1, keepdim=True)
    target = uv0 + r0 * (1 - floor / n0.clamp_min(1e-12)).clamp_min(0.0)                 # soft threshold
    d = torch.zeros_like(P)                                                             # world offsets
    for _ in range(iterations):
        Q = P + d
        A = cam.project_jacobian(Q[None])[0]                                            # (S, 2, 3)
        r = target - cam.project(Q[None])[0][0]
        # the least-norm offset of the linearised projection, A (d' − d) = r: d' = Aᵀ (A Aᵀ)⁻¹ (r + A d),
        # which converges to the nearest point of the click's viewing ray (no motion along it)
        AAt = A @ A.transpose(1, 2) + 1e-12 * torch.eye(2, dtype=dt, device=dev)
        rhs = r + (A @ d.unsqueeze(-1)).squeeze(-1)
        d = (A.transpose(1, 2) @ torch.linalg.solve(AAt, rhs.unsqueeze(-1))).squeeze(-1)
    length = d.norm(dim=-1, keepdim=True)
    d = d * (max_offset / length.clamp_min(1e-12)).clamp(max=1.0)
    offsets[idx] = (R.transpose(1, 2) @ d.unsqueeze(-1)).squeeze(-1)
    after = (c - cam.project((P + d)[None])[0][0]).norm(dim=-1)
    report = {"joints": [names[i] for i in sel], "residual_px": r0.norm(dim=-1).tolist(),
              "after_px": after.tolist(), "length_m": d.norm(dim=-1).tolist()}
    return offsets, report
