"""Training sub-commands."""

from activerir.training.policy import TrainPolicyArgs, cmd_train_policy
from activerir.training.renderer import TrainRendererArgs, cmd_train_renderer

COMMANDS = {
    "train-renderer": (TrainRendererArgs, cmd_train_renderer,
                       "pre-train the FS-RIR renderer (torchrun for several processes)", ()),
    "train-policy": (TrainPolicyArgs, cmd_train_policy,
                     "train the ActiveRIR sampling policy with (DD-)PPO", ()),
}
