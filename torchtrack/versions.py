"""In-place version counters for the caches keyed on a tensor (a camera's K, R and t, a column mask)."""
from __future__ import annotations

import torch


def version(t: torch.Tensor):
    """t's in-place version counter, or None for an inference tensor, which keeps none (one made
    under ``torch.inference_mode``): such a tensor is then cached by its identity alone, so an
    in-place change to it inside inference mode goes unseen; replace it instead."""
    return None if t.is_inference() else t._version
