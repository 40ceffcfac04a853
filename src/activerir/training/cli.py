"""Training sub-commands."""

from activerir.training.renderer import TrainRendererArgs, cmd_train_renderer

COMMANDS = {
    "train-renderer": (TrainRendererArgs, cmd_train_renderer,
                       "pre-train the FS-RIR renderer (torchrun for several processes)", ()),
}
