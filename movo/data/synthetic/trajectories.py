"""Camera trajectories of the synthetic generator: a home robot in a room, a hand-held camera in a room,
a car along a road.

Each function returns every camera pose of a sequence, ``(N, 4, 4)`` float64 ``T_w_c`` in the scene's
world frame (y down, ground at ``y = 0``), computed once per sequence from a random generator. The camera
orientation is ``R_w_c = Ry(yaw) @ Rx(pitch) @ Rz(roll)``: yaw turns about the vertical, pitch and roll are
small jitter. The motions respect the scene layout of :mod:`movo.data.synthetic.scene` (the robot stays in
``Scene.free_area``; the car keeps its lane along ``Scene.centerline``).
"""

from __future__ import annotations

import numpy as np

from movo.data.synthetic.scene import Centerline

__all__ = ["camera_pose", "handheld_trajectory", "indoor_trajectory", "outdoor_trajectory"]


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


def _damped_walk(
    rng: np.random.Generator,
    num_frames: int,
    dt: float,
    sigma: float,
    period: float,
    spring: bool = True,
) -> np.ndarray:
    """A smooth random walk: a critically damped second-order system (natural period ``period`` s) driven
    by white noise, scaled so that its velocity has standard deviation about ``sigma`` (units/s). With
    ``spring`` the value returns towards 0 (a stationary process of standard deviation ``sigma * period /
    2 pi``); without, only the velocity is damped and the value wanders freely."""
    omega = 2 * np.pi / period
    velocity_damping = 2 * omega if spring else omega
    # the stationary velocity variance of dv = -c v dt + q dW is q^2 / (2 c): q sets it to sigma^2
    q = sigma * np.sqrt(2 * velocity_damping)
    value = np.empty(num_frames)
    x = rng.normal(0.0, sigma / omega) if spring else 0.0
    v = rng.normal(0.0, sigma)
    substeps = 4
    h = dt / substeps
    for i in range(num_frames):
        value[i] = x
        for _ in range(substeps):
            a = -velocity_damping * v - (omega**2 * x if spring else 0.0)
            v += a * h + q * np.sqrt(h) * rng.normal()
            x += v * h
    return value


def handheld_trajectory(
    rng: np.random.Generator,
    free_area: tuple[float, float, float, float],
    num_frames: int,
    fps: float = 30.0,
    max_speed: float = 1.0,
    max_angular_speed: float = np.deg2rad(100.0),
) -> np.ndarray:
    """A hand-held camera in a room: smooth random walks of position and of all three rotation angles.

    A person holding an RGB-D camera looks around and walks about (the TUM RGB-D benchmark's hand-held
    recordings reach about 100 deg/s and 1 m/s): the yaw wanders freely, pitch and roll swing about a
    slightly downward, level view (standard deviations about 15 and 10 deg), each angle a damped random
    walk whose rate stays below ``max_angular_speed`` (rad/s) in all; the position wanders around a point
    of ``free_area`` at hand height (1.1-1.6 m) with speeds below ``max_speed`` m/s. Rates are limited by
    scaling the whole motion of an exceeding frame down, so the path stays smooth.
    """
    x0, x1, z0, z1 = free_area
    dt = 1.0 / fps
    # typical rates: a third of the maxima, so that the limits cut the rare peaks only
    rate = max_angular_speed / 3.0
    yaw = rng.uniform(-np.pi, np.pi) + _damped_walk(rng, num_frames, dt, rate, 2.0, spring=False)
    pitch = np.deg2rad(-8.0) + _damped_walk(rng, num_frames, dt, 0.6 * rate, 1.5)
    roll = _damped_walk(rng, num_frames, dt, 0.4 * rate, 1.5)
    # around a point of the inner part of the room (the walk reaches out from there)
    cx, cz, hx, hz = (x0 + x1) / 2, (z0 + z1) / 2, (x1 - x0) * 0.3, (z1 - z0) * 0.3
    centre = np.array([rng.uniform(cx - hx, cx + hx), -rng.uniform(1.1, 1.6), rng.uniform(cz - hz, cz + hz)])
    offsets = np.stack(
        [_damped_walk(rng, num_frames, dt, max_speed / 3.0 * w, 4.0) for w in (1.0, 0.3, 1.0)], -1
    )
    position = centre + offsets
    position[:, 0] = np.clip(position[:, 0], x0, x1)
    position[:, 2] = np.clip(position[:, 2], z0, z1)
    # rate limits: where a step turns or moves faster than allowed, the step is shrunk (cumulatively)
    angles = np.stack([yaw, pitch, roll], -1)
    steps_a, steps_p = np.diff(angles, axis=0), np.diff(position, axis=0)
    turn = np.linalg.norm(steps_a, axis=1) / dt  # a bound of the angular speed (Euler rates)
    move = np.linalg.norm(steps_p, axis=1) / dt
    scale = np.minimum(
        1.0, np.minimum(max_angular_speed / np.maximum(turn, 1e-12), max_speed / np.maximum(move, 1e-12))
    )
    angles = angles[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(steps_a * scale[:, None], axis=0)])
    position = position[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(steps_p * scale[:, None], axis=0)])
    position[:, 0] = np.clip(position[:, 0], x0, x1)
    position[:, 2] = np.clip(position[:, 2], z0, z1)
    return camera_pose(position, angles[:, 0], angles[:, 1], angles[:, 2])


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
