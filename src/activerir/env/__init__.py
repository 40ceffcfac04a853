"""The active acoustic sampling task (ActiveRIR, Sec. III): ``activerir/ActiveAcousticSampling-v0``
(registered in :mod:`activerir`), its batched ``VectorEnv``, configs and acoustic models."""

from activerir.data.acoustic_model import AcousticModel, Context, Queries
from activerir.env.config import EnvConfig, PoseNoise, RewardConfig, action_name, encode_action
from activerir.env.environment import ENV_ID, ActiveAcousticSamplingEnv
from activerir.env.models import NearestEchoModel
from activerir.env.vector import ActiveAcousticSamplingVectorEnv

__all__ = ["ENV_ID", "AcousticModel", "ActiveAcousticSamplingEnv",
           "ActiveAcousticSamplingVectorEnv", "Context", "EnvConfig", "NearestEchoModel",
           "PoseNoise", "Queries", "RewardConfig", "action_name", "encode_action"]
