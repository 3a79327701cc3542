"""Constant-velocity Kalman filter (siamtrack.runtime.kalman): hand-computed steps and convergence."""

from __future__ import annotations

import numpy as np
import pytest

from siamtrack.runtime.kalman import ConstantVelocityKalman


def test_matrices_match_the_white_noise_acceleration_model():
    kf = ConstantVelocityKalman(process_noise=2.0, measurement_noise=3.0, dt=2.0)
    np.testing.assert_allclose(kf.F, [[1, 2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 2], [0, 0, 0, 1]])
    # q * [[dt^4/4, dt^3/2], [dt^3/2, dt^2]] per axis with q = 2, dt = 2.
    block = 2.0 * np.array([[4.0, 4.0], [4.0, 4.0]])
    np.testing.assert_allclose(kf.Q[:2, :2], block)
    np.testing.assert_allclose(kf.Q[2:, 2:], block)
    np.testing.assert_allclose(kf.Q[:2, 2:], 0.0)
    np.testing.assert_allclose(kf.R, 3.0 * np.eye(2))


def test_one_predict_update_step_by_hand():
    # 1-D hand computation per axis (axes are independent): P0 = diag(r, v0) = diag(4, 100), q = 1, dt = 1.
    kf = ConstantVelocityKalman(process_noise=1.0, measurement_noise=4.0, dt=1.0, initial_velocity_var=100.0)
    kf.init((10.0, 20.0))
    np.testing.assert_allclose(kf.position, [10.0, 20.0])
    np.testing.assert_allclose(kf.velocity, [0.0, 0.0])
    pred = kf.predict()
    np.testing.assert_allclose(pred, [10.0, 20.0])  # zero initial velocity
    # P- = F P0 F^T + Q = [[4 + 100 + .25, 100 + .5], [100 + .5, 100 + 1]]
    p_pred = np.array([[104.25, 100.5], [100.5, 101.0]])
    np.testing.assert_allclose(kf.P[:2, :2], p_pred)
    # Measurement 13 on x, 20 on y: S = 104.25 + 4, K = [104.25, 100.5] / 108.25.
    out = kf.update((13.0, 20.0))
    k = np.array([104.25, 100.5]) / 108.25
    np.testing.assert_allclose(out, [10.0 + 3.0 * k[0], 20.0])
    np.testing.assert_allclose(kf.velocity, [3.0 * k[1], 0.0])
    p_post = (np.eye(2) - np.outer(k, [1, 0])) @ p_pred
    np.testing.assert_allclose(kf.P[:2, :2], p_post, atol=1e-9)
    np.testing.assert_allclose(kf.P, kf.P.T, atol=1e-12)


def test_tracks_constant_velocity_and_predicts_ahead():
    rng = np.random.default_rng(0)
    kf = ConstantVelocityKalman(process_noise=1e-4, measurement_noise=1.0)
    kf.init((0.0, 100.0))
    for t in range(1, 60):
        kf.predict()
        kf.update(np.array([3.0 * t, 100.0 - 2.0 * t]) + rng.normal(0.0, 1.0, 2))
    np.testing.assert_allclose(kf.velocity, [3.0, -2.0], atol=0.1)
    ahead = kf.predict()
    np.testing.assert_allclose(ahead, [3.0 * 60, 100.0 - 2.0 * 60], atol=1.5)
    # Coasting (predict without update) grows the uncertainty.
    before = np.trace(kf.innovation_covariance())
    kf.predict()
    assert np.trace(kf.innovation_covariance()) > before


def test_per_measurement_noise_weakens_the_correction():
    a, b = ConstantVelocityKalman(), ConstantVelocityKalman()
    for kf in (a, b):
        kf.init((0.0, 0.0))
        kf.predict()
    a.update((10.0, 0.0))
    b.update((10.0, 0.0), measurement_noise=400.0)
    # Gain P / (P + R) on x with P = 104.25 (see the hand computation above): R = 4 vs R = 400.
    assert a.position[0] == pytest.approx(10.0 * 104.25 / 108.25)
    assert b.position[0] == pytest.approx(10.0 * 104.25 / 504.25)
    np.testing.assert_allclose(b.R, 4.0 * np.eye(2))  # the filter's own noise is unchanged
    with pytest.raises(ValueError, match="measurement_noise"):
        b.update((1.0, 1.0), measurement_noise=0.0)


def test_mahalanobis_gates_far_measurements():
    kf = ConstantVelocityKalman(process_noise=0.1, measurement_noise=1.0)
    kf.init((0.0, 0.0))
    kf.predict()
    near, far = kf.mahalanobis((1.0, 0.0)), kf.mahalanobis((50.0, 0.0))
    assert near < 1.0 < far
    np.testing.assert_allclose(far / near, 50.0)


def test_errors():
    with pytest.raises(ValueError, match="process_noise"):
        ConstantVelocityKalman(process_noise=0.0)
    with pytest.raises(ValueError, match="measurement_noise"):
        ConstantVelocityKalman(measurement_noise=-1.0)
    kf = ConstantVelocityKalman()
    with pytest.raises(RuntimeError, match="before init"):
        kf.predict()
    with pytest.raises(ValueError, match="2 finite numbers"):
        kf.init((1.0, 2.0, 3.0))
    kf.init((1.0, 2.0))
    with pytest.raises(ValueError, match="finite"):
        kf.update((np.nan, 1.0))
