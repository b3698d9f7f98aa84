"""The sequence folder format, read and written exactly (outside tools use it)::

    SEQ/frames/000000.png ...          8-bit images (or SEQ/video.* : any format OpenCV reads)
    SEQ/camera.json   {"K": 3x3, "R": 3x3, "t": [3], "width": W, "height": H, "fps": f}
    SEQ/init.json     {"frame": 0, "joints2d": {"pelvis": [u, v], ...}}   2D clicks, any subset
    SEQ/gt.json       {"fps": f, "joints": [names], "joints3d": T x J x 3 (camera coords, m),
                       "joints2d": T x J x 2 (pixels)}                    optional ground truth

Every reader checks what it reads and raises ``torchtrack.InputError`` naming the file, the
field and the value. Writers write into a temporary sibling and rename, so a failure never
leaves a half-written sequence.
"""
from __future__ import annotations

import json
import math
import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, Sequence as Seq

import cv2
import numpy as np

from ..camera import Camera
from ..errors import InputError, read_json

IMAGE_EXT = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm")
VIDEO_EXT = (".avi", ".mp4", ".mov", ".mkv", ".webm", ".mpg", ".mpeg", ".m4v")


def _finite_pair(v, path, field) -> list[float]:
    ok = isinstance(v, (list, tuple)) and len(v) == 2 and all(
        isinstance(c, (int, float)) and not isinstance(c, bool) for c in v)
    if not ok or not all(math.isfinite(c) for c in v):
        raise InputError(f"expected [u, v] finite numbers, got {v!r}", path, field)
    return [float(v[0]), float(v[1])]


# --------------------------------------------------------------------------- init.json
@dataclass
class Init:
    """2D joint clicks on one frame: ``joints2d`` maps joint name → (u, v) pixels."""

    frame: int
    joints2d: dict[str, list[float]]

    def to_dict(self) -> dict:
        return {"frame": self.frame, "joints2d": self.joints2d}


def load_init(path, joint_names: Seq[str] | None = None, camera: Camera | None = None) -> Init:
    """Read ``init.json``.

    Args:
        path: the file.
        joint_names: allowed names (e.g. the 15 evaluation joints); others are an error.
        camera: if given, clicks outside its image are an error.
    """
    path = Path(path)
    d = read_json(path, "init")
    if not isinstance(d, dict):
        raise InputError(f"expected a JSON object, got {type(d).__name__}", path)
    frame = d.get("frame", 0)
    if not isinstance(frame, int) or isinstance(frame, bool) or frame < 0:
        raise InputError(f"expected a non-negative integer, got {frame!r}", path, "frame")
    j = d.get("joints2d")
    if not isinstance(j, dict) or not j:
        raise InputError(f"expected a non-empty object of joint name → [u, v], got {j!r}", path, "joints2d")
    out = {}
    for name, v in j.items():
        uv = _finite_pair(v, path, f"joints2d.{name}")
        if camera is not None and not (-0.5 <= uv[0] <= camera.width - 0.5 and -0.5 <= uv[1] <= camera.height - 0.5):
            raise InputError(f"click {v!r} lies outside the {camera.width}x{camera.height} image", path,
                             f"joints2d.{name}")
        out[name] = uv
    init = Init(frame, out)
    if joint_names is not None:
        check_joint_names(init, joint_names, path)
    return init


def check_joint_names(init: Init, joint_names: Seq[str], path=None) -> None:
    """Raise ``InputError`` for the first clicked name not in ``joint_names``."""
    for name in init.joints2d:
        if name not in joint_names:
            raise InputError(f"unknown joint name '{name}' (known: {', '.join(joint_names)})", path,
                             f"joints2d.{name}")


# ----------------------------------------------------------------------------- gt.json
@dataclass
class GroundTruth:
    """Ground-truth joints: joints3d (T, J, 3) camera coordinates (m), joints2d (T, J, 2) pixels."""

    fps: float
    joints: list[str]
    joints3d: np.ndarray
    joints2d: np.ndarray

    def to_dict(self) -> dict:
        return {"fps": self.fps, "joints": list(self.joints),
                "joints3d": np.round(self.joints3d, 6).tolist(), "joints2d": np.round(self.joints2d, 4).tolist()}


def load_gt(path) -> GroundTruth:
    path = Path(path)
    d = read_json(path, "ground-truth")
    if not isinstance(d, dict):
        raise InputError(f"expected a JSON object, got {type(d).__name__}", path)
    names = d.get("joints")
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise InputError(f"expected a list of joint names, got {names!r}", path, "joints")
    fps = d.get("fps", 30.0)
    if not isinstance(fps, (int, float)) or isinstance(fps, bool) or not math.isfinite(fps) or fps <= 0:
        raise InputError(f"expected a positive number, got {fps!r}", path, "fps")
    arrs = {}
    for key, k in (("joints3d", 3), ("joints2d", 2)):
        try:
            a = np.asarray(d.get(key), dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"expected T x {len(names)} x {k} numbers", path, key) from None
        if a.ndim != 3 or a.shape[1:] != (len(names), k):
            raise InputError(f"expected shape T x {len(names)} x {k}, got {a.shape}", path, key)
        if not np.isfinite(a).all():
            t, j, _ = np.argwhere(~np.isfinite(a))[0]
            raise InputError(f"non-finite value at frame {t}, joint '{names[j]}'", path, key)
        arrs[key] = a
    if len(arrs["joints3d"]) != len(arrs["joints2d"]):
        raise InputError(f"joints3d has {len(arrs['joints3d'])} frames but joints2d {len(arrs['joints2d'])}",
                         path, "joints2d")
    return GroundTruth(float(fps), names, arrs["joints3d"], arrs["joints2d"])


