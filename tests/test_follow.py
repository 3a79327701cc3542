"""Pan/tilt follow control (siamtrack.runtime.follow) against a simulated camera mount."""

from __future__ import annotations

import math

import numpy as np
import pytest

from siamtrack.runtime.follow import PanTiltFollower, PIController, pixel_to_angles

F, W, H, TS = 400.0, 640, 480, 1.0 / 30.0


# ---------------------------------------------------------------- simulator
def direction(pan: float, tilt: float) -> np.ndarray:
    """Unit viewing direction for pan (right +) then tilt (down +); x right, y down, z forward."""
    return np.array([math.cos(tilt) * math.sin(pan), math.sin(tilt), math.cos(tilt) * math.cos(pan)])


def mount_rotation(pan: float, tilt: float) -> np.ndarray:
    """Camera-to-world rotation of a pan/tilt mount: about world y (pan), then the panned x (tilt)."""
    ry = np.array([[math.cos(pan), 0, math.sin(pan)], [0, 1, 0], [-math.sin(pan), 0, math.cos(pan)]])
    rx = np.array([[1, 0, 0], [0, math.cos(tilt), math.sin(tilt)], [0, -math.sin(tilt), math.cos(tilt)]])
    return ry @ rx


def project(world_dir: np.ndarray, pan: float, tilt: float) -> np.ndarray:
    """Pixel ``(px, py)`` (continuous, origin top-left) of a world direction seen by the mounted camera."""
    c = mount_rotation(pan, tilt).T @ world_dir
    assert c[2] > 0, "target behind the camera"
    return np.array([F * c[0] / c[2] + W / 2.0, F * c[1] / c[2] + H / 2.0])


def simulate(target, steps: int, **follower_kw):
    """Close the loop: project the target, command rates, integrate the mount angles.

    Args:
        target: ``t -> (pan, tilt)`` world direction of the target (rad) at time ``t`` (s).
        steps: Control steps of ``TS``.

    Returns:
        ``(errors [steps, 2] controller errors, true [steps, 2] target − mount angles,
        sums [steps] pan error sum, rates [steps, 2], follower)``.
    """
    follower = PanTiltFollower(F, (W, H), ts=TS, **follower_kw)
    pan = tilt = 0.0
    errors, true, sums, rates = [], [], [], []
    for k in range(steps):
        tp, tt = target(k * TS)
        cmd = follower.step(project(direction(tp, tt), pan, tilt))
        errors.append((cmd.pan_error, cmd.tilt_error))
        true.append((tp - pan, tt - tilt))
        sums.append(follower.pan.error_sum)
        rates.append((cmd.pan_rate, cmd.tilt_rate))
        pan += cmd.pan_rate * TS  # the mount integrates the rate command
        tilt += cmd.tilt_rate * TS
    return np.array(errors), np.array(true), np.array(sums), np.array(rates), follower


# ------------------------------------------------------------ angle formula
def test_pixel_to_angles_by_hand() -> None:
    theta, phi = pixel_to_angles([500.0, 0.0, 500.0, -500.0, 0.0], [0.0, 500.0, 500.0, 0.0, -250.0], 500.0)
    # atan(1) = π/4; at x = f the tilt distance is sqrt(2)·f, so φ = atan(1/√2) = 0.6154797.
    np.testing.assert_allclose(theta, [math.pi / 4, 0.0, math.pi / 4, -math.pi / 4, 0.0], atol=1e-12)
    np.testing.assert_allclose(phi, [0.0, math.pi / 4, 0.6154797087, 0.0, math.atan(-0.5)], atol=1e-9)
    with pytest.raises(ValueError, match="focal"):
        pixel_to_angles(1.0, 1.0, 0.0)


def test_angles_invert_the_projection() -> None:
    # With the mount at rest the pixel of direction (θ, φ) must give back (θ, φ), also off-axis.
    for pan, tilt in [(0.3, 0.0), (0.0, -0.2), (0.4, 0.25), (-0.5, 0.3)]:
        follower = PanTiltFollower(F, (W, H))
        np.testing.assert_allclose(follower.errors(project(direction(pan, tilt), 0.0, 0.0)), [pan, tilt],
                                   atol=1e-12)
    follower = PanTiltFollower(F, (W, H), desired=(0.1, -0.05))
    np.testing.assert_allclose(follower.errors((W / 2.0, H / 2.0)), [-0.1, 0.05])
    np.testing.assert_allclose(follower.errors(project(direction(0.1, -0.05), 0.0, 0.0)), [0.0, 0.0], atol=1e-12)


# ------------------------------------------------------------------ PI maths
def test_pi_output_by_hand() -> None:
    pi = PIController(kp=1.0, ki=0.75, ts=0.1)
    # u(k) = kp e(k) + ki Ts Σ e(i): 0.2 + 0.075·0.2 = 0.215, then 0.1 + 0.075·0.3 = 0.1225, ...
    assert pi.step(0.2) == pytest.approx(0.215)
    assert pi.step(0.1) == pytest.approx(0.1225)
    assert pi.step(-0.3) == pytest.approx(-0.3)  # the sum is back to 0
    assert pi.integral == pytest.approx(0.0)
    limited = PIController(kp=2.0, ki=0.0, ts=0.1, output_limits=(-0.5, 0.5))
    assert limited.step(1.0) == 0.5 and limited.saturated
    assert limited.step(-0.1) == pytest.approx(-0.2) and not limited.saturated


