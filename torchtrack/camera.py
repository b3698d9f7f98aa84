"""Calibrated pinhole camera (the P of eq. 1), batched projection, JSON in and out.

Conventions: OpenCV axes (x right, y down, z forward), metres, pixel centres at integer
coordinates. ``R, t`` map world to camera: ``X_c = R X_w + t``.

JSON (``SEQ/camera.json``)::

    {"K": [[fx, s, cx], [0, fy, cy], [0, 0, 1]], "R": 3x3, "t": [3], "width": W, "height": H, "fps": f}
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import torch

from .errors import InputError, read_json
from .versions import version


def in_rect(uv: torch.Tensor, width: float, height: float) -> torch.Tensor:
    """(..., 2) pixels → (...,) bool, inside a width × height image (pixel centres at integers)."""
    return (uv[..., 0] >= -0.5) & (uv[..., 0] <= width - 0.5) & (uv[..., 1] >= -0.5) & (uv[..., 1] <= height - 0.5)


class Camera:
    """Pinhole camera.

    Args:
        K: (3, 3) intrinsics. R: (3, 3) rotation world → camera. t: (3,) translation (m).
        width, height: image size (pixels). fps: frame rate of the sequence.

    Example:
        >>> cam = Camera.default(640, 480)
        >>> uv, z = cam.project(torch.tensor([[[0.0, 0.0, 4.0]]]))
        >>> uv.tolist(), z.tolist()
        ([[[319.5, 239.5]]], [[4.0]])
    """

    def __init__(self, K, R=None, t=None, width: int = 640, height: int = 480, fps: float = 30.0,
                 dtype=torch.float32, device="cpu"):
        kw = dict(dtype=dtype, device=device)
        self.K = torch.as_tensor(K, **kw).reshape(3, 3)
        self.R = torch.eye(3, **kw) if R is None else torch.as_tensor(R, **kw).reshape(3, 3)
        self.t = torch.zeros(3, **kw) if t is None else torch.as_tensor(t, **kw).reshape(3)
        self.width, self.height, self.fps = int(width), int(height), float(fps)

    # ------------------------------------------------------------------ builders
    @classmethod
    def default(cls, width=640, height=480, fov_deg: float = 50.0, **kw) -> "Camera":
        """Camera at the world origin looking along +z, horizontal field of view ``fov_deg``."""
        f = 0.5 * width / math.tan(math.radians(fov_deg) / 2)
        K = [[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]]
        return cls(K, None, None, width, height, **kw)

    @classmethod
    def look_at(cls, eye, target, width=640, height=480, fov_deg: float = 50.0, fps: float = 30.0,
                **kw) -> "Camera":
        """Camera at ``eye`` looking at ``target`` (world, y down), image rows along world +y."""
        eye, target = torch.as_tensor(eye, dtype=torch.float64), torch.as_tensor(target, dtype=torch.float64)
        z = target - eye
        z = z / z.norm()
        down = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
        x = torch.linalg.cross(down, z)
        if x.norm() < 1e-9:
            raise ValueError("look_at: viewing direction is vertical")
        x = x / x.norm()
        y = torch.linalg.cross(z, x)
        R = torch.stack([x, y, z])
        t = -R @ eye
        f = 0.5 * width / math.tan(math.radians(fov_deg) / 2)
        K = [[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]]
        return cls(K, R, t, width, height, fps, **kw)

    def to(self, dtype=None, device=None) -> "Camera":
        dtype = dtype or self.K.dtype
        device = device or self.K.device
        return Camera(self.K, self.R, self.t, self.width, self.height, self.fps, dtype=dtype, device=device)

    def resized(self, width: int, height: int) -> "Camera":
        """The same camera for the image resampled to width × height: K scaled per axis so that a
        point projects to ``s (u + ½) − ½`` (pixel centres at integers), s = new / old size."""
        sx, sy = width / self.width, height / self.height
        K = self.K.double().clone()
        K[0] = K[0] * sx
        K[1] = K[1] * sy
        K[0, 2] += 0.5 * sx - 0.5
        K[1, 2] += 0.5 * sy - 0.5
        return Camera(K, self.R, self.t, width, height, self.fps, dtype=self.K.dtype, device=self.K.device)

    def resample_pixels(self, uv, width: int, height: int):
        """Pixel coordinates (u, v) of this camera's image → those of the image resampled to width ×
        height (as ``resized``): ``s (u + ½) − ½`` per axis. uv: a pair or a (..., 2) tensor."""
        sx, sy = width / self.width, height / self.height
        if isinstance(uv, torch.Tensor):
            return (uv + 0.5) * uv.new_tensor([sx, sy]) - 0.5
        u, v = uv
        return [sx * (u + 0.5) - 0.5, sy * (v + 0.5) - 0.5]

    def gravity_aligned(self) -> tuple["Camera", torch.Tensor]:
        """The same camera in a world whose y axis points down (the body model's convention: at
        zero root pitch and roll it stands upright along world −y), and the rotation Q (3, 3)
        from the given world to that one (p' = Q p; R' = R Qᵀ).

        camera.json fixes no world convention (y down as here, y up, z up as in motion capture
        and many renderers). A world whose −y is within 60° of the image's up direction (−y of
        the camera, in world coordinates) is taken as y down (Q the identity: a camera looking
        down or up by up to 60° in torchtrack's own convention); otherwise the world axis nearest
        to the image's up is taken for up, so any axis-aligned world with a camera within 45°
        of level works. Q is a signed permutation of the axes. Images, projections and
        camera-frame coordinates do not change."""
        up = self.R.T.double() @ torch.tensor([0.0, -1.0, 0.0], dtype=torch.float64, device=self.R.device)
        if float(up[1]) < -0.5:                           # y down already
            k, s = 1, -1.0
        else:
            k = int(up.abs().argmax())
            s = 1.0 if float(up[k]) > 0 else -1.0
        e = torch.eye(3, dtype=torch.float64, device=self.R.device)
        ry = -s * e[k]                                    # internal y = −(the up axis)
        rx = e[0] if k != 0 else e[1]
        Q = torch.stack([rx, ry, torch.linalg.cross(rx, ry)])
        cam = Camera(self.K, self.R.double() @ Q.T, self.t, self.width, self.height, self.fps,
                     dtype=self.K.dtype, device=self.K.device)
        return cam, Q.to(self.K.dtype)

    # ---------------------------------------------------------------- geometry
    def _extrinsics(self, like: torch.Tensor) -> tuple:
        """Rᵀ, t and R in ``like``'s dtype and device, made once (and again only if R or t is
        replaced or changed in place, or asked for in another dtype or device): a conversion
        costs an operation even when there is nothing to convert."""
        if self.R.requires_grad or self.t.requires_grad:                 # derivatives through the pose: no cache
            R = self.R.to(like)
            return R.T, self.t.to(like), R
        c = self.__dict__.get("_xcache")
        key = (version(self.R), version(self.t), like.dtype, like.device)
        if c is None or c[0] is not self.R or c[1] is not self.t or c[2] != key:
            R = self.R.to(like)
            c = (self.R, self.t, key, (R.T, self.t.to(like), R))
            self.__dict__["_xcache"] = c
        return c[3]

    def to_camera(self, points: torch.Tensor) -> torch.Tensor:
        """World points (..., 3) → camera coordinates (..., 3)."""
        RT, t, _ = self._extrinsics(points)
        return points @ RT + t

    def unproject(self, uv: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """World points (..., 3) at camera depth ``depth`` (...) on the viewing rays of pixels uv (..., 2)."""
        ray = torch.linalg.solve(self.K.to(uv), torch.cat([uv, torch.ones_like(uv[..., :1])], -1).unsqueeze(-1))[..., 0]
        return (ray * depth.unsqueeze(-1) - self.t.to(uv)) @ self.R.to(uv)

    def project(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Project world points.

        Args:
            points: (..., 3) world points, e.g. nodes (B, N, 3).

        Returns:
            uv (..., 2) pixels and depth (..., ) = camera z. Points behind the camera still get
            finite coordinates (the depth is clamped to 1e-6 in the division); test ``depth > 0``.
        """
        pc = self.to_camera(points)
        return self.project_camera(pc), pc[..., 2]

    def _intrinsics(self) -> tuple[float, float, float, float, float]:
        """(f_x, skew, c_x, f_y, c_y) of K as Python numbers, read from K once (and again only if K
        is replaced or changed in place): scalar factors cost one operation each, K[i, j] three."""
        c = self.__dict__.get("_kcache")
        if c is None or c[0] is not self.K or c[1] != version(self.K):
            k = self.K.detach().double().cpu()
            c = (self.K, version(self.K), (float(k[0, 0]), float(k[0, 1]), float(k[0, 2]), float(k[1, 1]), float(k[1, 2])))
            self.__dict__["_kcache"] = c
        return c[2]

    def project_camera(self, pc: torch.Tensor) -> torch.Tensor:
        """Camera-frame points (..., 3) → pixels (..., 2)."""
        fx, sk, cx, fy, cy = self._intrinsics()
        z = pc[..., 2:3].clamp_min(1e-6)
        xy = pc[..., :2] / z
        x, y = xy.unbind(-1)
        u = fx * x + sk * y + cx
        v = fy * y + cy
        return torch.stack([u, v], dim=-1)

    def project_jacobian(self, points: torch.Tensor) -> torch.Tensor:
        """∂uv/∂(world point), (..., 2, 3), for points (..., 3)."""
        RT, t, R = self._extrinsics(points)
        pc = points @ RT + t
        fx, sk, _, fy, _ = self._intrinsics()
        X, Y, Z = pc.unbind(-1)
        iz = torch.reciprocal(Z.clamp_min(1e-6))
        zero = torch.zeros_like(X)
        J = torch.stack([fx * iz, sk * iz, -(fx * X + sk * Y) * iz * iz, zero, fy * iz, -fy * Y * iz * iz], dim=-1)
        return J.view(X.shape + (2, 3)) @ R

    def in_image(self, uv: torch.Tensor) -> torch.Tensor:
        """(..., 2) pixels → (...,) bool, inside the image rectangle."""
        return in_rect(uv, self.width, self.height)

    @property
    def center(self) -> torch.Tensor:
        """Camera centre in world coordinates, (3,)."""
        return -self.R.T @ self.t

    # -------------------------------------------------------------------- JSON
    def to_dict(self) -> dict:
        return {"K": self.K.tolist(), "R": self.R.tolist(), "t": self.t.tolist(),
                "width": self.width, "height": self.height, "fps": self.fps}

    def save(self, path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def from_dict(cls, d: dict, path=None, **kw) -> "Camera":
        if not isinstance(d, dict):
            raise InputError(f"expected a JSON object, got {type(d).__name__}", path)

        def matrix(key, shape):
            if key not in d:
                raise InputError("missing", path, key)
            try:
                m = torch.tensor(d[key], dtype=torch.float64)
            except (TypeError, ValueError):
                raise InputError(f"expected numbers of shape {shape}, got {d[key]!r}", path, key) from None
            if tuple(m.shape) != shape:
                raise InputError(f"expected shape {shape}, got {tuple(m.shape)}", path, key)
            if not torch.isfinite(m).all():
                raise InputError(f"non-finite value in {d[key]!r}", path, key)
            return m

        K = matrix("K", (3, 3))
        R = matrix("R", (3, 3)) if "R" in d else torch.eye(3, dtype=torch.float64)
        t = matrix("t", (3,)) if "t" in d else torch.zeros(3, dtype=torch.float64)
        if K[0, 0] <= 0 or K[1, 1] <= 0 or K[2].tolist() != [0, 0, 1] or K[1, 0] != 0:
            raise InputError(f"expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, got {d['K']!r}",
                             path, "K")
        if (R @ R.T - torch.eye(3, dtype=torch.float64)).abs().max() > 1e-4 or torch.det(R) < 0:
            raise InputError(f"not a rotation matrix (orthonormal, det +1): {d['R']!r}", path, "R")
        size = {}
        for key in ("width", "height"):
            v = d.get(key)
            if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
                raise InputError(f"expected a positive integer, got {v!r}", path, key)
            size[key] = v
        fps = d.get("fps", 30.0)
        if not isinstance(fps, (int, float)) or isinstance(fps, bool) or not math.isfinite(fps) or fps <= 0:
            raise InputError(f"expected a positive number, got {fps!r}", path, "fps")
        return cls(K, R, t, size["width"], size["height"], float(fps), **kw)

    @classmethod
    def load(cls, path, **kw) -> "Camera":
        """Read ``camera.json``; bad files raise ``InputError`` naming the file, field and value."""
        path = Path(path)
        return cls.from_dict(read_json(path, "camera"), path, **kw)

    def __repr__(self) -> str:
        return f"Camera({self.width}x{self.height}, f=({self.K[0, 0]:.1f}, {self.K[1, 1]:.1f}), fps={self.fps})"
