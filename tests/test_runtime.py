"""Tests of the torch-free runtime: frames, boxes, tracking maths, onnxruntime, no torch."""

from __future__ import annotations

import copy
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from siamtrack.geometry import context_sizes, iou_xywh
from siamtrack.runtime import (BundleError, OrtBackend, ScoreMapTracker, load_bundle_meta, load_tracker,
                               tracker_from_backend, validate_frame)
from siamtrack.runtime.preprocess import InputTransform
from siamtrack.runtime.siamfc import find_peak, hann_window, peak_to_displacement
from test_runtime_bundle import TOY_META, make_square_clip, make_toy_bundle

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def toy_bundle(tmp_path_factory) -> Path:
    return make_toy_bundle(tmp_path_factory.mktemp("bundle") / "toy")


def _meta(**tracker) -> dict:
    meta = copy.deepcopy(TOY_META)
    meta["tracker"].update(tracker)
    return meta


class FakeBackend:
    """Backend returning hand-made responses; records the crops it was given.

    Args:
        make_response: ``f(n) -> [n, 1, 17, 17]`` float32.
    """

    def __init__(self, make_response) -> None:
        self.make_response = make_response
        self.search_shapes: list[tuple[int, ...]] = []

    def template(self, exemplar: np.ndarray) -> dict[str, np.ndarray]:
        assert exemplar.shape == (1, 3, 127, 127) and exemplar.dtype == np.float32
        return {"kernel": np.zeros((1, 1, 15, 15), np.float32)}

    def search(self, crops: np.ndarray, template_outputs: dict) -> dict[str, np.ndarray]:
        assert "kernel" in template_outputs and crops.dtype == np.float32
        self.search_shapes.append(crops.shape)
        return {"response": self.make_response(len(crops))}


def delta_response(cells: dict[int, tuple[int, int, float]], n_expected: int):
    """Responses that are 0 except ``value`` at cell ``(row, col)`` for the given scales."""
    def make(n: int) -> np.ndarray:
        assert n == n_expected
        response = np.zeros((n, 1, 17, 17), np.float32)
        for scale, (row, col, value) in cells.items():
            response[scale, 0, row, col] = value
        return response
    return make


FRAME = np.full((240, 320, 3), 50, np.uint8)
BOX = (100.0, 80.0, 40.0, 30.0)


# ------------------------------------------------------------------ frames
@pytest.mark.parametrize("frame, message", [
    (np.zeros((20, 30, 3), np.float32), "dtype float32"),
    (np.zeros((20, 30, 3), np.uint16), "dtype uint16"),
    (np.zeros((20, 30, 4), np.uint8), r"shape \(20, 30, 4\)"),
    (np.zeros((20, 30, 2), np.uint8), r"shape \(20, 30, 2\)"),
    (np.zeros((1, 20, 30, 3), np.uint8), r"shape \(1, 20, 30, 3\)"),
    (np.zeros((0, 30, 3), np.uint8), "empty"),
    ([[1, 2], [3, 4]], "numpy array"),
])
def test_validate_frame_rejects(frame, message: str) -> None:
    with pytest.raises(ValueError, match=message) as info:
        validate_frame(frame)
    assert "[H, W, 3] uint8" in str(info.value)  # says what is expected


@pytest.mark.parametrize("shape", [(20, 30), (20, 30, 1)])
def test_validate_frame_grey(shape) -> None:
    grey = np.random.default_rng(0).integers(0, 256, shape, dtype=np.uint8)
    out = validate_frame(grey)
    assert out.shape == (20, 30, 3) and out.dtype == np.uint8
    np.testing.assert_array_equal(out[..., 1], grey.reshape(20, 30))


def test_validate_frame_passes_bgr_through() -> None:
    assert validate_frame(FRAME) is FRAME


