"""A constant-velocity Kalman filter for 2-D positions, in numpy only.

State ``[x, vx, y, vy]`` (position and velocity per axis, image pixels and
pixels per step), measurement ``[x, y]``. The motion model is

    x_{k+1} = F x_k + w,   F = blockdiag([[1, dt], [0, 1]], [[1, dt], [0, 1]]),
    z_k     = H x_k + v,   H = [[1, 0, 0, 0], [0, 0, 1, 0]],

with the process noise ``w`` from the discrete white-noise-acceleration model
(a random acceleration of variance ``process_noise`` per step, so position and
velocity noise are correlated) and isotropic measurement noise ``v`` of
variance ``measurement_noise``.

The predict and correct equations are OpenCV's :class:`cv2.KalmanFilter`
(float64; cv2 is a runtime dependency anyway); this class builds the model,
checks its inputs, and adds per-measurement noise and Mahalanobis gating.

Shared by the classical detectors (:mod:`siamtrack.runtime.classical`) and the
multi-target controller; it must never import torch.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["ConstantVelocityKalman"]


def _as_xy(xy, what: str) -> np.ndarray:
    """``(x, y)`` → ``[2]`` float64, with a clear error for anything else."""
    arr = np.asarray(xy, dtype=np.float64).reshape(-1)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be 2 finite numbers (x, y), got {np.asarray(xy).tolist()!r}")
    return arr


class ConstantVelocityKalman:
    """Constant-velocity Kalman filter on ``[x, vx, y, vy]``.

    Args:
        process_noise: Variance of the random acceleration per step (pixels² /
            step⁴). Larger values let the velocity change faster (more agile,
            noisier prediction).
        measurement_noise: Variance of a position measurement (pixels²).
            Larger values trust the prediction more than the measurements.
        dt: Time step between ``predict`` calls (frames).
        initial_velocity_var: Variance of the (unknown, zero-mean) initial
            velocity (pixels² / step²).

    Raises:
        ValueError: for non-positive noises or ``dt``.
    """

    def __init__(self, process_noise: float = 1.0, measurement_noise: float = 4.0, dt: float = 1.0,
                 initial_velocity_var: float = 100.0) -> None:
        for name, value in (("process_noise", process_noise), ("measurement_noise", measurement_noise),
                            ("dt", dt), ("initial_velocity_var", initial_velocity_var)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        self.process_noise = float(process_noise)
        self.measurement_noise = float(measurement_noise)
        self.dt = float(dt)
        self.initial_velocity_var = float(initial_velocity_var)
        self._filter = cv2.KalmanFilter(4, 2, 0, cv2.CV_64F)
        one = np.array([[1.0, self.dt], [0.0, 1.0]])
        self._filter.transitionMatrix = np.kron(np.eye(2), one)  # [4, 4]
        # Discrete white-noise acceleration: G = [dt²/2, dt]ᵀ, Q = q · G Gᵀ per axis.
        g = np.array([[0.5 * self.dt ** 2], [self.dt]])
        self._filter.processNoiseCov = np.kron(np.eye(2), self.process_noise * (g @ g.T))  # [4, 4]
        self._filter.measurementMatrix = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])  # [2, 4]
        self._filter.measurementNoiseCov = self.measurement_noise * np.eye(2)  # [2, 2]
        self._initialized = False

    # The model and the estimate, as OpenCV holds them (float64 arrays).
    @property
    def F(self) -> np.ndarray:
        """``[4, 4]`` transition matrix."""
        return self._filter.transitionMatrix

    @property
    def Q(self) -> np.ndarray:
        """``[4, 4]`` process noise covariance."""
        return self._filter.processNoiseCov

    @property
    def H(self) -> np.ndarray:
        """``[2, 4]`` measurement matrix."""
        return self._filter.measurementMatrix

    @property
    def R(self) -> np.ndarray:
        """``[2, 2]`` measurement noise covariance of the filter (not of a one-off :meth:`update`)."""
        return self._filter.measurementNoiseCov

    @property
    def x(self) -> np.ndarray | None:
        """``[4]`` state ``[x, vx, y, vy]``; ``None`` before :meth:`init`."""
        return self._filter.statePost.reshape(4) if self._initialized else None

    @property
    def P(self) -> np.ndarray | None:
        """``[4, 4]`` state covariance; ``None`` before :meth:`init`."""
        return self._filter.errorCovPost if self._initialized else None

    @property
    def initialized(self) -> bool:
        """Whether :meth:`init` has been called."""
        return self._initialized

    def _require(self) -> None:
        if not self._initialized:
            raise RuntimeError("ConstantVelocityKalman used before init(xy)")

    def init(self, xy) -> None:
        """Start at position ``xy`` ``(x, y)`` with zero velocity.

        The position starts with the measurement variance, the velocity with
        ``initial_velocity_var`` (unknown until a second measurement).
        """
        x, y = _as_xy(xy, "init position")
        self._filter.statePost = np.array([[x], [0.0], [y], [0.0]])
        self._filter.errorCovPost = np.diag([self.measurement_noise, self.initial_velocity_var,
                                             self.measurement_noise, self.initial_velocity_var])
        self._initialized = True

    def predict(self) -> np.ndarray:
        """Advance one step of ``dt`` (OpenCV's predict also makes the prediction the current estimate).

        Returns:
            ``[2]`` predicted position ``(x, y)``.
        """
        self._require()
        self._filter.predict()
        return self.position

    def update(self, xy, measurement_noise: float | None = None) -> np.ndarray:
        """Fuse a position measurement ``xy`` ``(x, y)`` (call after :meth:`predict`).

        Args:
            xy: Measured position.
            measurement_noise: Variance of this one measurement (pixels²)
                instead of the filter's, e.g. larger for a partly occluded,
                biased detection; ``None`` uses ``self.measurement_noise``.

        Returns:
            ``[2]`` corrected position ``(x, y)``.
        """
        self._require()
        z = _as_xy(xy, "measurement").reshape(2, 1)
        if measurement_noise is None:
            self._filter.correct(z)
        elif np.isfinite(measurement_noise) and measurement_noise > 0:
            own = self.R.copy()
            self._filter.measurementNoiseCov = float(measurement_noise) * np.eye(2)
            try:
                self._filter.correct(z)
            finally:
                self._filter.measurementNoiseCov = own
        else:
            raise ValueError(f"measurement_noise must be a positive finite number, got {measurement_noise!r}")
        return self.position

    def innovation_covariance(self) -> np.ndarray:
        """``[2, 2]`` covariance ``H P Hᵀ + R`` of the next measurement (for gating)."""
        self._require()
        return self.H @ self.P @ self.H.T + self.R

    def mahalanobis(self, xy) -> float:
        """Mahalanobis distance of a measurement ``xy`` from the current prediction."""
        self._require()
        d = _as_xy(xy, "measurement") - self.position
        return float(np.sqrt(d @ np.linalg.solve(self.innovation_covariance(), d)))

    @property
    def position(self) -> np.ndarray:
        """``[2]`` current position estimate ``(x, y)`` (a copy)."""
        self._require()
        return self.x[[0, 2]]

    @property
    def velocity(self) -> np.ndarray:
        """``[2]`` current velocity estimate ``(vx, vy)`` per ``dt`` (a copy)."""
        self._require()
        return self.x[[1, 3]]
