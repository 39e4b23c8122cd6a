"""Camera trajectories of the synthetic generator: a home robot in a room, a car along a road.

Each function returns every camera pose of a sequence, ``(N, 4, 4)`` float64 ``T_w_c`` in the scene's
world frame (y down, ground at ``y = 0``), computed once per sequence from a random generator. The camera
orientation is ``R_w_c = Ry(yaw) @ Rx(pitch) @ Rz(roll)``: yaw turns about the vertical, pitch and roll are
small jitter. The motions respect the scene layout of :mod:`movo.data.synthetic.scene` (the robot stays in
``Scene.free_area``; the car keeps its lane along ``Scene.centerline``).
"""

from __future__ import annotations

import numpy as np

from movo.data.synthetic.scene import Centerline

__all__ = ["camera_pose", "indoor_trajectory", "outdoor_trajectory"]


def camera_pose(position: np.ndarray, yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """``T_w_c`` from positions ``(N, 3)`` and angles ``(N,)``: ``R = Ry(yaw) Rx(pitch) Rz(roll)``.

    Example:
        >>> T = camera_pose(np.zeros((1, 3)), np.array([np.pi / 2]), np.zeros(1), np.zeros(1))
        >>> np.round(T[0, :3, 2], 6)  # the optical axis after a quarter turn points along world +x
        array([1., 0., 0.])
    """
    n = len(yaw)
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    zero, one = np.zeros(n), np.ones(n)
    Ry = np.stack([cy, zero, sy, zero, one, zero, -sy, zero, cy], -1).reshape(n, 3, 3)
    Rx = np.stack([one, zero, zero, zero, cp, -sp, zero, sp, cp], -1).reshape(n, 3, 3)
    Rz = np.stack([cr, -sr, zero, sr, cr, zero, zero, zero, one], -1).reshape(n, 3, 3)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Ry @ Rx @ Rz
    T[:, :3, 3] = position
    return T


def _jitter(
    rng: np.random.Generator, times: np.ndarray, amplitude: float, frequencies=(0.3, 3.0)
) -> np.ndarray:
    """A smooth random signal: three sinusoids of random frequency and phase, peak about ``amplitude``."""
    signal = np.zeros_like(times)
    for _ in range(3):
        f = rng.uniform(*frequencies)
        signal += rng.uniform(0.3, 1.0) * np.sin(2 * np.pi * f * times + rng.uniform(0, 2 * np.pi))
    return signal * (amplitude / 2.3)


def indoor_trajectory(
    rng: np.random.Generator,
    free_area: tuple[float, float, float, float],
    num_frames: int,
    fps: float = 30.0,
    height: float = 0.8,
    max_speed: float = 1.0,
    max_yaw_rate: float = 1.2,
) -> np.ndarray:
    """A home robot visiting random waypoints in ``free_area`` (x0, x1, z0, z1).

    Pure-pursuit driving: the yaw rate follows the heading error (turning in place when the error is
    large), the speed follows ``cos`` of the error; both are rate-limited, so the motion is smooth. The
    camera sits ``height`` metres above the floor with pitch/roll jitter of about 1 degree and a few
    millimetres of vertical bobbing. Speeds stay below ``max_speed`` m/s.
    """
    x0, x1, z0, z1 = free_area
    dt = 1.0 / fps
    position = np.array([rng.uniform(x0, x1), rng.uniform(z0, z1)])
    heading = rng.uniform(-np.pi, np.pi)
    cruise = rng.uniform(0.35, 1.0) * max_speed
    speed = yaw_rate = 0.0
    target = np.array([rng.uniform(x0, x1), rng.uniform(z0, z1)])
    xs, zs, yaws = np.empty(num_frames), np.empty(num_frames), np.empty(num_frames)
    for i in range(num_frames):
        xs[i], zs[i], yaws[i] = position[0], position[1], heading
        offset = target - position
        if np.hypot(*offset) < 0.3:
            target = np.array([rng.uniform(x0, x1), rng.uniform(z0, z1)])
            cruise = rng.uniform(0.35, 1.0) * max_speed
            offset = target - position
        error = np.angle(np.exp(1j * (np.arctan2(offset[0], offset[1]) - heading)))
        wanted_rate = np.clip(2.0 * error, -max_yaw_rate, max_yaw_rate)
        wanted_speed = cruise * max(0.0, np.cos(error)) ** 4 * min(1.0, np.hypot(*offset) / 0.5 + 0.2)
        yaw_rate += np.clip(wanted_rate - yaw_rate, -3.0 * dt, 3.0 * dt)  # 3 rad/s^2
        speed += np.clip(wanted_speed - speed, -1.0 * dt, 1.0 * dt)  # 1 m/s^2
        heading += yaw_rate * dt
        position = position + speed * dt * np.array([np.sin(heading), np.cos(heading)])
        position = np.clip(position, [x0, z0], [x1, z1])
    times = np.arange(num_frames) * dt
    y = -height + _jitter(rng, times, 0.004, (0.5, 2.0))
    pitch = _jitter(rng, times, np.deg2rad(1.0))
    roll = _jitter(rng, times, np.deg2rad(1.0))
    return camera_pose(np.stack([xs, y, zs], -1), yaws, pitch, roll)


def outdoor_trajectory(
    rng: np.random.Generator,
    centerline: Centerline,
    num_frames: int,
    fps: float = 10.0,
    height: float = 1.65,
    max_speed: float = 15.0,
    lateral: float = 1.8,
) -> np.ndarray:
    """A car following ``centerline`` in the right lane, ``lateral`` metres right of the centre.

    The speed varies smoothly between about 30 % of ``max_speed`` and ``max_speed``; the heading is the
    road's tangent plus a small lane-keeping wobble; pitch and roll jitter of about 0.5 degree; the camera
    is ``height`` metres above the road (KITTI's 1.65 m).
    """
    dt = 1.0 / fps
    times = np.arange(num_frames) * dt
    base = rng.uniform(0.45, 0.8) * max_speed
    speed = np.clip(base + _jitter(rng, times, 0.35 * max_speed, (0.02, 0.1)), 0.3 * max_speed, max_speed)
    s = 5.0 + np.concatenate([[0.0], np.cumsum((speed[1:] + speed[:-1]) * 0.5 * dt)])
    wobble = _jitter(rng, times, 0.15, (0.05, 0.2))
    xz, heading = centerline.frame(s, lateral + wobble)
    yaw = heading + _jitter(rng, times, np.deg2rad(0.3), (0.1, 1.0))
    y = -height + _jitter(rng, times, 0.01, (0.5, 2.0))
    pitch = _jitter(rng, times, np.deg2rad(0.5), (0.3, 2.0))
    roll = _jitter(rng, times, np.deg2rad(0.5), (0.3, 2.0))
    return camera_pose(np.stack([xz[:, 0], y, xz[:, 1]], -1), yaw, pitch, roll)


def outdoor_path_length(num_frames: int, fps: float = 10.0, max_speed: float = 15.0) -> float:
    """An upper bound of the arc length an outdoor trajectory of ``num_frames`` frames covers."""
    return 5.0 + max_speed * max(num_frames - 1, 0) / fps