@pytest.mark.parametrize("kwargs, message", [
    ({"kp": -1.0}, "gains"), ({"ts": 0.0}, "ts"), ({"output_limits": (1.0, -1.0)}, "u_min < u_max"),
    ({"anti_windup": "magic"}, "anti_windup"),
])
def test_pi_rejects_bad_settings(kwargs, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        PIController(**kwargs)


# ---------------------------------------------------------- closed loop
def test_static_target_converges_to_the_centre() -> None:
    errors, true, _, _, _ = simulate(lambda t: (0.3, 0.1), 600)
    assert np.abs(errors[0]).tolist() == pytest.approx([0.3, 0.1])
    # Poles of s² + kp s + ki at −0.5 ± 0.71j: the error shrinks like e^(−t/2), ~5e−5 after 20 s.
    assert np.abs(errors[-30:]).max() < 1e-4
    assert np.abs(true[-30:]).max() < 1e-4  # and the mount really looks at the target


def test_moving_target_error_stays_bounded_and_vanishes_for_constant_rate() -> None:
    # Constant angular rate ω from the centre: the PI integrator plus the mount's make a
    # type-2 loop, e'' + kp e' + ki e = 0 with e(0) = 0, e'(0) = ω, so
    # e(t) = (ω/β) e^(−αt) sin βt, α = kp/2 = 0.5, β = sqrt(ki − α²) = 0.7071: a peak of
    # (ω/β) e^(−α t*) sin(β t*) at t* = atan(β/α)/β = 0.587 ω, then zero.
    alpha, beta = 0.5, math.sqrt(0.75 - 0.25)
    t_peak = math.atan(beta / alpha) / beta
    peak = math.exp(-alpha * t_peak) * math.sin(beta * t_peak) / beta
    errors, _, _, _, _ = simulate(lambda t: (0.2 * t, 0.0), 600)
    assert np.abs(errors[:, 0]).max() == pytest.approx(0.2 * peak, rel=0.05)
    assert np.abs(errors[-30:, 0]).max() < 1e-3
    # Both axes at once (the axes couple through the projection): still bounded, still to zero.
    rate = np.array([0.2, 0.05])
    errors, _, _, _, _ = simulate(lambda t: tuple(rate * t), 600)
    assert np.all(np.abs(errors).max(axis=0) < 1.1 * peak * rate)
    assert np.abs(errors[-30:]).max() < 1e-3


def test_sinusoidal_target_error_matches_the_loop_transfer_function() -> None:
    # E(s)/Θ(s) = s² / (s² + kp s + ki); at ω = 0.5 rad/s: |−0.25 / (0.5 + 0.5j)| = 0.3536.
    amplitude, omega = 0.3, 0.5
    errors, _, _, _, _ = simulate(lambda t: (amplitude * math.sin(omega * t), 0.0), 1800)
    steady = np.abs(errors[900:, 0]).max()
    assert steady == pytest.approx(amplitude * 0.25 / abs(0.5 + 0.5j), rel=0.03)
    assert np.abs(errors[:, 1]).max() < 1e-9  # no tilt motion, none commanded


def test_anti_windup_limits_the_integral_and_the_overshoot() -> None:
    # A 0.5 rad step with the rate limited to 0.1 rad/s: 5 s of saturation.
    step, limit = 0.5, 0.1
    results = {mode: simulate(lambda t: (step, 0.0), 900, rate_limit=limit, anti_windup=mode)
               for mode in ("conditional", "clamp", "none")}
    for mode, (errors, _, sums, rates, _) in results.items():
        assert np.abs(rates).max() <= limit + 1e-12, mode
        assert abs(errors[-1, 0]) < 1e-3, mode  # all three get there in the end
    overshoot = {mode: -r[0][:, 0].min() for mode, r in results.items()}
    integral = {mode: np.abs(r[2]).max() * 0.75 * TS for mode, r in results.items()}
    # Without anti-windup the sum grows for the whole saturated stretch (Σe ≈ 37.7 → integral
    # term 0.94, nine times the limit) and the mount swings 0.37 rad past the target.
    assert integral["none"] > 5 * limit and overshoot["none"] > 0.5 * step
    # Conditional integration stops the sum while saturated: integral term below the limit,
    # overshoot 5 % of the step. Clamping bounds the integral term by the limit itself.
    assert integral["conditional"] < limit and overshoot["conditional"] < 0.1 * step
    assert integral["clamp"] <= limit + 1e-12 and overshoot["clamp"] < 0.15 * step


def test_reset_and_box_input() -> None:
    follower = PanTiltFollower(F, (W, H))
    cmd = follower.step_box((W / 2.0 + 40.0 - 10.0, H / 2.0 - 10.0, 20.0, 20.0))  # centre 40 px right
    assert cmd.pan_error == pytest.approx(math.atan(40.0 / F)) and cmd.tilt_error == pytest.approx(0.0)
    assert cmd.pan_rate > 0 and follower.pan.error_sum != 0.0
    follower.reset()
    assert follower.pan.error_sum == 0.0 and follower.tilt.error_sum == 0.0
    with pytest.raises(ValueError, match="image_size"):
        PanTiltFollower(F, (0, 480))
