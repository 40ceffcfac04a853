"""Pose transforms and pose noise, as pure array functions over a batch of episodes.

The agent never sees scene coordinates: its pose reading is (x, y, sin, cos) of its pose
relative to the start pose, in the start pose's frame (x ahead of the start, y to its left).
Under :class:`~activerir.env.config.PoseNoise` the reading carries a random-walk error; the
increments of a whole episode are drawn at reset so that a step is array arithmetic.
"""

from __future__ import annotations

import numpy as np

from activerir.env.config import PoseNoise

#: heading index k -> unit step (dx, dy) on the graph: +x, +y, -x, -y
HEADING_STEPS = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], dtype=np.int64)


def heading_theta(k: np.ndarray | int) -> np.ndarray:
    """theta (rad) of heading indices: k * pi / 2."""
    return np.asarray(k, dtype=np.float64) * (np.pi / 2)


def relative_pose(xy: np.ndarray, theta: np.ndarray, xy0: np.ndarray,
                  theta0: np.ndarray) -> np.ndarray:
    """(B, 3) pose (dx, dy, dtheta) of poses (xy (B, 2), theta (B,)) in the frames of
    start poses (xy0 (B, 2), theta0 (B,)); dtheta wrapped to (-pi, pi]."""
    d = np.asarray(xy, np.float64) - np.asarray(xy0, np.float64)
    c, s = np.cos(theta0), np.sin(theta0)
    dx = c * d[:, 0] + s * d[:, 1]
    dy = -s * d[:, 0] + c * d[:, 1]
    dth = wrap_angle(np.asarray(theta, np.float64) - theta0)
    return np.stack([dx, dy, dth], axis=1)


def from_relative(rel: np.ndarray, xy0: np.ndarray, theta0: np.ndarray) -> np.ndarray:
    """Inverse of :func:`relative_pose`: (B, 3) scene poses (x, y, theta) of relative poses."""
    c, s = np.cos(theta0), np.sin(theta0)
    x = xy0[:, 0] + c * rel[:, 0] - s * rel[:, 1]
    y = xy0[:, 1] + s * rel[:, 0] + c * rel[:, 1]
    return np.stack([x, y, wrap_angle(rel[:, 2] + theta0)], axis=1)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, np.float64), 2 * np.pi)


def pose_observation(rel: np.ndarray) -> np.ndarray:
    """(B, 4) float32 (x, y, sin, cos) of relative poses (B, 3)."""
    return np.stack([rel[:, 0], rel[:, 1], np.sin(rel[:, 2]), np.cos(rel[:, 2])],
                    axis=1).astype(np.float32)


def draw_noise(rng: np.random.Generator, steps: int, noise: PoseNoise) -> np.ndarray:
    """(steps, 2, 3) Gaussian increments of one episode: [:, 0] the sensor's (every step),
    [:, 1] the actuation's (counted only on steps whose move or turn was executed).

    Draws nothing (and leaves ``rng`` untouched) when noise is off, so a noiseless episode's
    random stream does not depend on the noise code.
    """
    if not noise.enabled:
        return np.zeros((steps, 2, 3))
    std = np.array([[noise.sensor_xy, noise.sensor_xy, noise.sensor_theta],
                    [noise.actuation_xy, noise.actuation_xy, noise.actuation_theta]])
    return rng.standard_normal((steps, 2, 3)) * std


def snap_increment(delta: np.ndarray) -> np.ndarray:
    """(B, 3) changes of pose reading (dx, dy in the start frame, dtheta) snapped to the
    action lattice: x and y to whole metres, theta to a multiple of 90 degrees. The agent moves
    by whole lattice steps (1 m along a start-frame axis, or a 90-degree turn, or not at all),
    so where a step's reading error is under half a step the snapped change is the true one
    and dead reckoning on it carries no drift."""
    d = np.asarray(delta, np.float64)
    out = np.round(d)
    out[:, 2] = np.round(wrap_angle(d[:, 2]) / (np.pi / 2)) * (np.pi / 2)
    return out


def step_noise(err: np.ndarray, incr: np.ndarray, executed: np.ndarray,
               forward: np.ndarray) -> np.ndarray:
    """The next pose-reading errors (B, 3) from errors (B, 3) and this step's increments
    (B, 2, 3): sensor drift always; actuation error in x, y only on an executed forward move
    and in theta on any executed move or turn."""
    act = incr[:, 1] * np.stack([forward & executed, forward & executed, executed],
                                axis=1).astype(np.float64)
    return err + incr[:, 0] + act
