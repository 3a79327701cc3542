"""Follow control: keep a tracked target centred with a pan/tilt camera mount.

Angle error of the target from the optical axis, for a pinhole camera with
focal length ``f`` (pixels) and image coordinates ``x`` (right), ``y`` (down)
measured from the image centre (:func:`pixel_to_angles`)::

    θ = atan(x / f)                  (pan: rotation about the camera's vertical axis)
    φ = atan(y / sqrt(f² + x²))      (tilt: then about the panned horizontal axis)

which inverts the projection of the direction ``(cos φ sin θ, sin φ, cos φ cos θ)``
exactly, so ``(θ, φ)`` are the pan and tilt a mount must add to look at the
target. The error is ``e = (θ, φ) − desired`` and each axis has a PI
controller (:class:`PIController`)::

    u(k) = kp · e(k) + ki · Ts · Σ_{i ≤ k} e(i)

whose output ``u`` is the axis rate command (rad/s for errors in rad and
``kp`` in 1/s), limited to ``[u_min, u_max]``. Anti-windup (a saturated
actuator cannot act on a growing integral, which then overshoots when the
error reverses): ``"conditional"`` stops integrating while the output is
saturated in the direction the error pushes, ``"clamp"`` bounds the integral
term by the output limits, ``"none"`` is the textbook controller.

Positive pan turns the camera right, positive tilt turns it down, matching
positive ``x`` and ``y``. numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ANTI_WINDUP", "FollowCommand", "PIController", "PanTiltFollower", "pixel_to_angles"]

#: Anti-windup modes of :class:`PIController`.
ANTI_WINDUP = ("conditional", "clamp", "none")


def pixel_to_angles(x: float | np.ndarray, y: float | np.ndarray, focal: float) -> tuple[np.ndarray, np.ndarray]:
    """Pan and tilt angles of image points measured from the image centre.

    Args:
        x: ``[...]`` horizontal offsets from the image centre (pixels, right positive).
        y: ``[...]`` vertical offsets (pixels, down positive).
        focal: Focal length in pixels (> 0).

    Returns:
        ``(θ [...], φ [...])`` in radians: ``atan(x / f)``, ``atan(y / sqrt(f² + x²))``.

    Raises:
        ValueError: for a non-positive or non-finite focal length.
    """
    if not (math.isfinite(focal) and focal > 0):
        raise ValueError(f"focal length must be a positive number of pixels, got {focal}")
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    return np.arctan(x / focal), np.arctan(y / np.sqrt(focal ** 2 + x ** 2))


class PIController:
    """Discrete PI controller with output limits and anti-windup, one axis.

    Args:
        kp: Proportional gain.
        ki: Integral gain (per second; the sum is scaled by ``ts``).
        ts: Sample time in seconds (> 0).
        output_limits: ``(u_min, u_max)`` with ``u_min < u_max`` (``±inf`` allowed).
        anti_windup: One of :data:`ANTI_WINDUP`.

    Raises:
        ValueError: for negative gains, a non-positive sample time, inverted
            limits or an unknown anti-windup mode.
    """

    def __init__(self, kp: float = 1.0, ki: float = 0.75, ts: float = 1.0 / 30.0,
                 output_limits: tuple[float, float] = (-math.inf, math.inf),
                 anti_windup: str = "conditional") -> None:
        if not (math.isfinite(kp) and kp >= 0 and math.isfinite(ki) and ki >= 0):
            raise ValueError(f"gains must be finite and >= 0, got kp={kp}, ki={ki}")
        if not (math.isfinite(ts) and ts > 0):
            raise ValueError(f"sample time ts must be > 0 seconds, got {ts}")
        u_min, u_max = (float(v) for v in output_limits)
        if math.isnan(u_min) or math.isnan(u_max) or not u_min < u_max:
            raise ValueError(f"output_limits must be (u_min, u_max) with u_min < u_max, got {output_limits}")
        if anti_windup not in ANTI_WINDUP:
            raise ValueError(f"anti_windup must be one of {ANTI_WINDUP}, got {anti_windup!r}")
        self.kp, self.ki, self.ts = float(kp), float(ki), float(ts)
        self.u_min, self.u_max = u_min, u_max
        self.anti_windup = anti_windup
        self.error_sum = 0.0  # Σ e(i)
        self.saturated = False

    @property
    def integral(self) -> float:
        """The integral term ``ki · Ts · Σ e(i)``."""
        return self.ki * self.ts * self.error_sum

    def reset(self) -> None:
        """Forget the integral (e.g. when the target is lost and the mount stops)."""
        self.error_sum = 0.0
        self.saturated = False

    def step(self, error: float) -> float:
        """Feed ``e(k)`` and return the limited command ``u(k)``.

        Raises:
            ValueError: for a non-finite error.
        """
        e = float(error)
        if not math.isfinite(e):
            raise ValueError(f"controller error must be finite, got {error}")
        candidate = self.error_sum + e
        if self.anti_windup == "clamp" and self.ki > 0:
            # Bound the integral term itself: it can never ask for more than the actuator gives.
            scale = self.ki * self.ts
            candidate = min(max(candidate, self.u_min / scale), self.u_max / scale)
        unlimited = self.kp * e + self.ki * self.ts * candidate
        limited = min(max(unlimited, self.u_min), self.u_max)
        self.saturated = limited != unlimited
        if self.anti_windup == "conditional" and self.saturated and e * unlimited > 0:
            # Integrating would only push further into the limit: keep the old sum.
            candidate = self.error_sum
            limited = min(max(self.kp * e + self.ki * self.ts * candidate, self.u_min), self.u_max)
        self.error_sum = candidate
        return limited


@dataclass
class FollowCommand:
    """One :meth:`PanTiltFollower.step` result.

    Attributes:
        pan_rate: Pan command (rad/s with default units; positive: turn right).
        tilt_rate: Tilt command (positive: turn down).
        pan_error: Pan angle error ``θ − θ_desired`` (rad).
        tilt_error: Tilt angle error ``φ − φ_desired`` (rad).
    """

    pan_rate: float
    tilt_rate: float
    pan_error: float
    tilt_error: float


class PanTiltFollower:
    """Turn a tracked box into pan/tilt rate commands that centre it.

    Args:
        focal: Focal length in pixels (> 0).
        image_size: ``(width, height)``; the image centre is ``(width / 2, height / 2)``
            in continuous pixel coordinates.
        ts: Sample time in seconds (the frame period).
        kp: Proportional gain of both axes.
        ki: Integral gain of both axes.
        rate_limit: Largest ``|rate|`` per axis (``inf``: unlimited).
        desired: ``(θ_d, φ_d)`` angles the target should sit at (rad; ``(0, 0)``: centred).
        anti_windup: One of :data:`ANTI_WINDUP`.

    Raises:
        ValueError: for a bad focal length, image size or controller setting.
    """

    def __init__(self, focal: float, image_size: tuple[int, int], ts: float = 1.0 / 30.0, kp: float = 1.0,
                 ki: float = 0.75, rate_limit: float = math.inf, desired: tuple[float, float] = (0.0, 0.0),
                 anti_windup: str = "conditional") -> None:
        pixel_to_angles(0.0, 0.0, focal)  # validates the focal length
        width, height = (float(v) for v in image_size)
        if not (width > 0 and height > 0):
            raise ValueError(f"image_size must be (width, height) > 0, got {image_size}")
        if not rate_limit > 0:
            raise ValueError(f"rate_limit must be > 0, got {rate_limit}")
        self.focal = float(focal)
        self.center = np.array([width / 2.0, height / 2.0])
        self.desired = np.asarray(desired, dtype=np.float64).reshape(2)
        limits = (-float(rate_limit), float(rate_limit))
        self.pan = PIController(kp, ki, ts, limits, anti_windup)
        self.tilt = PIController(kp, ki, ts, limits, anti_windup)

    def errors(self, point) -> tuple[float, float]:
        """``(θ − θ_d, φ − φ_d)`` for an image point ``(px, py)`` (continuous pixels)."""
        px, py = np.asarray(point, dtype=np.float64).reshape(2) - self.center
        theta, phi = pixel_to_angles(px, py, self.focal)
        return float(theta) - float(self.desired[0]), float(phi) - float(self.desired[1])

    def step(self, point) -> FollowCommand:
        """Rate commands for the target at image point ``(px, py)``."""
        e_pan, e_tilt = self.errors(point)
        return FollowCommand(self.pan.step(e_pan), self.tilt.step(e_tilt), e_pan, e_tilt)

    def step_box(self, box) -> FollowCommand:
        """Rate commands for the centre of an ``(x, y, w, h)`` box."""
        x, y, w, h = (float(v) for v in np.asarray(box, dtype=np.float64).reshape(4))
        return self.step((x + w / 2.0, y + h / 2.0))

    def reset(self) -> None:
        """Reset both integrals (call when the target is lost and the mount holds still)."""
        self.pan.reset()
        self.tilt.reset()
