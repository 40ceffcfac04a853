"""activerir: active acoustic sampling (ActiveRIR) on procedural and imported indoor scenes.

Pipeline, one sub-package per stage: scenes -> acoustics / vision -> data -> env -> models
-> agents -> training -> evaluation -> product (an explored room as a file a user can query
and listen to). Lower stages never import higher ones.
"""

from gymnasium.envs.registration import register as _register

__version__ = "0.1.0"

_register(
    id="activerir/ActiveAcousticSampling-v0",
    entry_point="activerir.env.environment:ActiveAcousticSamplingEnv",
)


def __getattr__(name: str):
    """``activerir.load_context`` without importing torch and the renderers at package import."""
    if name == "load_context":
        from activerir.product.room import load_context

        return load_context
    raise AttributeError(f"module 'activerir' has no attribute {name!r}")