def test_grey_frames_track(toy_bundle: Path) -> None:
    frames, boxes = make_square_clip(4)
    tracker = load_tracker(toy_bundle, threads=1)
    tracker.init(frames[0][..., 0], boxes[0])
    box, _ = tracker.update(frames[1][..., :1])
    assert iou_xywh(box, boxes[1]) > 0.7


# ------------------------------------------------------------------- boxes
@pytest.mark.parametrize("box, message", [
    ((10, 10, 0, 20), "positive width"),
    ((10, 10, 20, -5), "positive width"),
    ((10, np.nan, 20, 20), "finite"),
    ((10, 10, 20), "4 numbers"),
    ((320, 10, 20, 20), "outside"),
    ((-30, 10, 20, 20), "outside"),
    ((10, 240, 20, 20), "outside"),
    ((10, -20, 20, 20), "outside"),
])
def test_bad_init_box(box, message: str) -> None:
    tracker = ScoreMapTracker(FakeBackend(delta_response({}, 3)), _meta())
    with pytest.raises(ValueError, match=message):
        tracker.init(FRAME, box)


def test_box_partly_outside_is_accepted_and_update_needs_init() -> None:
    tracker = ScoreMapTracker(FakeBackend(delta_response({}, 3)), _meta())
    with pytest.raises(RuntimeError, match="init"):
        tracker.update(FRAME)
    tracker.init(FRAME, (-10, -10, 20, 20))
    box, _ = tracker.update(FRAME)
    assert np.all(np.isfinite(box))


# --------------------------------------------------------- tracking maths
def test_peak_to_displacement_centre_is_geometric() -> None:
    centre = (272 - 1) / 2  # 135.5 on the 17·16 grid
    np.testing.assert_allclose(peak_to_displacement((centre, centre), 272, 8, 16), [0, 0])
    # row 2 cells down, column 1 cell left: (dx, dy) = (-8, 16) crop pixels.
    np.testing.assert_allclose(peak_to_displacement((centre + 32, centre - 16), 272, 8, 16), [-8, 16])


def test_find_peak_subpixel() -> None:
    line = np.array([0.0, 1.0, 3.0, 3.0, 1.0, 0.0])
    score = np.outer(line, line)
    np.testing.assert_allclose(find_peak(score), [2, 2])
    np.testing.assert_allclose(find_peak(score, subpixel=True), [2.5, 2.5])


def test_hann_window_sums_to_one() -> None:
    window = hann_window(272)
    assert window.shape == (272, 272) and window.dtype == np.float32
    assert window.sum() == pytest.approx(1.0, rel=1e-5)
    np.testing.assert_allclose(window, window[::-1, ::-1], atol=1e-12)


@pytest.mark.parametrize("subpixel", [True, False])
@pytest.mark.parametrize("ky, kx", [(0, 0), (2, -3), (-1, 4)])
def test_peak_k_cells_off_moves_k_strides(subpixel: bool, ky: int, kx: int) -> None:
    meta = _meta(scale_num=1, window_influence=0.0, subpixel=subpixel)
    tracker = ScoreMapTracker(FakeBackend(delta_response({0: (8 + ky, 8 + kx, 1.0)}, 1)), meta)
    tracker.init(FRAME, BOX)
    _, s_x = context_sizes(BOX[2], BOX[3], 0.5, 127, 255)
    box, _ = tracker.update(FRAME)
    centre = box[:2] + box[2:] / 2
    expected = np.array([BOX[0] + BOX[2] / 2 + kx * 8 * s_x / 255, BOX[1] + BOX[3] / 2 + ky * 8 * s_x / 255])
    # Integer argmax on the 272 grid is exact to half an upsampled cell (stride/up/2 crop pixels).
    tolerance = 1e-3 if subpixel else 0.5 * 8 / 16 * s_x / 255 + 1e-9
    np.testing.assert_allclose(centre, expected, atol=tolerance)
    np.testing.assert_allclose(box[2:], BOX[2:])


