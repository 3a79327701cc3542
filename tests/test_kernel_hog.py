"""KCF on HOG (siamtrack.runtime.classical.kernel_hog): kernel maths, HOG, tracking, input checks."""

from __future__ import annotations


import cv2
import numpy as np
import pytest

from siamtrack.data.sequences import render_sequence
from siamtrack.eval.baselines import BASELINES, make_baseline
from siamtrack.eval.runner import run_sequence
from siamtrack.geometry import iou_xywh
from siamtrack.runtime.classical import kernel_hog
from siamtrack.runtime.classical.kernel_hog import (KernelHOGTracker, cosine_window, gaussian_correlation,
                                                    gaussian_labels, hog_features)



def _texture(shape: tuple[int, int], seed: int = 0, blur: float = 2.0) -> np.ndarray:
    """``[H, W, 3]`` uint8 smooth random texture (blurred noise, stretched to 0..255)."""
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.random((*shape, 3)).astype(np.float32), (0, 0), blur)
    img = (img - img.min()) / (img.max() - img.min())
    return (255 * img).astype(np.uint8)


# --------------------------------------------------------------------------- kernel correlation
def test_gaussian_correlation_matches_direct_loop_over_cyclic_shifts():
    rng = np.random.default_rng(1)
    x, z = rng.normal(size=(5, 7, 3)), rng.normal(size=(5, 7, 3))
    sigma = 0.7
    direct = np.empty((5, 7))
    for dy in range(5):
        for dx in range(7):
            shifted = np.roll(z, (-dy, -dx), axis=(0, 1))  # shifted[t] = z[t + s]
            direct[dy, dx] = np.exp(-np.sum((x - shifted) ** 2) / (sigma ** 2 * x.size))
    np.testing.assert_allclose(gaussian_correlation(x, z, sigma), direct, rtol=1e-10, atol=1e-12)
    # Self-correlation is 1 at zero shift (the distance is 0 there).
    assert gaussian_correlation(x, x, sigma)[0, 0] == pytest.approx(1.0)


def test_ridge_regression_finds_the_cyclic_shift():
    # Train on x with the Gaussian target, detect on x rolled by (3, -2): the peak is at that shift.
    rng = np.random.default_rng(2)
    x = rng.normal(size=(16, 20, 4))
    y = gaussian_labels((16, 20), sigma=1.5)
    kxx = gaussian_correlation(x, x, 0.5)
    alphaf = np.fft.fft2(y) / (np.fft.fft2(kxx) + 1e-4)
    # Training reproduces the labels almost exactly (the regulariser is tiny).
    fit = np.real(np.fft.ifft2(alphaf * np.fft.fft2(kxx)))
    np.testing.assert_allclose(fit, y, atol=1e-2)
    z = np.roll(x, (3, -2), axis=(0, 1))
    response = np.real(np.fft.ifft2(alphaf * np.fft.fft2(gaussian_correlation(x, z, 0.5))))
    py, px = np.unravel_index(np.argmax(response), response.shape)
    assert (py, px) == (3, 20 - 2)
    assert response[py, px] == pytest.approx(1.0, abs=1e-2)


def test_gaussian_labels_and_cosine_window():
    y = gaussian_labels((6, 8), sigma=1.0)
    assert y[0, 0] == 1.0
    assert y[1, 0] == pytest.approx(np.exp(-0.5)) and y[-1, 0] == pytest.approx(np.exp(-0.5))
    assert y[0, 4] == pytest.approx(np.exp(-8.0))  # farthest shift: 4 cells
    w = cosine_window((6, 8))
    assert w.shape == (6, 8) and w[0].max() == 0.0 and w.max() <= 1.0


def test_gaussian_correlation_rejects_mismatched_maps():
    with pytest.raises(ValueError, match="one shape"):
        gaussian_correlation(np.zeros((4, 4, 2)), np.zeros((4, 5, 2)), 0.5)
    with pytest.raises(ValueError, match="sigma"):
        gaussian_correlation(np.zeros((4, 4, 2)), np.zeros((4, 4, 2)), 0.0)


# ----------------------------------------------------------------------------------- HOG
def test_hog_shape_and_cell_size():
    img = _texture((42, 50))
    assert hog_features(img, cell_size=4).shape == (10, 12, 36)
    assert hog_features(img, cell_size=6).shape == (7, 8, 36)
    assert hog_features(img[..., 0], cell_size=4, border=1).shape == (10, 12, 36)
    with pytest.raises(ValueError, match="cell_size"):
        hog_features(img, cell_size=1)
    with pytest.raises(ValueError, match="smaller than one"):
        hog_features(img[:3, :3], cell_size=4)


def test_edges_vote_into_the_orientation_bins_of_their_gradient():
    vertical_edge = np.zeros((32, 32), np.uint8)
    vertical_edge[:, 16:] = 200  # horizontal gradient: orientation 0
    horizontal_edge = vertical_edge.T.copy()  # vertical gradient: orientation pi / 2
    # Bins are centred at (b + 0.5) · 20°: 0° splits between bins 0 and 8, 90° is bin 4's centre.
    h = hog_features(vertical_edge, cell_size=4)[..., :9].sum(axis=(0, 1))
    assert (h[0] + h[8]) / h.sum() > 0.99
    assert h[0] == pytest.approx(h[8], rel=1e-3)
    v = hog_features(horizontal_edge, cell_size=4)[..., :9].sum(axis=(0, 1))
    assert v[4] / v.sum() > 0.99
    # Only the cells next to the edge see it (no gradient elsewhere).
    per_cell = hog_features(vertical_edge, cell_size=4).sum(axis=(0, 2))
    assert per_cell[[3, 4]].min() > 0 and per_cell[[0, 1, 6, 7]].max() == 0


