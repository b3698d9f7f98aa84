"""Evaluation against ground truth."""
from .metrics import evaluate, procrustes_align

__all__ = ["evaluate", "procrustes_align"]