def test_scales_in_one_batch_and_best_scale_wins() -> None:
    backend = FakeBackend(delta_response({0: (8, 8, 1.0), 1: (8, 8, 1.0), 2: (8, 8, 2.0)}, 3))
    tracker = ScoreMapTracker(backend, _meta())
    tracker.init(FRAME, BOX)
    box, score = tracker.update(FRAME)
    assert backend.search_shapes == [(3, 3, 255, 255)]
    assert score == pytest.approx(2.0)  # raw max of the chosen scale, no penalty applied
    np.testing.assert_allclose(box[2:], np.array(BOX[2:]) * (0.41 + 0.59 * 1.0375))


def test_equal_peaks_prefer_central_scale() -> None:
    tracker = ScoreMapTracker(FakeBackend(delta_response({i: (8, 8, 1.0) for i in range(3)}, 3)), _meta())
    tracker.init(FRAME, BOX)
    box, _ = tracker.update(FRAME)
    np.testing.assert_allclose(box[2:], BOX[2:])


def test_size_clamped_to_max_scale() -> None:
    meta = _meta(scale_step=2.0, scale_lr=1.0, max_scale=3.0)
    tracker = ScoreMapTracker(FakeBackend(delta_response({2: (8, 8, 1.0)}, 3)), meta)
    tracker.init(FRAME, BOX)
    for _ in range(4):
        box, _ = tracker.update(FRAME)
    np.testing.assert_allclose(box[2:], np.array(BOX[2:]) * 3.0)


def test_flat_response_keeps_position() -> None:
    tracker = ScoreMapTracker(FakeBackend(lambda n: np.zeros((n, 1, 17, 17), np.float32)),
                              _meta(window_influence=0.0))
    tracker.init(FRAME, BOX)
    box, score = tracker.update(FRAME)
    np.testing.assert_allclose(box, BOX)
    assert score == 0.0


def test_bad_backend_outputs() -> None:
    tracker = ScoreMapTracker(FakeBackend(lambda n: np.zeros((n, 1, 15, 15), np.float32)), _meta())
    tracker.init(FRAME, BOX)
    with pytest.raises(BundleError, match="shape"):
        tracker.update(FRAME)
    tracker = ScoreMapTracker(FakeBackend(lambda n: np.full((n, 1, 17, 17), np.nan, np.float32)), _meta())
    tracker.init(FRAME, BOX)
    with pytest.raises(FloatingPointError):
        tracker.update(FRAME)


def test_bad_tracker_meta() -> None:
    meta = _meta()
    del meta["tracker"]["scale_lr"]
    with pytest.raises(BundleError, match="'tracker.scale_lr'"):
        ScoreMapTracker(FakeBackend(None), meta)
    with pytest.raises(BundleError, match="window_influence"):
        ScoreMapTracker(FakeBackend(None), _meta(window_influence=2.0))


def test_input_transform_rgb_and_normalisation() -> None:
    crop = np.empty((4, 4, 3), np.uint8)
    crop[...] = (10, 20, 30)  # BGR
    spec = {"layout": "NCHW", "colour_order": "RGB", "range": [0, 1], "mean": [0.5, 0.4, 0.3],
            "std": [0.2, 0.25, 0.5]}
    out = InputTransform(spec)(crop)
    expected = (np.array([30, 20, 10]) / 255 - np.array(spec["mean"])) / np.array(spec["std"])
    np.testing.assert_allclose(out[:, 0, 0], expected, rtol=1e-5)
    assert out.shape == (3, 4, 4) and out.dtype == np.float32
    raw = InputTransform(TOY_META["input"])(crop)
    np.testing.assert_array_equal(raw[:, 1, 2], [10, 20, 30])


def test_unknown_head_type() -> None:
    meta = _meta()
    meta["head"]["type"] = "mystery"
    with pytest.raises(BundleError, match="mystery"):
        tracker_from_backend(FakeBackend(None), meta)


