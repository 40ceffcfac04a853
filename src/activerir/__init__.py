"""activerir: active acoustic sampling (ActiveRIR) on procedural and imported indoor scenes.

Pipeline, one sub-package per stage: scenes -> acoustics / vision -> data -> env -> models
-> agents -> training -> evaluation. Lower stages never import higher ones.
"""

from gymnasium.envs.registration import register as _register

__version__ = "0.1.0"

_register(
    id="activerir/ActiveAcousticSampling-v0",
    entry_point="activerir.env.environment:ActiveAcousticSamplingEnv",
)
