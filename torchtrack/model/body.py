"""The body model: a pool of parameter vectors → part poses, surface nodes, normals, joints (§2, eq. 1).

    r_i = P(p_i = A(x_a, x_i, D(x_d, u_i)))

``D`` is the superquadric with its deformations (``superquadric.py``), ``A`` the kinematic
chain (pytorch-kinematics forward kinematics of the URDF, whose prismatic joints carry x_i),
and ``P`` the camera (``torchtrack.camera``).

Derivatives (DESIGN §4). The Jacobian of every part's pose, ``(B, P, 6, D)`` (linear velocity
of the frame origin, then angular velocity, both in world coordinates), is the closed-form
derivative of the forward kinematics, the same geometric Jacobian pytorch-kinematics registers
as its autograd backward, evaluated for all columns at once. (``torch.func.jacfwd`` through the
chain gives the same numbers at 25 ms for B = 7 and 3.9 s for B = 1000 here; this takes well
under a millisecond.) Derivatives of the nodes with respect to the shape x_d come from
forward-mode autograd of the superquadric. Nodes are rigid in their part, so image-point
Jacobians compose from these analytically, per part, in batched tensors.
``tests/test_body.py`` checks them against autograd of the full map and finite differences.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import pytorch_kinematics as pk
import torch

from ..errors import InputError
from ..fused import fused
from ..versions import version
from .kinematics import ParameterLayout, build_layout, load_shape_file, resolve_model
from .superquadric import SHAPE_PARAMS, grid_faces, omega_grid, shape_jacobian, surface

JOINTS15 = ("pelvis", "thorax", "head", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow",
            "r_wrist", "l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle")

# Rotation taking the superquadric's canonical frame (long axis z) into a part frame
# (x left, y up, z forward); columns are the images of the canonical x, y, z axes.
_ALIGN = {"up": [[1, 0, 0], [0, 0, 1], [0, -1, 0]],
          "down": [[1, 0, 0], [0, 0, -1], [0, 1, 0]],
          "forward": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}


class TreeKinematics:
    """Forward kinematics of a pytorch-kinematics chain in a fixed, small number of tensor operations.

    pytorch-kinematics composes the world transforms level by level of the tree (``_fk_impl``: one
    gather, matmul and scatter per level, 18 levels for the arm, 23 for the body, about 190 tensor
    operations per call); at the pool sizes of tracking (B = 3–50) that dispatch is the cost. Here
    every frame's local transform ``static_offset @ joint(q)`` is built at once (Rodrigues for the
    revolute joints, a translation for the prismatic ones), and the world transforms by pointer
    doubling: after round r each frame holds the product of the 2^r local transforms above it, so
    ceil(log2 depth) rounds (5 for both models) of one gather and one batched matmul compose the
    tree. The same numbers as ``chain.forward_kinematics_tensor`` to rounding (tested, with forward-
    and reverse-mode derivatives), in about 30 operations.

    Args:
        chain: a built ``pytorch_kinematics`` chain (its dtype and device are used).
    Call with q: (B, n_joints) in ``chain.get_joint_parameter_names()`` order; returns (F, B, 4, 4).
    """

    def __init__(self, chain):
        S = chain._static_offsets                                      # (F, 4, 4)
        F = S.shape[0]
        self.n_frames = F
        jidx = chain._joint_indices_clamped.long()                      # (F,)
        jtype = chain.joint_type_indices.long()                         # 0 fixed, 1 revolute, 2 prismatic
        axes = chain.axes.to(S)                                         # (n_joints, 3)
        a = axes[jidx] if axes.shape[0] else S.new_zeros(F, 3)          # (F, 3) each frame's joint axis
        z = torch.zeros_like(a[:, 0])
        K = torch.stack([torch.stack([z, -a[:, 2], a[:, 1]], -1), torch.stack([a[:, 2], z, -a[:, 0]], -1),
                         torch.stack([-a[:, 1], a[:, 0], z], -1)], -2)  # (F, 3, 3) cross-product matrices
        rev = (jtype == 1).to(S)[:, None, None]
        self.SR, self.St = S[:, :3, :3], S[:, :3, 3]
        self.SK = (S[:, :3, :3] @ K) * rev                                # S_R K, zero unless revolute
        self.SK2 = (S[:, :3, :3] @ K @ K) * rev
        self.Sa = (S[:, :3, :3] @ a.unsqueeze(-1)).squeeze(-1) * (jtype == 2).to(S)[:, None]   # S_R axis
        self.jidx = jidx
        self.has_joints = axes.shape[0] > 0
        # pointer doubling: slot F holds the identity; parent[root] = F
        parent = chain._direct_parent_idx.long().clone()
        parent[parent < 0] = F
        ptr = torch.cat([parent, torch.tensor([F], device=parent.device)])
        rounds = []
        while bool((ptr[:F] != F).any()):
            rounds.append(ptr.clone())                                  # (F + 1,): slot F maps to itself
            ptr = ptr[ptr]
        self.rounds = rounds
        self.bottom = S.new_tensor([0.0, 0.0, 0.0, 1.0]).view(1, 1, 1, 4)
        self.eye = torch.eye(4, dtype=S.dtype, device=S.device).view(1, 1, 4, 4)

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        B = q.shape[0]
        F = self.n_frames
        if self.has_joints:
            th = q.index_select(1, self.jidx).transpose(0, 1)[..., None, None]   # (F, B, 1, 1)
            R = self.SR.unsqueeze(1) + torch.sin(th) * self.SK.unsqueeze(1) + torch.rsub(torch.cos(th), 1) * self.SK2.unsqueeze(1)
            t = self.St.unsqueeze(1) + th[..., 0] * self.Sa.unsqueeze(1)   # (F, B, 3)
        else:
            R = self.SR.unsqueeze(1).expand(F, B, 3, 3)
            t = self.St.unsqueeze(1).expand(F, B, 3)
        T = torch.cat([torch.cat([R, t.unsqueeze(-1)], -1), self.bottom.expand(F, B, 1, 4)], -2)   # (F, B, 4, 4)
        T = torch.cat([T, self.eye.expand(1, B, 4, 4)], 0)              # slot F: the identity (stays one)
        for ptr in self.rounds:
            T = T.index_select(0, ptr) @ T
        return T[:F]


@dataclass
class BodyState:
    """Result of ``BodyModel.forward``.

    Attributes:
        part_poses: (B, P, 4, 4) world transforms of the part frames.
        nodes: (B, N, 3) world surface nodes.
        normals: (B, N, 3) outward unit normals, world.
        joints: (B, J, 3) world positions of ``BodyModel.joint_names``.
        frames: (F, B, 4, 4) all chain frames (pytorch-kinematics order), for Jacobians.
        local: (B, N, 3) nodes in their part frames.
    """

    part_poses: torch.Tensor
    nodes: torch.Tensor
    normals: torch.Tensor
    joints: torch.Tensor
    frames: torch.Tensor
    local: torch.Tensor
    spatial: dict = field(default_factory=dict, repr=False)   # Jacobians made on demand, per column plan


@dataclass
class RigidRows:
    """Jacobian rows of points that move with a part, held factored: row r is M[r] S[group[r]].

    Attributes:
        M: (R, ..., 6) each row's factor on its part's twist (``[A, r × A]`` of an image point,
            or a combination of those rows, e.g. dᵀ[A, r × A] for an edge residual).
        group: (R,) long, hypothesis · P + part of each row.
        S: (B P, 6, k) the parts' twist Jacobians on the k kinematic columns.
        batch_size: B.
        kpos: (k,) long, the kinematic columns' places among the n columns, or None when they are
            the n columns in order.
        n: Dc, the columns of the dense rows.
    """

    M: torch.Tensor
    group: torch.Tensor
    S: torch.Tensor
    batch_size: int
    kpos: torch.Tensor | None
    n: int

    @property
    def shape(self) -> tuple:
        return tuple(self.M.shape[:-1]) + (self.n,)

    def combine(self, M: torch.Tensor, group: torch.Tensor | None = None) -> "RigidRows":
        """Rows with new factors M (R', ..., 6) (linear maps of the old rows) on the same parts:
        the old groups, or ``group`` (R',)."""
        return RigidRows(M, self.group if group is None else group, self.S, self.batch_size, self.kpos, self.n)

    def _columns(self, k_last: torch.Tensor, lead: tuple) -> torch.Tensor:
        if self.kpos is None:
            return k_last
        out = k_last.new_zeros(lead + (self.n,))
        out[..., self.kpos] = k_last
        return out

    def dense(self) -> torch.Tensor:
        """(R, ..., Dc) the rows themselves."""
        R = self.M.shape[0]
        Mf = self.M.reshape(R, -1, 6)
        Jk = torch.bmm(Mf, self.S.index_select(0, self.group)).view(tuple(self.M.shape[:-1]) + (-1,))
        return self._columns(Jk, tuple(self.M.shape[:-1]))

    def gradient(self, gw: torch.Tensor) -> torch.Tensor:
        """Σ_r gw_r J_rᵀ per hypothesis for scalar rows (M: (R, 6)), gw (R,) → g (B, Dc)."""
        G, k = self.S.shape[0], self.S.shape[-1]
        g6 = self.M.new_zeros(G, 6).index_add_(0, self.group, self.M * gw[:, None])
        g = (self.S.transpose(1, 2) @ g6.unsqueeze(-1)).view(self.batch_size, -1, k).sum(1)   # (B, k)
        return self._columns(g, (self.batch_size,))

    def gradient_hessian(self, gw: torch.Tensor | None, hw: torch.Tensor):
        """Σ_r gw_r J_rᵀ and Σ_r hw_r J_r J_rᵀ per hypothesis for scalar rows (M: (R, 6)),
        gw and hw (R,) → g (B, Dc) (None when gw is None), H (B, Dc, Dc). The sums run over each
        part in 6-space first (a 6-vector and a 6 × 6 block per part), then S maps them once per
        part."""
        G, k = self.S.shape[0], self.S.shape[-1]
        B, m = self.batch_size, self.M
        q6 = m.new_zeros(G, 36).index_add_(0, self.group, (m.unsqueeze(-1) * (m * hw[:, None]).unsqueeze(1)).view(-1, 36))
        H = (self.S.transpose(1, 2) @ q6.view(G, 6, 6) @ self.S).view(B, -1, k, k).sum(1)   # (B, k, k)
        if self.kpos is not None:
            Ho = H.new_zeros(B, self.n, self.n)
            Ho[:, self.kpos.unsqueeze(-1), self.kpos] = H
            H = Ho
        return (None if gw is None else self.gradient(gw)), H


@fused
def _in_box(u: torch.Tensor, sp: torch.Tensor) -> torch.Tensor:
    """(B, Q) bool: scaled canonical points u (B, Q, 3) inside the box |u_x|, |u_y| < 1 + max
    taper (of sp (B, P, 9)), |u_z| < 1, which holds every point inside a tapered superquadric."""
    lim = (1 + sp[..., 5:7].abs().amax(dim=(1, 2))).unsqueeze(1)           # (B, 1)
    ua = u.abs()
    return (ua[..., 2] < 1) & (ua[..., 0] < lim) & (ua[..., 1] < lim)


@fused
def _inside_test(u, sp, flat, other, Qr: int, P: int, margin: float):
    """Superquadric inside-outside test F < 1 − margin of the points ``flat`` (C,) (rows b · Qr + q
    of u: (B, Qr, 3), scaled canonical coordinates) against their parts ``other[q]`` (shape
    parameters sp: (B, P, 9), tapering undone): b, q, hit (C,)."""
    b = torch.div(flat, Qr, rounding_mode="floor")
    q = flat - b * Qr
    w = u.reshape(-1, 3).index_select(0, flat)                            # (C, 3)
    c = w.abs()
    prm = sp.reshape(-1, sp.shape[-1]).index_select(0, b * P + other.index_select(0, q))
    e1, e2 = prm[:, 3], prm[:, 4]
    X = c[:, 0] / (1 + prm[:, 5] * w[:, 2]).clamp_min(1e-3)
    Y = c[:, 1] / (1 + prm[:, 6] * w[:, 2]).clamp_min(1e-3)
    i2 = torch.reciprocal(e2) * 2                                           # 2 / e2
    F = (X.pow(i2) + Y.pow(i2)).pow(e2 / e1) + c[:, 2].pow(torch.reciprocal(e1) * 2)
    return b, q, F < (1 - margin)


class BodyModel:
    """Articulated superquadric body on a pool of hypotheses.

    Args:
        model: ``"human"``, ``"arm"``, ``"arm_left"`` or a path to a ``.urdf`` with its
            ``.shape.json`` beside it.
        dtype, device: of every tensor the model makes; inputs must match.
        resolution_scale: multiplies each part's mesh resolution (the renderer uses a finer mesh).

    Example:
        >>> m = BodyModel("human")
        >>> x = m.layout.vector(batch=4)           # (4, D) rest pose, 4 m from the camera
        >>> s = m.forward(x)
        >>> s.nodes.shape[0], s.joints.shape[1:]
        (4, torch.Size([15, 3]))
    """

    def __init__(self, model="human", dtype=torch.float32, device="cpu", resolution_scale: float = 1.0):
        self.urdf_path, self.shape_path = resolve_model(model)
        self.name = self.urdf_path.stem
        self.dtype, self.device = dtype, torch.device(device)
        self.spec = load_shape_file(self.shape_path)
        self.chain = pk.build_chain_from_urdf(self.urdf_path.read_text()).to(dtype=dtype, device=self.device)
        jnames = self.chain.get_joint_parameter_names()
        jobjs = {j.name: j for j in self.chain.get_joints()}
        lo, hi = self.chain.get_joint_limits()
        kinds = [jobjs[n].joint_type for n in jnames]
        self.part_names = list(self.spec["parts"])
        self.layout: ParameterLayout = build_layout(jnames, lo, hi, kinds, self.part_names, self.spec)
        L = self.layout
        kw = dict(device=self.device)
        f2i = self.chain.frame_to_idx
        self._pk_cols = torch.tensor([L.index(n) for n in jnames], **kw)
        self._is_revolute = torch.tensor([k == "revolute" for k in kinds], **kw)
        self._dof_frame = self.chain._dof_frame_indices.to(self.device)
        self._axes = self.chain.axes.to(dtype=dtype, device=self.device)
        self._ancestor = self.chain._dof_ancestor_mask.to(dtype=dtype, device=self.device)  # (Dk, F)
        self._fk = TreeKinematics(self.chain)
        self._plans: dict = {}                 # image_jacobian's column plans, per column mask
        self._plan_last = None                 # (mask tensor, its version, its plan) of the last call
        parts = self.spec["parts"]
        self._part_frame = torch.tensor([f2i[parts[p]["link"]] for p in self.part_names], **kw)
        self._align = torch.tensor([_ALIGN[parts[p]["axis"]] for p in self.part_names], dtype=dtype, **kw)
        self._center0 = torch.tensor([parts[p]["center"] for p in self.part_names], dtype=dtype, **kw)
        bone = [parts[p].get("bone") for p in self.part_names]
        self._bone_col = torch.tensor([L.index(b) if b else -1 for b in bone], **kw)
        self._bone_dir = torch.stack([
            jobjs[b].axis.to(dtype=dtype, device=self.device) if b else torch.zeros(3, dtype=dtype, device=self.device)
            for b in bone])
        # Left parts bend at π − α so that equal left/right values give mirror-image surfaces.
        left = torch.tensor([p.startswith("l_") for p in self.part_names], **kw)
        self._alpha_sign = torch.where(left, -1.0, 1.0).to(dtype)
        self._alpha_off = torch.where(left, torch.pi, 0.0).to(dtype)
        self._bone_frac = torch.tensor([float(parts[p].get("bone_fraction", 0.0)) for p in self.part_names],
                                       dtype=dtype, **kw)
        self._shape_cols = torch.tensor([[L.index(f"{p}.{q}") for q in SHAPE_PARAMS]
                                         for p in self.part_names], **kw)  # (P, 9)
        # Nodes (grid over Ω per part, contiguous per part) and render-mesh poles.
        eo, part_of, faces, slices, nbrs, coarse = [], [], [], [], [], []
        n0 = 0
        for i, p in enumerate(self.part_names):
            r_eta, r_om = parts[p]["resolution"]
            ne = 2 * max(1, round(r_eta * resolution_scale / 2))
            no = 4 * max(1, round(r_om * resolution_scale / 4))
            g = omega_grid(ne, no, dtype=dtype, device=self.device)
            eo.append(g)
            part_of.append(torch.full((g.shape[0],), i, dtype=torch.long, device=self.device))
            slices.append((n0, n0 + g.shape[0]))
            faces.append((i, grid_faces(ne, no), ne * no))
            idx = torch.arange(ne * no).reshape(ne, no) + n0
            up = torch.cat([idx[1:], idx[-1:]])            # η + 1 (the last ring keeps itself)
            down = torch.cat([idx[:1], idx[:-1]])
            nbrs.append(torch.stack([torch.roll(idx, 1, 1), torch.roll(idx, -1, 1), down, up], -1).reshape(-1, 4))
            sub = idx[::2, ::2]                             # every other ring and column
            coarse.append(sub.reshape(-1)[grid_faces(*sub.shape)[:-2 * sub.shape[1]]])
            n0 += g.shape[0]
        self.n_nodes = n0
        self.node_eo = torch.cat(eo)                    # (N, 2)
        self.node_part = torch.cat(part_of)             # (N,)
        self.part_slices = slices
        # the nodes laid out part by part, each part padded to the largest (padding repeats node 0):
        # per-part products of small pools run as one batched matmul (image_jacobian)
        lmax = max(e - s for s, e in slices)
        self._pad_len = lmax
        self._pad_index = torch.cat([torch.cat([torch.arange(s, e), torch.zeros(lmax - (e - s), dtype=torch.long)])
                                     for s, e in slices]).to(self.device)
        self._unpad_index = torch.cat([torch.arange(e - s) + i * lmax for i, (s, e) in enumerate(slices)]).to(self.device)
        half = torch.pi / 2
        pole_eo = torch.tensor([[-half, 0.0], [half, 0.0]], dtype=dtype, device=self.device)
        self._vert_eo = torch.cat([self.node_eo, pole_eo.repeat(len(self.part_names), 1)])
        self._vert_part = torch.cat([self.node_part, torch.arange(len(self.part_names), device=self.device)
                                     .repeat_interleave(2)])
        fl = []
        for i, f, nn in faces:
            s, _ = slices[i]
            local_to_global = torch.cat([torch.arange(s, s + nn), torch.tensor([n0 + 2 * i, n0 + 2 * i + 1])])
            fl.append(local_to_global[f])
        self.faces = torch.cat(fl).to(self.device)      # (F, 3) into the mesh vertices
        self.node_faces = self.faces[(self.faces < n0).all(1)]  # (F', 3) grid triangles over the nodes only
        self.node_neighbours = torch.cat(nbrs).to(self.device)  # (N, 4): ω−1, ω+1, η−1, η+1 on the part grid
        # the grid edges a rim can cross (ω + 1 and η + 1 neighbours): two (E,) node index tensors
        ea = torch.arange(self.node_neighbours.shape[0], device=self.device).repeat(2)
        eb = self.node_neighbours[:, [1, 3]].T.reshape(-1)
        self.rim_edges = (ea[ea != eb], eb[ea != eb])
        # a quarter-resolution surface over a subset of the nodes, for occlusion z-buffers
        self.occluder_faces = torch.cat(coarse).to(self.device)
        # kinematic neighbours: each part and its nearest ancestor part (where volumes interpenetrate)
        pf = self._part_frame.tolist()
        adj = []
        for i, fi in enumerate(pf):
            anc = [int(a) for a in self.chain.parents_indices[fi].tolist()[:-1]][::-1]
            parent = next((pf.index(a) for a in anc if a in pf), None)
            if parent is not None:
                adj += [(i, parent), (parent, i)]
        self.part_adjacency = torch.tensor(adj, dtype=torch.long, device=self.device).reshape(-1, 2)
        pn, po = [], []                                                       # (node, adjacent part) pairs
        for p, o in adj:
            idx = torch.arange(*self.part_slices[p])
            pn.append(idx)
            po.append(torch.full_like(idx, o))
        self._pair_node = torch.cat(pn).to(self.device) if pn else torch.zeros(0, dtype=torch.long, device=self.device)
        self._pair_other = torch.cat(po).to(self.device) if po else torch.zeros(0, dtype=torch.long, device=self.device)

        jspec = self.spec["joints"]
        self.joint_names = list(jspec)
        self._joint_frame = torch.tensor([f2i[jspec[j]] for j in self.joint_names], **kw)
        self._shape_cache = None
        if len(self._pair_node):   # keep the pairs within twice the other part's size at rest: only these meet
            x0 = self.layout.vector(batch=1, dtype=dtype, device=self.device)
            c = self._canonical_in(x0, self.forward(x0, cache=False), self._pair_node, self._pair_other)[0]
            near = (c / self._shape_params(x0)[0, self._pair_other, :3]).norm(dim=-1) < 2.0
            self._pair_node, self._pair_other = self._pair_node[near], self._pair_other[near]
        # the pairs as contiguous node ranges, one per (part, adjacent part): (lo, hi, other, start)
        # (the ranges also span nodes between the pairs: ``_range_pair`` marks the pairs themselves)
        self._bury_ranges, rn, ro, rp = [], [], [], []
        pn, po = self._pair_node.cpu(), self._pair_other.cpu()
        start = 0
        for p, o in adj:
            sel = pn[(self.node_part.cpu()[pn] == p) & (po == o)]
            if sel.numel() == 0:
                continue
            lo, hi = int(sel.min()), int(sel.max()) + 1
            self._bury_ranges.append((lo, hi, o, start))
            rn.append(torch.arange(lo, hi))
            ro.append(torch.full((hi - lo,), o))
            rp.append(torch.zeros(hi - lo, dtype=torch.bool).index_fill_(0, sel - lo, True))
            start += hi - lo
        cat = lambda ts, dt: (torch.cat(ts) if ts else torch.zeros(0, dtype=dt)).to(self.device)  # noqa: E731
        self._range_node, self._range_other = cat(rn, torch.long), cat(ro, torch.long)
        self._range_pair = cat(rp, torch.bool)

    # ------------------------------------------------------------------ basics
    @property
    def dim(self) -> int:
        return self.layout.dim

    @property
    def n_parts(self) -> int:
        return len(self.part_names)

    @property
    def is_arm(self) -> bool:
        """A limb on its own (no hips): its clicks pin down neither the trunk nor the proportions."""
        return not any(n.endswith("hip_flex") for n in self.layout.names)

    def set_proportions(self, values: dict, source=None) -> None:
        """Make ``values`` (x_i layout name → value, any subset; metres for lengths) this model's
        default proportions: the rest vector ``layout.vector()`` starts from and the initialisation's
        prior pulls to (``InitConfig.hold_proportions`` holds them). For a subject whose bone lengths
        are known (measured, or fitted by ``torchtrack.ik.fit_proportions``). A name that is not
        one of the model's x_i, a value that is not a finite number or one outside the parameter's
        bounds raise ``InputError`` naming ``source`` (a file, if any) and the field."""
        L = self.layout
        xi = L.mask("x_i")
        names = [n for n, k in zip(L.names, xi) if k]
        if not isinstance(values, dict):
            raise InputError(f"proportions must be an object of name → value, got {type(values).__name__}", source)
        new = L.default.clone()
        for n, v in values.items():
            if n not in names:
                raise InputError(f"'{n}' is not one of the {self.name} model's proportions ({', '.join(names)})",
                                 source, f"proportions.{n}")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"must be a finite number, got {v!r}", source, f"proportions.{n}")
            i = L.index(n)
            lo, hi = float(L.lower[i]), float(L.upper[i])
            tol = 1e-6 * max(1.0, abs(lo), abs(hi))         # a bound that went through float32 is in
            if not lo - tol <= v <= hi + tol:
                raise InputError(f"{v} is outside the parameter's bounds [{lo:.4g}, {hi:.4g}]", source,
                                 f"proportions.{n}")
            new[i] = min(max(float(v), lo), hi)
        L.default = new

    def _check(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim == 1:
            x = x.unsqueeze(0)
        if x.ndim != 2 or x.shape[1] != self.dim:
            raise ValueError(f"x must have shape (B, {self.dim}), got {tuple(x.shape)}")
        self._check_kind(x)
        return x

    def _check_kind(self, x: torch.Tensor) -> None:
        if x.dtype != self.dtype or x.device.type != torch.device(self.device).type:
            raise ValueError(f"x is {x.dtype} on {x.device} but the {self.name} model is {self.dtype} on "
                             f"{self.device}: build BodyModel(..., dtype=, device=) to match, or convert x")

    def frames(self, x: torch.Tensor) -> torch.Tensor:
        """All chain frames, (F, B, 4, 4), for x: (B, D)."""
        self._check_kind(x)
        return self._fk(x.index_select(1, self._pk_cols))

    def _shape_params(self, x: torch.Tensor) -> torch.Tensor:
        """(B, P, 9) superquadric parameters of every part, bending angle mirrored on the left."""
        sp = x.index_select(1, self._shape_cols.reshape(-1)).view(x.shape[0], *self._shape_cols.shape)
        alpha = self._alpha_off + self._alpha_sign * sp[..., 8]
        return torch.cat([sp[..., :8], alpha.unsqueeze(-1)], dim=-1)

    SHAPE_CACHE = 16                # distinct (x_d, bone lengths) whose part surfaces are kept

    def _local_surface(self, x: torch.Tensor, eo: torch.Tensor, part_idx: torch.Tensor, cache: bool = True):
        """Points and normals in the part frames, (B, M, 3) each, for Ω coordinates eo: (M, 2).

        The surfaces depend only on x_d and the bone lengths, which tracking holds: they are built
        once per distinct shape in the pool (a pool whose hypotheses all share one is broadcast)
        and the last ``SHAPE_CACHE`` shapes are kept and reused. (Until session 17 one shape was
        kept and only a pool that shared it was served, so a pool that kept hypotheses of two
        shapes from its initialisation rebuilt every surface at every evaluation: ~30 % of a body
        frame.)
        """
        B = x.shape[0]
        sp = self._shape_params(x)                                    # (B, P, 9)
        bone_len = torch.where(self._bone_col >= 0, x[:, self._bone_col.clamp_min(0)], torch.zeros_like(x[:, :1]))
        if not cache or x.requires_grad or torch._C._functorch.is_functorch_wrapped_tensor(x):
            return self._build_surface(sp, bone_len, eo, part_idx)        # derivatives through the shape
        key = torch.cat([sp.flatten(1), bone_len], dim=1)             # (B, P*10)
        if B == 1 or bool((key == key[:1]).all()):
            uniq, inv = key[:1], None
        else:
            uniq, inv = torch.unique(key, dim=0, return_inverse=True)  # (U, P*10), (B,)
        entries = self._shape_cache = [c for c in (self._shape_cache or [])
                                       if c[0] is eo and c[1].shape == key.shape[1:] and c[1].dtype == key.dtype]
        found = [None] * uniq.shape[0]
        if entries:
            hit = (uniq.unsqueeze(1) == torch.stack([c[1] for c in entries]).unsqueeze(0)).all(-1)   # (U, E)
            for u, e in zip(*[t.tolist() for t in torch.nonzero(hit, as_tuple=True)]):
                found[u] = entries[e]
        missing = [u for u, f in enumerate(found) if f is None]
        if missing:
            if inv is None:
                rows = [0]
            else:                                                     # a row of each missing shape
                first = torch.full((uniq.shape[0],), B, dtype=torch.long, device=x.device).scatter_reduce(
                    0, inv, torch.arange(B, device=x.device), "amin")
                rows = first[missing]
            q, n = self._build_surface(sp[rows], bone_len[rows], eo, part_idx)
            for j, u in enumerate(missing):
                found[u] = (eo, uniq[u].clone(), q[j:j + 1], n[j:j + 1])
                entries.append(found[u])
            del entries[:-self.SHAPE_CACHE]
        if len(found) == 1:
            return found[0][2].expand(B, -1, -1), found[0][3].expand(B, -1, -1)
        q = torch.cat([f[2] for f in found]).index_select(0, inv)
        n = torch.cat([f[3] for f in found]).index_select(0, inv)
        return q, n

    def _build_surface(self, sp: torch.Tensor, bone_len: torch.Tensor, eo: torch.Tensor, part_idx: torch.Tensor):
        """Points and normals (B', M, 3) of the parts' surfaces for shape parameters sp (B', P, 9)
        and bone lengths (B', P)."""
        q, n = surface(sp[:, part_idx], eo)
        q = torch.einsum("mij,bmj->bmi", self._align[part_idx], q)
        n = torch.einsum("mij,bmj->bmi", self._align[part_idx], n)
        c = self._center0 + (self._bone_frac * bone_len).unsqueeze(-1) * self._bone_dir  # (B', P, 3)
        return q + c[:, part_idx], n

    def forward(self, x: torch.Tensor, cache: bool = True) -> BodyState:
        """Evaluate the model.

        Args:
            x: (B, D) parameter vectors (layout order), dtype and device of the model.
            cache: reuse the part surfaces while x_d and the bone lengths are unchanged and the
                same for all rows. Pass False under forward-mode autodiff or vmap.

        Returns:
            ``BodyState`` with part poses (B, P, 4, 4), nodes and normals (B, N, 3), joints (B, J, 3).
        """
        x = self._check(x)
        T = self.frames(x)
        poses = T[self._part_frame].transpose(0, 1)                 # (B, P, 4, 4)
        local, nloc = self._local_surface(x, self.node_eo, self.node_part, cache)
        nodes, normals = self._rigid(poses, local, nloc)
        joints = T[self._joint_frame, :, :3, 3].transpose(0, 1)
        return BodyState(poses, nodes, normals, joints, T, local)

    __call__ = forward

    RIGID_GATHER = 50_000     # pools of up to this many nodes in all move in one gather

    def _rigid(self, poses, local, nloc):
        """Move part-frame points (B, N, 3) and normals by their part's pose: a small pool with
        every node's rotation gathered (a few operations), a large one with one matmul per part."""
        B = poses.shape[0]
        R = poses[..., :3, :3].transpose(-1, -2)                     # (B, P, 3, 3), row-vector form
        t = poses[..., :3, 3]
        N = local.shape[1]
        if B * N <= self.RIGID_GATHER:
            Rn = R.index_select(1, self.node_part)                   # (B, N, 3, 3)
            pts = torch.stack([local.expand(B, -1, -1), nloc.expand(B, -1, -1)], 2)   # (B, N, 2, 3)
            out = pts @ Rn
            return out[:, :, 0] + t.index_select(1, self.node_part), out[:, :, 1]
        nodes = local.new_empty(B, N, 3)
        normals = local.new_empty(B, N, 3)
        for p, (s, e) in enumerate(self.part_slices):
            nodes[:, s:e] = torch.baddbmm(t[:, p, None], local[:, s:e].expand(B, -1, -1), R[:, p])
            normals[:, s:e] = nloc[:, s:e].expand(B, -1, -1) @ R[:, p]
        return nodes, normals

    def joints(self, x: torch.Tensor, frames: torch.Tensor | None = None) -> torch.Tensor:
        """(B, J, 3) world joint positions, named ``joint_names`` (kinematics only, no surface);
        ``frames`` (F, B, 4, 4): x's ``frames(x)`` if already computed."""
        T = self.frames(self._check(x)) if frames is None else frames
        return T[self._joint_frame, :, :3, 3].transpose(0, 1)

    def mesh(self, x: torch.Tensor):
        """Closed triangle mesh for rendering.

        Returns:
            vertices (B, V, 3), normals (B, V, 3), faces (F, 3) long, vertex_part (V,), local
            (B, V, 3) positions in the part frames: the nodes first, then two poles per part.
        """
        x = self._check(x)
        T = self.frames(x)
        poses = T[self._part_frame].transpose(0, 1)
        local, nloc = self._local_surface(x, self._vert_eo, self._vert_part)
        R = poses[:, self._vert_part, :3, :3]
        t = poses[:, self._vert_part, :3, 3]
        v = (R * local.unsqueeze(-2)).sum(-1) + t
        n = (R * nloc.unsqueeze(-2)).sum(-1)
        return v, n, self.faces, self._vert_part, local

    def _canonical_frames(self, x, state, sl=slice(None)):
        """Every part's canonical superquadric frame for hypotheses ``sl``: a world point p (row
        vector) has canonical coordinates ``p @ Rc − off``; Rc (B', P, 3, 3), off (B', P, 3)."""
        bone_len = torch.where(self._bone_col >= 0, x[:, self._bone_col.clamp_min(0)], torch.zeros_like(x[:, :1]))
        centre = self._center0 + (self._bone_frac * bone_len).unsqueeze(-1) * self._bone_dir   # (B', P, 3)
        T = state.part_poses[sl]
        Rc = T[..., :3, :3] @ self._align                                  # (B', P, 3, 3) canonical → world
        off = (T[..., None, :3, 3] @ Rc).squeeze(-2) + (centre.unsqueeze(-2) @ self._align).squeeze(-2)
        return Rc, off

    def _canonical_in(self, x, state, node, other, sl=slice(None)):
        """Nodes ``node`` (Q,) of hypotheses ``sl`` in the canonical superquadric frames of parts
        ``other`` (Q,): (B', Q, 3)."""
        Rc, off = self._canonical_frames(x, state, sl)
        return (state.nodes[sl][:, node].unsqueeze(-2) @ Rc[:, other]).squeeze(-2) - off[:, other]

    def inside_neighbours(self, x: torch.Tensor, state: BodyState, margin: float = 0.0) -> torch.Tensor:
        """(B, N) bool: nodes lying inside the volume of a kinematically adjacent part (the rims
        of end caps buried in the next limb at a joint), by the superquadric inside-outside
        function with tapering undone (bending ignored), F < (1 − margin).

        The (node, adjacent part) pairs are those within twice the adjacent part's size in the
        rest pose, held in one contiguous node range per (part, adjacent part): each range moves
        into the adjacent part's canonical frame, scaled by its sizes, with one matrix product;
        the inside-outside function is evaluated only where that point lies in the part's
        bounding box (widened by the tapering), which holds every point with F < 1."""
        B, N = x.shape[0], self.n_nodes
        out = torch.zeros(B * N, dtype=torch.bool, device=x.device)
        if not self._bury_ranges:
            return out.view(B, N)
        sp = self._shape_params(x)                                        # (B, P, 9)
        Rc, off = self._canonical_frames(x, state)
        inv_a = torch.reciprocal(sp[..., :3].clamp_min(1e-9))                          # (B, P, 3)
        Rs = Rc * inv_a.unsqueeze(-2)                                      # columns scaled by 1 / a
        offs = -(off * inv_a)
        nodes = state.nodes
        if B * self._range_node.numel() <= self.RIGID_GATHER:            # a small pool: one gather
            ro = self._range_other
            u = ((nodes.index_select(1, self._range_node).unsqueeze(-2) @ Rs.index_select(1, ro)).squeeze(-2)
                 + offs.index_select(1, ro))
        else:                                                             # (B, Qr, 3) scaled canonical
            u = x.new_empty(B, self._range_node.numel(), 3)
            for lo, hi, o, s in self._bury_ranges:
                u[:, s:s + hi - lo] = torch.baddbmm(offs[:, o, None], nodes[:, lo:hi], Rs[:, o])
        box = _in_box(u, sp) & self._range_pair
        Qr, P = u.shape[1], sp.shape[1]
        flat = torch.nonzero(box.view(-1)).squeeze(1)                     # b · Qr + q
        b, q, hit = _inside_test(u, sp, flat, self._range_other, Qr, P, margin)
        out[(b * N + self._range_node[q])[hit]] = True
        return out.view(B, N)

    # ------------------------------------------------------------ derivatives
    def part_jacobian(self, x: torch.Tensor, frames: torch.Tensor | None = None,
                      cols: torch.Tensor | None = None) -> torch.Tensor:
        """Jacobian of every part pose with respect to x.

        Args:
            x: (B, D).
            frames: (F, B, 4, 4) from ``frames(x)`` if already computed.
            cols: (D,) bool mask of the columns wanted (default all).

        Returns:
            (B, P, 6, Dc): rows 0-2 the velocity of the part-frame origin, rows 3-5 the angular
            velocity, world coordinates; zero for columns that do not move the part (x_d).
        """
        x = self._check(x)
        T = self.frames(x) if frames is None else frames
        S = self._spatial_jacobian(T, self._part_frame)             # (B, P, 6, Dk)
        return self._to_columns(S, cols)

    def _spatial_jacobian(self, T: torch.Tensor, frame_idx: torch.Tensor) -> torch.Tensor:
        Tj = T[self._dof_frame]                                       # (Dk, B, 4, 4)
        a = (Tj[..., :3, :3] @ self._axes[:, None, :, None]).squeeze(-1)  # (Dk, B, 3) world axes
        o = Tj[..., :3, 3]
        tf = T[frame_idx, :, :3, 3]                                   # (P, B, 3)
        arm = tf.unsqueeze(0) - o.unsqueeze(1)                        # (Dk, P, B, 3)
        a_ = a.unsqueeze(1).expand_as(arm)
        rev = self._is_revolute[:, None, None, None]
        v = torch.where(rev, torch.cross(a_, arm, dim=-1), a_)
        w = torch.where(rev, a_, torch.zeros_like(a_))
        m = self._ancestor[:, frame_idx][..., None, None]             # (Dk, P, 1, 1)
        S = torch.cat([v, w], dim=-1) * m                             # (Dk, P, B, 6)
        return S.permute(2, 1, 3, 0)                                  # (B, P, 6, Dk)

    def _to_columns(self, S_k: torch.Tensor, cols: torch.Tensor | None) -> torch.Tensor:
        """Scatter (…, Dk) kinematic columns into (…, Dc) selected x columns."""
        out = S_k.new_zeros(S_k.shape[:-1] + (self.dim,))
        out[..., self._pk_cols] = S_k
        return out if cols is None else out[..., cols.to(self.device)]

    def _column_plan(self, cols: torch.Tensor | None) -> dict:
        """Where the columns ``cols`` (D,) bool (None: all) go in J, made once per mask: their
        count, the kinematic columns among them (device index or None) and their places, whether
        those are J's first columns in order, and the shape and bone-length columns' places."""
        last = self._plan_last                         # the same mask tensor as last time: no copy to the CPU
        if last is not None and last[0] is cols and (cols is None or last[1] == version(cols)):
            return last[2]
        mask = cols
        cols = torch.ones(self.dim, dtype=torch.bool) if cols is None else cols.cpu()
        key = tuple(cols.tolist())
        cache = self._plans
        if key not in cache:
            colidx = torch.nonzero(cols).squeeze(1)
            pos = torch.full((self.dim,), -1, dtype=torch.long)
            pos[colidx] = torch.arange(len(colidx))
            pk = self._pk_cols.cpu()
            kin_sel = cols[pk]
            kpos = pos[pk[kin_sel]]
            shape_pos = pos[self._shape_cols.cpu()]                  # (P, 9)
            bone_pos = torch.where(self._bone_col.cpu() >= 0, pos[self._bone_col.cpu().clamp_min(0)], -1)
            cache[key] = {"n": len(colidx),
                          "kin_sel": torch.nonzero(kin_sel).squeeze(1).to(self.device) if bool(kin_sel.any()) else None,
                          "kpos": kpos.to(self.device),
                          "kin_identity": len(kpos) == len(colidx) and bool((kpos == torch.arange(len(kpos))).all()),
                          "shape_pos": shape_pos, "bone_pos": bone_pos,
                          "any_shape": bool((shape_pos >= 0).any() or (bone_pos >= 0).any())}
        self._plan_last = (mask, None if mask is None else version(mask), cache[key])
        return cache[key]

    def image_jacobian_rows(self, x: torch.Tensor, st: BodyState, camera, batch: torch.Tensor, node: torch.Tensor,
                            cols: torch.Tensor | None = None, node_b: torch.Tensor | None = None,
                            t: torch.Tensor | None = None):
        """The image Jacobian of some nodes only: rows of ``image_jacobian``'s J.

        Args:
            x: (B, D); st: ``forward(x)``.
            batch, node: (R,) long, the hypothesis and node of each row.
            cols: (D,) bool mask of the columns wanted (default all).
            node_b, t: (R,) long and (R,): rows for the points between ``node`` and ``node_b``
                (a grid edge of one part), ``(1 − t) J[node] + t J[node_b]`` with t held fixed.

        Returns:
            ``RigidRows`` (J = M S of each row's part, never formed unless asked: ``dense()``)
            when ``cols`` are all kinematic (tracking's x_a), else the dense (R, 2, Dc) rows of
            the full J (shape or bone-length columns). Both equal ``image_jacobian(x, camera,
            cols)[2][batch, node]``.

        The cost needs J only at its contour and visible interior nodes (about 40 % of them), and
        g and H only through Jᵀ(·) and Jᵀ W J: a node moves with its part, J = M S with M = [A, r×A]
        (2, 6) of the node and S (6, k) the part's twist Jacobian, so g and H gather per part in
        6-vectors and 6 × 6 blocks (``RigidRows.gradient_hessian``) before S is applied once.
        """
        plan = self._column_plan(cols)
        if plan["any_shape"] or plan["kin_sel"] is None:                # once per state and column mask
            J = st.spatial.get(("dense", id(plan)))
            if J is None:
                J = st.spatial[("dense", id(plan))] = self.image_jacobian(x, camera, cols, st)[2]
            Jr = J[batch, node]
            return Jr if node_b is None else torch.lerp(Jr, J[batch, node_b], t[:, None, None])
        S = st.spatial.get(id(plan))
        if S is None:                                               # once per state and column mask
            Sk = self._spatial_jacobian(st.frames, self._part_frame)[..., plan["kin_sel"]]  # (B, P, 6, k)
            S = st.spatial[id(plan)] = Sk.reshape(-1, 6, Sk.shape[-1])                       # (B P, 6, k)
        part = self.node_part[node]
        R = node.shape[0]
        origin = st.part_poses[..., :3, 3].reshape(-1, 3).index_select(0, batch * st.part_poses.shape[1] + part)  # (R, 3)
        if node_b is not None:                                      # both ends in one pass
            bb, nn, origin = batch.repeat(2), torch.cat([node, node_b]), origin.repeat(2, 1)
        else:
            bb, nn = batch, node
        X = st.nodes.reshape(-1, 3).index_select(0, bb * st.nodes.shape[1] + nn)
        A = camera.project_jacobian(X)                                                 # (R', 2, 3)
        M = torch.cat([A, torch.cross((X - origin).unsqueeze(1).expand_as(A), A, dim=-1)], dim=-1)  # [A, r × A]
        if node_b is not None:
            M = torch.lerp(M[:R], M[R:], t[:, None, None])
        return RigidRows(M, batch * len(self.part_slices) + part, S, x.shape[0],
                         None if plan["kin_identity"] else plan["kpos"], plan["n"])

    def image_jacobian(self, x: torch.Tensor, camera, cols: torch.Tensor | None = None,
                       state: BodyState | None = None):
        """Image points of the nodes and their Jacobian with respect to x.

        Args:
            x: (B, D).
            camera: ``torchtrack.camera.Camera``.
            cols: (D,) bool mask of the columns wanted (default all); tracking passes x_a only.
            state: ``forward(x)`` if already made.

        Returns:
            uv (B, N, 2), depth (B, N), J (B, N, 2, Dc), and the ``BodyState``.
        """
        x = self._check(x)
        plan = self._column_plan(cols)
        st = self.forward(x) if state is None else state
        uv, depth = camera.project(st.nodes)
        A = camera.project_jacobian(st.nodes)                        # (B, N, 2, 3)
        B, N = uv.shape[:2]
        J = uv.new_zeros(B, N, 2, plan["n"])
        if plan["kin_sel"] is not None:
            S = self._spatial_jacobian(st.frames, self._part_frame)[..., plan["kin_sel"]]  # (B,P,6,k)
            kpos = plan["kpos"]
            t = st.part_poses[:, self.node_part, :3, 3]
            r = st.nodes - t                                          # (B, N, 3)
            M = torch.cat([A, torch.cross(r.unsqueeze(2).expand_as(A), A, dim=-1)], dim=-1)  # (B, N, 2, 6)
            k = S.shape[-1]
            Jk = J if plan["kin_identity"] else uv.new_empty(B, N, 2, k)
            P = len(self.part_slices)
            if B * N <= self.RIGID_GATHER:                            # one matmul over (hypothesis, part)
                Mp = M.index_select(1, self._pad_index).view(B * P, self._pad_len * 2, 6)
                Jp = torch.bmm(Mp, S.reshape(B * P, 6, k)).view(B, P * self._pad_len, 2, k)
                torch.index_select(Jp, 1, self._unpad_index, out=Jk)
            else:
                for p, (s, e) in enumerate(self.part_slices):
                    Jk[:, s:e] = torch.bmm(M[:, s:e].reshape(B, -1, 6), S[:, p]).view(B, e - s, 2, k)
            if Jk is not J:
                J[..., kpos] = Jk
        shape_pos, bone_pos = plan["shape_pos"], plan["bone_pos"]
        if plan["any_shape"]:
            sp = self._shape_params(x)                                # (B, P, 9)
            dq = shape_jacobian(sp[:, self.node_part], self.node_eo)  # (B, N, 3, 9) canonical
            dq[..., 8] *= self._alpha_sign[self.node_part][:, None]
            R = st.part_poses[:, self.node_part, :3, :3] @ self._align[self.node_part]  # canonical → world
            AR = A @ R                                                # (B, N, 2, 3)
            Ap = A @ st.part_poses[:, self.node_part, :3, :3]         # part → image
            for p, (s, e) in enumerate(self.part_slices):
                sel = shape_pos[p] >= 0
                if sel.any():
                    J[:, s:e][..., shape_pos[p][sel].to(self.device)] += AR[:, s:e] @ dq[:, s:e][..., sel.to(self.device)]
                if bone_pos[p] >= 0:
                    d = (self._bone_frac[p] * self._bone_dir[p])      # d(centre)/dL in the part frame
                    J[:, s:e, :, int(bone_pos[p])] += Ap[:, s:e] @ d
        return uv, depth, J, st
