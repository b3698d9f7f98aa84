"""Tracking: the multiple-hypothesis algorithm (Fig. 4), initialisation (§5), sequence runs."""
from .hypotheses import FrameResult, MHTConfig, MultipleHypothesisTracker, prune, uncertain_directions
from .initialize import InitConfig, depth_flips, initialize_from_clicks

__all__ = ["FrameResult", "InitConfig", "MHTConfig", "MultipleHypothesisTracker", "depth_flips", "initialize_from_clicks",
           "prune", "uncertain_directions"]
