"""PyTorch networks of p3: the ResNet43-8s backbone, the attention (pick) module with its rotation
estimator and the transport (place) module, all on batched (B, C, H, W) tensors."""

from .attention import Attention
from .backbone import InputNorm, ResNet43
from .geometry import pixels_of, rotate_maps, rotated_crops, world_of
from .transport import Transport

__all__ = ["Attention", "InputNorm", "ResNet43", "Transport", "pixels_of", "rotate_maps", "rotated_crops", "world_of"]
