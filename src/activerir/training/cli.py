"""Training sub-commands."""

from activerir.training.distill import DistillRendererArgs, cmd_distill_renderer
from activerir.training.level import FitLevelArgs, cmd_fit_level
from activerir.training.policy import TrainPolicyArgs, cmd_train_policy
from activerir.training.renderer import TrainRendererArgs, cmd_train_renderer

COMMANDS = {
    "train-renderer": (TrainRendererArgs, cmd_train_renderer,
                       "pre-train the FS-RIR renderer (torchrun for several processes)", ()),
    "distill-renderer": (DistillRendererArgs, cmd_distill_renderer,
                         "a cheaper FS-RIR (preset cpu-lite) imitating a trained one", ()),
    "fit-level": (FitLevelArgs, cmd_fit_level,
                  "fit the level corrector (per-query gains) over a renderer", ()),
    "train-policy": (TrainPolicyArgs, cmd_train_policy,
                     "train the ActiveRIR sampling policy with (DD-)PPO", ()),
}
