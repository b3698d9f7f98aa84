"""Kinematic models: URDF → pytorch-kinematics chain, and the one parameter layout (DESIGN §3).

The parameter vector is ``x = (x_a, x_d, x_i)`` (§2):

* ``x_a``: the kinematic angles and the 6-DOF root (3 prismatic + 3 revolute joints);
* ``x_d``: 9 superquadric parameters per part (``torchtrack.model.superquadric.SHAPE_PARAMS``);
* ``x_i``: internal proportions, bone offsets modelled as prismatic joints of the URDF (hip and
  clavicle offsets, skull tip, bone lengths), so forward kinematics moves with them.

``ParameterLayout`` is the single description of that vector: names, groups, hard bounds (URDF
limits for x_a and x_i, physical ranges for x_d), prior intervals (shape file), the diagonal
metric ``W`` (``scale``), defaults and left/right mirror pairs. Everything else reads it.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import torch

from ..errors import InputError, read_json
from .superquadric import SHAPE_PARAMS

MODELS_DIR = Path(os.environ.get("TORCHTRACK_MODELS", Path(__file__).resolve().parents[2] / "models"))
BUILTIN_MODELS = ("human", "arm", "arm_left")
TILT = ("root_pitch", "root_roll")   # the root angles that tilt a body away from upright
ROOT_ROTATION = ("root_yaw", *TILT)  # the root's rotation (yaw about the world vertical, then the tilt)

# Physical ranges (hard bounds) of the superquadric parameters and their metric scales.
SHAPE_BOUNDS = {"a1": (0.005, 0.6), "a2": (0.005, 0.6), "a3": (0.01, 0.8), "eps1": (0.1, 1.9),
                "eps2": (0.1, 1.9), "taper_x": (-0.9, 0.9), "taper_y": (-0.9, 0.9),
                "bend_k": (-3.0, 3.0), "bend_alpha": (-math.pi, math.pi)}
SHAPE_SCALE = {"a1": 0.01, "a2": 0.01, "a3": 0.01, "eps1": 0.1, "eps2": 0.1, "taper_x": 0.1,
               "taper_y": 0.1, "bend_k": 0.5, "bend_alpha": 0.5}
SHAPE_PRIOR = {"a1": 0.25, "a2": 0.25, "a3": 0.15}  # relative prior half-width of sizes
ANGLE_SCALE, ROOT_T_SCALE, PROPORTION_SCALE = 0.1, 0.05, 0.01


def resolve_model(name_or_path: str | os.PathLike) -> tuple[Path, Path]:
    """Return (urdf, shape json) for a built-in name (``human``, ``arm``, ``arm_left``) or a path
    to a ``.urdf`` whose shape file ``<stem>.shape.json`` lies beside it."""
    s = str(name_or_path)
    urdf = MODELS_DIR / f"{s}.urdf" if s in BUILTIN_MODELS else Path(s)
    if urdf.suffix != ".urdf" and not urdf.exists():
        raise InputError(f"unknown model '{s}': give one of {', '.join(BUILTIN_MODELS)} or a .urdf path")
    if not urdf.is_file():
        raise InputError("model file not found", urdf)
    shape = urdf.with_name(urdf.stem + ".shape.json")
    if not shape.is_file():
        raise InputError(f"shape file {shape.name} missing beside the URDF", shape)
    return urdf, shape


def load_shape_file(path: Path) -> dict:
    """Read and check a model's shape file (parts, proportions, joints)."""
    spec = read_json(path, "shape")
    for key in ("parts", "proportions", "joints"):
        if not isinstance(spec.get(key), dict):
            raise InputError("missing or not an object", path, key)
    for pname, part in spec["parts"].items():
        sq = part.get("superquadric", {})
        for p in SHAPE_PARAMS:
            v = sq.get(p)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"expected a finite number, got {v!r}", path, f"parts.{pname}.superquadric.{p}")
        res = part.get("resolution")
        if not (isinstance(res, list) and len(res) == 2 and all(isinstance(r, int) and r >= 2 for r in res)
                and res[0] % 2 == 0 and res[1] % 4 == 0):
            raise InputError(f"expected [n_eta, n_omega], n_eta even and n_omega a multiple of 4, got {res!r}",
                             path, f"parts.{pname}.resolution")
        if part.get("axis") not in ("up", "down", "forward"):
            raise InputError(f"expected 'up', 'down' or 'forward', got {part.get('axis')!r}", path,
                             f"parts.{pname}.axis")
    return spec


