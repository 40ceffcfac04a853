"""Typed configuration of the active acoustic sampling task, and its action encoding.

One frozen dataclass per concern: :class:`RewardConfig` (the paper's audio-visual reward, every
ablation of its Table II being a setting of it), :class:`PoseNoise` (the robustness experiment)
and :class:`EnvConfig` (budgets, image and map geometry), which holds the other two.

Actions are ``Discrete(6)``: ``action = 2 * motion + sample`` with motion 0 = MoveForward,
1 = TurnLeft (counter-clockwise), 2 = TurnRight, and sample 1 = Sample, 0 = Skip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

#: The STFT L1 error scale of the paper's renderer (FS-RIR on MP3D, about 8e-3), the scale its
#: reward weights were tuned for.
PAPER_ERROR = 8e-3

MOVE_FORWARD, TURN_LEFT, TURN_RIGHT = 0, 1, 2
MOTIONS = ("MoveForward", "TurnLeft", "TurnRight")
NUM_ACTIONS = 6


def encode_action(motion: int, sample: bool) -> int:
    """The action index of (motion, sample): ``2 * motion + sample``."""
    if motion not in (MOVE_FORWARD, TURN_LEFT, TURN_RIGHT):
        raise ValueError(f"motion {motion!r} is not one of 0 (forward), 1 (left), 2 (right)")
    return 2 * motion + int(bool(sample))


def action_name(action: int) -> str:
    """E.g. ``MoveForward+Sample`` for 1."""
    return f"{MOTIONS[action // 2]}+{'Sample' if action % 2 else 'Skip'}"


@dataclass(frozen=True)
class RewardConfig:
    """r = lA * rA + lV * rV + lN * rN (+ lF * rF at the episode's last step).

    The components are reported unweighted in ``info["reward_components"]``:

    - ``acoustic`` rA = (L_{t-1} - L_t) * PAPER_ERROR / reference_error on a step that takes a
      sample, else 0 (also once the budget is spent, when Sample acts as Skip). L is the
      acoustic model's STFT L1 on ``num_queries`` fixed queries of the scene (its evaluation
      queries, against their low-noise ground truth; ``scope="global"``: their mean) or on the
      fixed query nearest to the agent (``scope="local"``). The first sample earns rA = 0: an
      empty context predicts nothing, so L is defined from the first sample on
      (``info["acoustic_error"]`` is None before).
    - ``coverage`` rV = (V_t - V_{t-1}) / V_{t-1}, V the explored map area (m^2).
    - ``novelty`` rN = 1 / sqrt(n), n the visit count of the agent's 1 m cell after the move.
    - ``final`` rF = -L_T * PAPER_ERROR / reference_error on the last step, else 0 (with no
      sample taken, L_T is the error of predicting silence, the mean target magnitude).

    Scale: the paper's weights (lA = 2e5, lV = 2e2, lN = 10) were set for errors around 8e-3.
    ``reference_error`` states the typical error of the acoustic model on our data; errors are
    multiplied by ``PAPER_ERROR / reference_error`` before weighting, so with the paper's
    weights an acoustic improvement of x percent of the typical error earns what it earned in
    the paper. Set it to the measured mean error of the chosen model (default: no rescaling).

    Ablations (paper Table II): V is ``acoustic=0, novelty=0``; N is ``acoustic=0,
    coverage=0``; V+N is ``acoustic=0``; V+A is ``novelty=0``; N+A is ``coverage=0``; local
    acoustic is ``scope="local"``.
    """

    acoustic: float = 2e5
    """lA, weight of the acoustic prediction reward."""
    coverage: float = 2e2
    """lV, weight of the relative area-coverage reward."""
    novelty: float = 10.0
    """lN, weight of the 1 / sqrt(visits) novelty reward."""
    final: float = 0.0
    """lF, weight of -final error at the last step (the public ActiveRIR code's sparse term)."""
    scope: Literal["global", "local"] = "global"
    """Acoustic error over all fixed queries (global) or on the one nearest the agent (local)."""
    reference_error: float = PAPER_ERROR
    """Typical STFT L1 of the acoustic model on this data; errors scale by 8e-3 / this."""
    num_queries: int = 60
    """K, fixed training-pool queries per scene for the acoustic reward (paper: 60)."""

    def __post_init__(self) -> None:
        for name in ("acoustic", "coverage", "novelty", "final"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"reward weight {name}={getattr(self, name)} is not finite")
        if self.scope not in ("global", "local"):
            raise ValueError(f"reward scope {self.scope!r}: expected 'global' or 'local'")
        if not (self.reference_error > 0 and math.isfinite(self.reference_error)):
            raise ValueError(f"reference_error={self.reference_error}: expected a positive "
                             "error scale (e.g. the model's measured mean STFT L1)")
        if self.num_queries < 1:
            raise ValueError(f"num_queries={self.num_queries}: expected at least 1")

    @property
    def error_gain(self) -> float:
        """Factor applied to STFT L1 errors before the weights: PAPER_ERROR / reference_error."""
        return PAPER_ERROR / self.reference_error

    @property
    def needs_model(self) -> bool:
        """True if some reward term calls the acoustic model."""
        return self.acoustic != 0.0 or self.final != 0.0


@dataclass(frozen=True)
class PoseNoise:
    """Pose-sensor and actuation noise (the paper's robustness experiment); zero is off.

    The agent moves exactly along the navigation graph (the simulator's ground truth, which the
    echoes, views and the built map follow); what is noisy is its *pose reading*. The reading is
    the true pose relative to the start plus an error e_t that is a random walk:
    e_t = e_{t-1} + sensor noise (every step) + actuation noise (only on a step whose move or
    turn was executed, i.e. dead-reckoning drift). Noise is Gaussian, drawn at reset from the
    episode's generator, so a seeded episode is reproducible.
    """

    sensor_xy: float = 0.0
    """Std of the per-step random-walk increment of the position reading (m)."""
    sensor_theta: float = 0.0
    """Std of the per-step random-walk increment of the heading reading (rad)."""
    actuation_xy: float = 0.0
    """Std of the position error added per executed MoveForward, per axis (m)."""
    actuation_theta: float = 0.0
    """Std of the heading error added per executed move or turn (rad)."""

    def __post_init__(self) -> None:
        for name in ("sensor_xy", "sensor_theta", "actuation_xy", "actuation_theta"):
            v = getattr(self, name)
            if not (v >= 0 and math.isfinite(v)):
                raise ValueError(f"PoseNoise.{name}={v}: expected a finite std >= 0")

    @property
    def enabled(self) -> bool:
        return any((self.sensor_xy, self.sensor_theta, self.actuation_xy, self.actuation_theta))

    @classmethod
    def default_noisy(cls, parts: str = "both") -> PoseNoise:
        """Our setting for the robustness experiment (the paper gives no values): 1 cm and
        0.5 degree of sensor drift per step, 5 cm and 2 degrees of error per executed action;
        ``parts`` ``sensor`` or ``actuation`` keeps only that half (to split its cost)."""
        if parts not in NOISE_PARTS:
            raise ValueError(f"noise parts {parts!r}: expected one of {', '.join(NOISE_PARTS)}")
        sensor = parts in ("both", "sensor")
        act = parts in ("both", "actuation")
        return cls(sensor_xy=0.01 * sensor, sensor_theta=math.radians(0.5) * sensor,
                   actuation_xy=0.05 * act, actuation_theta=math.radians(2.0) * act)


#: which half of the pose noise is on (PoseNoise.default_noisy)
NOISE_PARTS = ("both", "sensor", "actuation")
#: the agent's pose estimate: its raw noisy reading, or dead reckoning on the action lattice
#: (each step's change of reading snapped to a whole move: 0 or 1 m, 0 or 90 degrees)
POSE_ESTIMATES = ("reading", "lattice")


@dataclass(frozen=True)
class EnvConfig:
    """Everything that decides the task's dynamics and observations (not the data)."""

    time_budget: int = 200
    """T, steps per episode; the episode is truncated after T steps."""
    sample_budget: int = 20
    """N, audio samples per episode; later Sample actions act as Skip."""
    image_size: int | None = None
    """RGB-D observation size (pixels); None keeps the dataset's."""
    map_size: int = 64
    """Side of the egocentric map crop (cells)."""
    map_cell: float = 0.1
    """Map cell side (m); coverage is counted on this grid."""
    max_depth: float = 3.0
    """Depth beyond this (m) does not mark map cells (a depth sensor's reliable range)."""
    obstacle_heights: tuple[float, float] = (0.2, 1.5)
    """Points between these heights above the floor (m) mark occupied cells."""
    novelty_cell: float = 1.0
    """Side of the visit-count cells of the novelty reward (m)."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    pose_noise: PoseNoise = field(default_factory=PoseNoise)
    pose_estimate: str = "lattice"
    """What the agent observes as its pose (and reports for its samples) under pose noise:
    ``lattice`` (the default), each step's change of reading snapped to the action lattice
    (a move is 1 m along a start-frame axis or nothing, a turn 90 degrees), which recovers the
    true pose while a step's error stays under half a lattice step (see ``env.pose``);
    ``reading``, the raw noisy reading. Without noise the two are the reading."""

    def __post_init__(self) -> None:
        if self.pose_estimate not in POSE_ESTIMATES:
            raise ValueError(f"pose_estimate={self.pose_estimate!r}: expected one of "
                             f"{', '.join(POSE_ESTIMATES)}")
        if self.time_budget < 1:
            raise ValueError(f"time_budget T={self.time_budget}: expected >= 1 step")
        if self.sample_budget < 1:
            raise ValueError(f"sample_budget N={self.sample_budget}: expected >= 1 sample")
        if self.image_size is not None and self.image_size < 8:
            raise ValueError(f"image_size={self.image_size}: expected >= 8 pixels or None")
        if self.map_size < 8 or self.map_size % 2:
            raise ValueError(f"map_size={self.map_size}: expected an even number >= 8 of cells")
        if not (0.01 <= self.map_cell <= 1.0):
            raise ValueError(f"map_cell={self.map_cell} m: expected 0.01 .. 1 m")
        if not self.max_depth > 0:
            raise ValueError(f"max_depth={self.max_depth}: expected > 0 m")
        if not self.novelty_cell > 0:
            raise ValueError(f"novelty_cell={self.novelty_cell}: expected > 0 m")
