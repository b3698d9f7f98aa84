"""Generative body model (§2): kinematics, superquadric parts, parameter layout."""
from .body import JOINTS15, BodyModel, BodyState
from .kinematics import BUILTIN_MODELS, ParameterLayout, resolve_model

__all__ = ["BodyModel", "BodyState", "JOINTS15", "ParameterLayout", "BUILTIN_MODELS", "resolve_model"]
