"""Tracking: the multiple-hypothesis algorithm (Fig. 4), initialisation (§5), sequence runs."""
from .hypotheses import FrameResult, MHTConfig, MultipleHypothesisTracker, prune, uncertain_directions
from .initialize import InitConfig, depth_flips, initialize

__all__ = ["FrameResult", "InitConfig", "MHTConfig", "MultipleHypothesisTracker", "depth_flips", "initialize",
           "prune", "uncertain_directions"]
