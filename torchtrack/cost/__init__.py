"""The robust cost (§3): error distributions, visibility, data association, the objective."""
from .association import EdgeAssociation, associate_edges
from .objective import CostConfig, CostResult, Objective
from .robust import gaussian, leclerc, lorentzian, robust
from .visibility import Visibility, back_facing, occluding_contour, occlusion, visibility

__all__ = ["CostConfig", "CostResult", "EdgeAssociation", "Objective", "Visibility", "associate_edges",
           "back_facing", "gaussian", "leclerc", "lorentzian", "occluding_contour", "occlusion", "robust",
           "visibility"]
