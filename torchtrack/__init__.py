"""torchtrack: robust multiple-hypothesis 3D human motion tracking in monocular video.

A re-implementation of Sminchisescu & Triggs, *A Robust Multiple Hypothesis Approach to
Monocular Human Motion Tracking* (INRIA RR-4208, 2001), in batched PyTorch.
"""
from .camera import Camera
from .errors import InputError
from .model import JOINTS15, BodyModel, BodyState, ParameterLayout

__version__ = "0.1.0"
__all__ = ["BodyModel", "BodyState", "Camera", "InputError", "JOINTS15", "ParameterLayout"]
