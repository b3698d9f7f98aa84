"""The robust cost (§3): error distributions, visibility, data association, the objective."""
from .association import EdgeAssociation, associate_edges
from .objective import CostConfig, CostResult, Objective
from .robust import gaussian, leclerc, lorentzian, robust
from .visibility import RimPoints, Visibility, back_facing, node_visibility, occluding_contour, occlusion, rim_points

__all__ = ["CostConfig", "CostResult", "EdgeAssociation", "Objective", "Visibility", "associate_edges",
           "back_facing", "gaussian", "leclerc", "lorentzian", "node_visibility", "occluding_contour", "occlusion",
           "rim_points", "robust", "RimPoints"]
