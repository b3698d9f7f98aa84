"""A sequence of ``track_set.py --keep`` with its tracked result (for the scripts that look into a
run: ``truth_vs_tracked.py``, ``scores_in_2d.py``): one loader."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path


@dataclass
class KeptRun:
    """res: DIR/result/NAME.json; seq: the Sequence; gt: its gt.json; model, layout; kind (``arm``
    or ``human``); X: (T, D) the tracked poses; cam: the tracking camera (``gravity_aligned``)."""

    res: dict
    seq: object
    gt: dict
    model: object
    layout: object
    kind: str
    X: object
    cam: object


def load_kept(d, name: str) -> KeptRun:
    """The run NAME of ``track_set.py --out d --keep``."""
    import torch

    from torchtrack import BodyModel
    from torchtrack.data.sequence import Sequence
    d = Path(d)
    res = json.loads((d / "result" / f"{name}.json").read_text())
    seq = Sequence(d / "seq" / name)
    gt = json.loads((d / "seq" / name / "gt.json").read_text())
    m = BodyModel(res["model"])
    kind = "arm" if m.name.startswith("arm") else "human"
    X = torch.tensor(res["parameters"]["values"], dtype=m.dtype)
    cam, _ = seq.camera.gravity_aligned()
    return KeptRun(res, seq, gt, m, m.layout, kind, X, cam)
