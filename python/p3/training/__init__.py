"""Training of the attention and transport modules, independently, with the discrete method (rotation
bins, cross-entropy) or the exact method (the crop rotated exactly to the label as the positive, random
rotations as negatives), SE(2) data augmentation, Adam, batches larger than 1, bf16 autocast where the
processor supports it, snapshots and resuming.

- `labels`: `LabelledSteps` and its `Batch`es, position labels, the crop anchor's label;
- `augmentation`: rigid motions of the scene, objects turned in place;
- `losses`: the attention's and the transport's cross-entropies;
- `precision`: bf16 autocast where native, and when weights and inputs are NHWC;
- `state`: the training state and its checkpoints;
- `average`: the check of the weights' moving average;
- `loop`: `train_step` and `train`.
"""

from .augmentation import augment, turn_objects
from .average import AVERAGE_TOLERANCE_DEG, AVERAGE_TOLERANCE_MM, average_broken, average_errors, check_average
from .labels import Batch, LabelledSteps, crop_centre_offset, equivalent_places, position_targets
from .losses import attention_loss, transport_loss
from .loop import train, train_step
from .precision import PRECISIONS, autocast, bf16_supported, resolve_precision
from .state import RESUME_FILE, TrainingState, data_fingerprint, latest_checkpoint

__all__ = [
    "AVERAGE_TOLERANCE_DEG",
    "AVERAGE_TOLERANCE_MM",
    "PRECISIONS",
    "RESUME_FILE",
    "Batch",
    "LabelledSteps",
    "TrainingState",
    "attention_loss",
    "augment",
    "autocast",
    "average_broken",
    "average_errors",
    "bf16_supported",
    "check_average",
    "crop_centre_offset",
    "data_fingerprint",
    "equivalent_places",
    "latest_checkpoint",
    "position_targets",
    "resolve_precision",
    "train",
    "train_step",
    "transport_loss",
    "turn_objects",
]