# ------------------------------------------------------------------------------ frames
def find_video(seq: Path) -> Path | None:
    vids = sorted(p for p in seq.glob("video.*") if p.suffix.lower() in VIDEO_EXT)
    return vids[0] if vids else None


def _natural_key(p: Path):
    """Sort key of a file name with its digit runs compared as numbers (frame_2 before frame_10)."""
    return [(0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", p.name) if t]


def frame_files(seq: Path) -> list[Path]:
    """SEQ/frames' images in frame order: names compared with their numbers as numbers, so that
    unpadded names (frame_2.png, frame_10.png) come in order as zero-padded ones do."""
    d = seq / "frames"
    return sorted((p for p in d.iterdir() if p.suffix.lower() in IMAGE_EXT), key=_natural_key) if d.is_dir() else []


class Sequence:
    """A sequence folder opened for reading.

    Args:
        path: the folder SEQ.
        video: a video file to use instead of SEQ/frames or SEQ/video.*.
        camera: a camera.json to use instead of SEQ/camera.json.

    Frames are read lazily as 8-bit BGR arrays (H, W, 3) and checked against the camera size.
    """

    def __init__(self, path, video=None, camera=None):
        self.path = Path(path)
        if video is None and not self.path.is_dir():
            raise InputError("sequence folder not found", self.path)
        self.camera = Camera.load(Path(camera) if camera else self.path / "camera.json")
        self._files: list[Path] = []
        self.video = Path(video) if video else None
        if self.video is None:
            self._files = frame_files(self.path)
            if not self._files:
                self.video = find_video(self.path)
            if not self._files and self.video is None:
                raise InputError("no frames: expected frames/000000.png ... or a video.* file", self.path)
        if self.video is not None:
            if not self.video.is_file():
                raise InputError("video file not found", self.video)
            cap = cv2.VideoCapture(str(self.video))
            ok, img = cap.read() if cap.isOpened() else (False, None)
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if ok else 0
            cap.release()
            if not ok:
                raise InputError("cannot read any frame (empty or unreadable video)", self.video)
            self._n = n
        else:
            self._n = len(self._files)

    def __len__(self) -> int:
        return self._n

    def _check(self, img, where, i) -> np.ndarray:
        if img is None:
            raise InputError(f"cannot read frame {i} as an image", where)
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        h, w = img.shape[:2]
        if (w, h) != (self.camera.width, self.camera.height):
            raise InputError(f"frame {i} is {w}x{h} but the camera says {self.camera.width}x{self.camera.height}",
                             where)
        return img

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[np.ndarray]:
        """Yield BGR uint8 frames start..stop−1."""
        stop = len(self) if stop is None else min(stop, len(self))
        if self.video is None:
            for i in range(start, stop):
                yield self._check(cv2.imread(str(self._files[i]), cv2.IMREAD_COLOR), self._files[i], i)
            return
        cap = cv2.VideoCapture(str(self.video))
        try:
            cap.set(cv2.CAP_PROP_POS_FRAMES, start)
            for i in range(start, stop):
                ok, img = cap.read()
                if not ok:
                    break
                yield self._check(img, self.video, i)
        finally:
            cap.release()

    def frame(self, i: int) -> np.ndarray:
        for img in self.frames(i, i + 1):
            return img
        raise InputError(f"frame {i} not found ({len(self)} frames)", self.path)

    def init(self, joint_names=None, path=None) -> Init:
        return load_init(Path(path) if path else self.path / "init.json", joint_names, self.camera)

    def gt(self) -> GroundTruth | None:
        p = self.path / "gt.json"
        return load_gt(p) if p.is_file() else None


# ------------------------------------------------------------------------------ writing
def write_sequence(out, frames: Iterable[np.ndarray], camera: Camera, gt: GroundTruth | None = None,
                   init: Init | None = None, extra: dict[str, dict] | None = None, progress=None) -> Path:
    """Write a sequence folder atomically (into a temporary sibling, then renamed over ``out``).

    Args:
        out: the folder SEQ (replaced if it exists).
        frames: BGR uint8 images (H, W, 3), written as frames/000000.png ...
        camera, gt, init: the JSON files. extra: more JSON files, name → object.
        progress: optional callable called once per frame written.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        (tmp / "frames").mkdir()
        for i, img in enumerate(frames):
            if not cv2.imwrite(str(tmp / "frames" / f"{i:06d}.png"), img):
                raise OSError(f"could not write frame {i}")
            if progress:
                progress()
        camera.save(tmp / "camera.json")
        if gt is not None:
            (tmp / "gt.json").write_text(json.dumps(gt.to_dict()) + "\n")
        if init is not None:
            (tmp / "init.json").write_text(json.dumps(init.to_dict(), indent=1) + "\n")
        for name, obj in (extra or {}).items():
            (tmp / name).write_text(json.dumps(obj, indent=1) + "\n")
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