# ------------------------------------------------------------ onnxruntime
def test_ort_backend_shapes(toy_bundle: Path) -> None:
    backend = OrtBackend(toy_bundle, load_bundle_meta(toy_bundle), threads=1)
    kernel = backend.template(np.zeros((1, 3, 127, 127), np.float32))
    assert set(kernel) == {"kernel"} and kernel["kernel"].shape == (1, 1, 15, 15)
    out = backend.search(np.zeros((3, 3, 255, 255), np.float32), kernel)
    assert out["response"].shape == (3, 1, 17, 17)


def test_tracks_moving_square(toy_bundle: Path) -> None:
    frames, boxes = make_square_clip(25)
    tracker = load_tracker(toy_bundle, threads=1)
    tracker.init(frames[0], boxes[0])
    ious = [iou_xywh(tracker.update(frame)[0], gt) for frame, gt in zip(frames[1:], boxes[1:])]
    assert min(ious) > 0.8, ious


def test_target_leaving_frame_keeps_tracker_alive(toy_bundle: Path) -> None:
    frames, boxes = make_square_clip(30, start=(200.0, 100.0), step=(12.0, 0.0))
    tracker = load_tracker(toy_bundle, threads=1)
    tracker.init(frames[0], boxes[0])
    results = [tracker.update(frame) for frame in frames[1:]]
    centres = np.array([box[:2] + box[2:] / 2 for box, _ in results])
    scores = np.array([score for _, score in results])
    assert np.all(np.isfinite(centres)) and np.all(np.isfinite(scores))
    assert np.all((centres >= 0) & (centres <= (320, 240)))
    visible = boxes[1:, 0] + boxes[1:, 2] <= 320
    gone = boxes[1:, 0] >= 320
    assert scores[gone].max() < 0.1 * scores[visible].min()


# --------------------------------------------------------------- no torch
NO_TORCH_CHILD = textwrap.dedent("""
    import sys

    class BlockTorch:
        def find_spec(self, name, path=None, target=None):
            if name == "torch" or name.startswith("torch."):
                raise ImportError("torch is blocked in this test: " + name)
            return None

    sys.meta_path.insert(0, BlockTorch())
    import numpy as np
    import siamtrack.runtime
    import siamtrack.runtime.follow, siamtrack.runtime.kalman, siamtrack.runtime.median_flow
    import siamtrack.runtime.multi, siamtrack.runtime.steering, siamtrack.runtime.video
    import siamtrack.cli.track
    from siamtrack.runtime import load_tracker
    from siamtrack.runtime.classical import FeatureFusionDetector, KernelHOGTracker

    frames = [np.full((120, 160, 3), 20, np.uint8) for _ in range(4)]
    for t, frame in enumerate(frames):
        frame[40:60, 50 + 3 * t:70 + 3 * t] = (40, 60, 230)
    for tracker in (load_tracker(sys.argv[1], threads=1), KernelHOGTracker(), FeatureFusionDetector()):
        tracker.init(frames[0], (50, 40, 20, 20))
        for frame in frames[1:]:
            box, score = tracker.update(frame)
    # The backend registry knows the torch backend by name only; the loop is numpy.
    from siamtrack.runtime import backend_names, run_tracker
    assert "torch" in backend_names()
    run = run_tracker(load_tracker(sys.argv[1], backend="onnxruntime", threads=1), frames, (50, 40, 20, 20))
    assert "torch" not in sys.modules, "torch was imported"
    try:
        load_tracker(sys.argv[1], backend="torch", model=None)
        raise AssertionError("the torch backend loaded without torch")
    except ValueError as err:  # one message naming the backend, why it cannot load and what to install
        assert "backend 'torch' cannot be loaded: torch is blocked" in str(err) and "pip install" in str(err), err
    print("NO_TORCH_OK", box.round(1).tolist(), len(run.boxes))
""")


def test_runtime_never_imports_torch(toy_bundle: Path) -> None:
    proc = subprocess.run([sys.executable, "-c", NO_TORCH_CHILD, str(toy_bundle)], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "NO_TORCH_OK" in proc.stdout