def mirror_name(name: str) -> str | None:
    """``l_x`` ↔ ``r_x`` (also inside dotted shape names); None for a central name."""
    for a, b in (("l_", "r_"), ("r_", "l_")):
        if name.startswith(a):
            return b + name[2:]
    return None


def wrap_periodic(x: torch.Tensor, periodic: torch.Tensor | None) -> torch.Tensor:
    """x (..., D) with the columns of the (D,) bool mask ``periodic`` wrapped into [−π, π)."""
    if periodic is None or not bool(periodic.any()):                  # a CPU mask: no device read
        return x
    return torch.where(periodic.to(x.device), torch.remainder(x + math.pi, 2 * math.pi) - math.pi, x)


@dataclass
class ParameterLayout:
    """The layout of x: one entry per parameter, in the order of x.

    Attributes:
        names: parameter names, e.g. ``root_tx``, ``l_elbow_flex``, ``l_forearm.a1``,
            ``l_forearm_length``.
        groups: ``"x_a"``, ``"x_d"`` or ``"x_i"`` per parameter (§2).
        kinds: finer kind per parameter: ``root``, ``joint``, ``shape`` or ``proportion``.
        lower, upper: (D,) hard bounds (float64).
        prior_lower, prior_upper: (D,) prior intervals (equal to the bounds for x_a).
        scale: (D,) characteristic step; the metric is ``W = diag(1 / scale²)``.
        default: (D,) default (rest) parameter vector.
        mirror_pairs: (M, 2) long, indices (left, right) of mirrored parameters.
    """

    names: list[str]
    groups: list[str]
    kinds: list[str]
    lower: torch.Tensor
    upper: torch.Tensor
    prior_lower: torch.Tensor
    prior_upper: torch.Tensor
    scale: torch.Tensor
    default: torch.Tensor
    mirror_pairs: torch.Tensor
    _index: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        self._index = {n: i for i, n in enumerate(self.names)}
        ang = torch.tensor([k in ("root", "joint") and not n.startswith(("root_tx", "root_ty", "root_tz"))
                            for n, k in zip(self.names, self.kinds)])
        self._periodic = ang & ((self.upper - self.lower) >= 2 * math.pi - 1e-9)

    @property
    def dim(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise InputError(f"unknown parameter name '{name}'") from None

    def mask(self, *groups_or_kinds: str) -> torch.Tensor:
        """(D,) bool mask of the parameters in any of the given groups or kinds."""
        key = tuple(sorted(set(groups_or_kinds)))
        cache = self.__dict__.setdefault("_mask_cache", {})
        if key not in cache:
            cache[key] = torch.tensor([g in key or k in key for g, k in zip(self.groups, self.kinds)])
        return cache[key].clone()

    ROOT_TRANSLATION = ("root_tx", "root_ty", "root_tz")

    def root_translation(self) -> torch.Tensor:
        """(D,) bool mask of the root's translation columns (``ROOT_TRANSLATION``)."""
        return torch.tensor([n in self.ROOT_TRANSLATION for n in self.names])

    def metric(self, dtype=torch.float64, device=None) -> torch.Tensor:
        """(D,) diagonal of W = diag(1/scale²)."""
        return (1.0 / self.scale**2).to(dtype=dtype, device=device)

    def prior_box(self, x: torch.Tensor, weight: float = 1.0, groups=("x_i", "x_d")):
        """Soft box on the prior intervals: ``½ w Σ ((x − hi)₊² + (lo − x)₊²) / scale²`` over the
        given groups. Returns f (B,), its gradient (B, D) and its Hessian's diagonal (B, D)."""
        key = (x.dtype, str(x.device), tuple(groups))
        cache = self.__dict__.setdefault("_box_cache", {})
        if key not in cache:                      # the bounds and weights, on x's device and dtype
            kw = dict(dtype=x.dtype, device=x.device)
            cache[key] = (self.prior_lower.to(**kw), self.prior_upper.to(**kw),
                          self.mask(*groups).to(**kw) / self.scale.to(**kw) ** 2)
        lo, hi, w = cache[key]
        w = weight * w
        over, under = x > hi, x < lo
        d = torch.where(over, x - hi, torch.where(under, x - lo, torch.zeros_like(x)))
        return 0.5 * (w * d * d).sum(-1), w * d, w * (over | under)

    @property
    def periodic(self) -> torch.Tensor:
        """(D,) bool: angles whose bounds span a full turn or more (the root's heading): x and
        x ± 2π are the same pose."""
        return self._periodic

    def difference(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """a − b (..., D) with the periodic angles wrapped into [−π, π): the shortest step from b
        to a."""
        return wrap_periodic(a - b, self._periodic)

    def canonical(self, x: torch.Tensor) -> torch.Tensor:
        """x (..., D) with the periodic angles wrapped into [−π, π) (the same poses; inside the
        bounds, which span more)."""
        return wrap_periodic(x, self._periodic)

    def clamp(self, x: torch.Tensor) -> torch.Tensor:
        """Project x: (..., D) onto the box [lower, upper]."""
        lo = self.lower.to(dtype=x.dtype, device=x.device)
        hi = self.upper.to(dtype=x.dtype, device=x.device)
        return torch.maximum(torch.minimum(x, hi), lo)

    def vector(self, values: dict | None = None, batch: int | None = None, dtype=torch.float32,
               device=None) -> torch.Tensor:
        """Default x with named entries replaced; (D,) or (batch, D)."""
        x = self.default.clone()
        for k, v in (values or {}).items():
            x[self.index(k)] = float(v)
        x = x.to(dtype=dtype, device=device)
        return x if batch is None else x.expand(batch, -1).clone()

    def to_dict(self) -> dict:
        return {"dim": self.dim,
                "parameters": [{"name": n, "group": g, "kind": k, "lower": lo, "upper": hi,
                                "prior": [pl, pu], "default": d, "scale": s}
                               for n, g, k, lo, hi, pl, pu, d, s in zip(
                                   self.names, self.groups, self.kinds, self.lower.tolist(),
                                   self.upper.tolist(), self.prior_lower.tolist(),
                                   self.prior_upper.tolist(), self.default.tolist(), self.scale.tolist())],
                "mirror_pairs": [[self.names[i], self.names[j]] for i, j in self.mirror_pairs.tolist()]}


def build_layout(joint_names, joint_lower, joint_upper, joint_kind, part_names, shape_spec) -> ParameterLayout:
    """Assemble the layout from the chain's joints (pk order) and the shape file."""
    props = shape_spec["proportions"]
    names, groups, kinds, lo, hi, plo, phi, scale, default = [], [], [], [], [], [], [], [], []

    def add(n, g, k, l, h, pl, ph, s, d):
        names.append(n); groups.append(g); kinds.append(k); lo.append(l); hi.append(h)  # noqa: E702
        plo.append(pl); phi.append(ph); scale.append(s); default.append(d)  # noqa: E702

    for n, l, h, k in zip(joint_names, joint_lower, joint_upper, joint_kind):
        if n in props:
            continue
        s = ROOT_T_SCALE if k == "prismatic" else ANGLE_SCALE
        d = min(max(0.0, l), h)
        if n == "root_tz":
            d = 4.0  # in front of a camera at the origin
        add(n, "x_a", "root" if n.startswith("root_") else "joint", l, h, l, h, s, d)
    for p in part_names:
        sq = shape_spec["parts"][p]["superquadric"]
        for q in SHAPE_PARAMS:
            l, h = SHAPE_BOUNDS[q]
            v = float(sq[q])
            if not l <= v <= h:
                raise InputError(f"{v} outside [{l}, {h}]", None, f"parts.{p}.superquadric.{q}")
            w = SHAPE_PRIOR.get(q)
            pl, ph = ((max(l, v * (1 - w)), min(h, v * (1 + w))) if w else (l, h))
            add(f"{p}.{q}", "x_d", "shape", l, h, pl, ph, SHAPE_SCALE[q], v)
    for n, l, h in zip(joint_names, joint_lower, joint_upper):
        if n in props:
            pr = props[n]
            pl, ph = pr["prior"]
            add(n, "x_i", "proportion", l, h, pl, ph, PROPORTION_SCALE, float(pr["default"]))
    idx = {n: i for i, n in enumerate(names)}
    pairs = []
    for i, n in enumerate(names):
        m = mirror_name(n)
        if n.startswith("l_") and m in idx:
            pairs.append((i, idx[m]))
    f64 = lambda v: torch.tensor(v, dtype=torch.float64)  # noqa: E731
    return ParameterLayout(names, groups, kinds, f64(lo), f64(hi), f64(plo), f64(phi), f64(scale),
                           f64(default), torch.tensor(pairs, dtype=torch.long).reshape(-1, 2))
