"""Acoustic renderers: FS-RIR (the few-shot transformer ActiveRIR uses), NAF (a per-scene
neural acoustic field), their losses, baselines and checkpoints.

Every renderer implements :class:`activerir.data.acoustic_model.AcousticModel`:
``predict(context, queries) -> (K, 2, F, T)`` linear magnitudes.
"""

from activerir.models.acoustic import FSRIRModel, NAFContextModel, scene_bounds
from activerir.models.baselines import MeanEchoModel
from activerir.models.checkpoint import (
    Checkpoint,
    check_compatible,
    load_checkpoint,
    resume,
    save_checkpoint,
)
from activerir.models.fsrir import FSRIR, FSRIRConfig, prepare_images
from activerir.models.losses import LossTerms, energy_decay_loss, renderer_loss
from activerir.models.naf import NAFConfig, NAFModel, fit_naf

__all__ = [
    "FSRIR", "FSRIRConfig", "prepare_images", "LossTerms", "renderer_loss", "energy_decay_loss",
    "NAFConfig", "NAFModel", "fit_naf", "MeanEchoModel", "Checkpoint", "save_checkpoint",
    "load_checkpoint", "resume", "check_compatible", "FSRIRModel", "NAFContextModel",
    "scene_bounds",
]