def test_diagonal_gradient_lands_in_the_45_degree_bins():
    yy, xx = np.mgrid[0:34, 0:34]
    ramp = (3 * (xx + yy)).astype(np.float32)  # gradient along (1, 1): 45°, between bins 1 (30°) and 2 (50°)
    mag, theta = kernel_hog._gradients(ramp)
    # Drop the one-pixel ring where the replicated border halves one of the differences.
    h = kernel_hog._cell_histograms(mag[1:-1, 1:-1], theta[1:-1, 1:-1], cell_size=4).sum(axis=(0, 1))
    assert (h[1] + h[2]) / h.sum() > 0.99
    assert h[2] / h[1] == pytest.approx(0.75 / 0.25, rel=0.05)  # 45° is 3/4 of the way from 30° to 50°


def test_cell_histograms_conserve_gradient_magnitude():
    img = _texture((24, 36)).astype(np.float32)
    mag, theta = kernel_hog._gradients(img)
    hist = kernel_hog._cell_histograms(mag, theta, 4)
    assert hist.shape == (6, 9, 9)
    assert hist.sum() == pytest.approx(float(mag.sum()), rel=1e-6)


def test_hog_is_invariant_to_contrast_scaling():
    img = _texture((40, 40), blur=1.5)
    dim = (img // 2).astype(np.uint8)
    a, b = hog_features(img // 2 * 2), hog_features(dim)
    # Block normalisation removes the global gain (up to the regulariser and uint8 rounding).
    np.testing.assert_allclose(a, b, atol=0.02)


def test_hog_channel_with_strongest_gradient_wins():
    img = np.zeros((16, 16, 3), np.uint8)
    img[:, 8:, 2] = 255  # a red vertical edge, invisible in the blue and green channels
    h = hog_features(img, cell_size=4)[..., :9].sum(axis=(0, 1))
    assert (h[0] + h[8]) / h.sum() > 0.99


# --------------------------------------------------------------------------------- tracker
def test_tracker_finds_a_translated_copy_to_subcell_precision():
    frame = _texture((160, 200), seed=3)
    box = np.array([80.0, 60.0, 40.0, 32.0])
    for dy, dx in ((3, -5), (-6, 2), (0, 7)):
        tracker = KernelHOGTracker(scale_steps=(1.0,), interp=0.0)
        tracker.init(frame, box)
        out, score = tracker.update(np.roll(frame, (dy, dx), axis=(0, 1)))
        np.testing.assert_allclose(out[:2] - box[:2], [dx, dy], atol=0.6)
        np.testing.assert_allclose(out[2:], box[2:])
        assert score > 0.5


def test_tracker_follows_a_growing_target():
    # A textured target zoomed by 1 % per frame on a static background: the box grows with it.
    background = _texture((200, 240), seed=4, blur=3.0) // 2
    sprite = _texture((40, 40), seed=5, blur=1.5)
    frames, truth = [], []
    for t in range(25):
        side = 40.0 * 1.01 ** t
        cx, cy = 110.0 + t, 100.0
        img = background.copy()
        s = int(round(side))
        x0, y0 = int(round(cx - s / 2)), int(round(cy - s / 2))
        img[y0:y0 + s, x0:x0 + s] = cv2.resize(sprite, (s, s), interpolation=cv2.INTER_LINEAR)
        frames.append(img)
        truth.append([x0, y0, s, s])
    tracker = KernelHOGTracker()
    tracker.init(frames[0], truth[0])
    for frame in frames[1:]:
        box, _ = tracker.update(frame)
    assert iou_xywh(box, np.asarray(truth[-1], float)) > 0.75
    assert box[2] / truth[0][2] > 1.12  # the truth grew by 27 %; a fixed-size box would fail this


def test_tracker_follows_a_synthetic_clip():
    seq = render_sequence(0, 2, length=60)
    result = run_sequence(KernelHOGTracker(), seq)
    ious = iou_xywh(result.boxes, seq.boxes)
    assert np.mean(ious) > 0.7, ious.round(2)
    assert np.all(np.isfinite(result.boxes))


def test_tracker_input_checks():
    frame = _texture((60, 80))
    tracker = KernelHOGTracker()
    with pytest.raises(RuntimeError, match="before init"):
        tracker.update(frame)
    with pytest.raises(ValueError, match="positive width"):
        tracker.init(frame, (10, 10, 0, 5))
    with pytest.raises(ValueError, match="4 numbers"):
        tracker.init(frame, (10, 10, 5))
    with pytest.raises(ValueError, match="finite"):
        tracker.init(frame, (10, np.nan, 5, 5))
    with pytest.raises(ValueError, match="outside"):
        tracker.init(frame, (500, 10, 5, 5))
    with pytest.raises(ValueError, match="uint8"):
        tracker.init(frame.astype(np.float32), (10, 10, 5, 5))
    tracker.init(frame, (10, 10, 20, 20))
    with pytest.raises(ValueError, match="shape"):
        tracker.update(frame[..., :2])
    with pytest.raises(ValueError, match="cell_size"):
        KernelHOGTracker(cell_size=1)
    with pytest.raises(ValueError, match="scale_steps"):
        KernelHOGTracker(scale_steps=(1.0, -0.5))
    with pytest.raises(ValueError, match="interp"):
        KernelHOGTracker(interp=1.5)


def test_registered_as_baseline():
    assert "kernel_hog" in BASELINES
    tracker = make_baseline("kernel_hog", cell_size=6)
    assert isinstance(tracker, KernelHOGTracker) and tracker.cell_size == 6
