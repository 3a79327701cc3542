"""The one tracking loop (``siamtrack.runtime.loop.run_tracker``): callbacks, early stop, timing, partial results."""

from __future__ import annotations

import time

import numpy as np
import pytest

from siamtrack.runtime.loop import TrackingAborted, TrackRun, run_tracker

FRAMES = [np.full((40, 60, 3), i, np.uint8) for i in range(6)]
BOX = (10.0, 12.0, 8.0, 6.0)


class Stepper:
    """Moves the box 1 px right per update; score = frame value / 10; fails on frame ``fail_at``."""

    def __init__(self, fail_at: int | None = None, error: BaseException | None = None) -> None:
        self.fail_at, self.error = fail_at, error or RuntimeError("backend exploded")
        self.inits: list[tuple[int, np.ndarray]] = []
        self.box = None

    def init(self, frame, box):
        self.inits.append((int(frame[0, 0, 0]), box))
        self.box = np.asarray(box, dtype=np.float64).copy()

    def update(self, frame):
        if int(frame[0, 0, 0]) == self.fail_at:
            raise self.error
        self.box = self.box + [1.0, 0.0, 0.0, 0.0]
        return self.box, frame[0, 0, 0] / 10.0


def test_records_every_frame_and_calls_back_in_order():
    seen = []
    tracker = Stepper()
    run = run_tracker(tracker, FRAMES, BOX, lambda *args: seen.append(args))
    assert isinstance(run, TrackRun) and run.boxes.shape == (6, 4) and run.boxes.dtype == np.float64
    np.testing.assert_array_equal(run.boxes[0], BOX)
    np.testing.assert_array_equal(run.boxes[:, 0], [10, 11, 12, 13, 14, 15])
    assert np.isnan(run.scores[0]) and run.scores[1:].tolist() == [0.1, 0.2, 0.3, 0.4, 0.5]
    # init got a float64 copy (the tracker cannot change the caller's box)
    assert tracker.inits[0][0] == 0 and tracker.inits[0][1].dtype == np.float64
    assert [s[0] for s in seen] == list(range(6)) and seen[3][1] is FRAMES[3]
    np.testing.assert_array_equal(seen[3][2], run.boxes[3])
    assert np.isnan(seen[0][3]) and seen[2][3] == 0.2
    assert run.frame_seconds.shape == (6,) and run.seconds == pytest.approx(run.frame_seconds.sum())
    assert run.fps == pytest.approx(6 / run.seconds)


def test_a_true_callback_return_stops_after_that_frame_and_frames_after_it_are_not_read():
    read = []

    def frames():
        for i, frame in enumerate(FRAMES):
            read.append(i)
            yield frame

    run = run_tracker(Stepper(), frames(), BOX, lambda index, *_: index == 2)
    assert len(run.boxes) == 3 and read == [0, 1, 2]


def test_start_offsets_indices_and_messages():
    seen = []
    run = run_tracker(Stepper(), FRAMES[3:], BOX, lambda index, *_: seen.append(index), start=3)
    assert seen == [3, 4, 5] and len(run.boxes) == 3


def test_only_init_and_update_are_timed():
    class Slow(Stepper):
        def update(self, frame):
            time.sleep(0.02)
            return super().update(frame)

    def slow_frames():
        for frame in FRAMES[:3]:
            time.sleep(0.05)  # decoding is not the tracker's cost
            yield frame

    run = run_tracker(Slow(), slow_frames(), BOX, lambda *_: time.sleep(0.05))
    assert 0.04 <= run.seconds < 0.25 and run.frame_seconds[0] < 0.04  # excluded: 0.3 s of reads and callbacks


def test_a_failure_mid_run_carries_the_frames_before_it():
    cause = RuntimeError("backend exploded")
    with pytest.raises(TrackingAborted, match="tracking stopped at frame 3: backend exploded") as info:
        run_tracker(Stepper(fail_at=3, error=cause), FRAMES, BOX)
    aborted = info.value
    assert aborted.index == 3 and aborted.cause is cause and aborted.__cause__ is cause
    assert aborted.partial.boxes.shape == (3, 4) and len(aborted.partial.scores) == 3
    assert len(aborted.partial.frame_seconds) == 3
    np.testing.assert_array_equal(aborted.partial.boxes[:, 0], [10, 11, 12])


def test_reader_errors_and_interrupts_after_the_first_frame_are_wrapped_too():
    def frames():
        yield FRAMES[0]
        yield FRAMES[1]
        raise OSError("frame 2: cannot decode image 2.jpg")

    with pytest.raises(TrackingAborted) as info:
        run_tracker(Stepper(), frames(), BOX)
    assert str(info.value) == "tracking stopped at frame 2: cannot decode image 2.jpg" and info.value.index == 2
    with pytest.raises(TrackingAborted) as info:
        run_tracker(Stepper(fail_at=4, error=KeyboardInterrupt()), FRAMES, BOX)
    assert isinstance(info.value.cause, KeyboardInterrupt) and len(info.value.partial.boxes) == 4


def test_a_failing_callback_keeps_the_frame_it_was_called_for():
    def callback(index, *_):
        if index == 2:
            raise ValueError("sink full")

    with pytest.raises(TrackingAborted, match="frame 3: sink full") as info:
        run_tracker(Stepper(), FRAMES, BOX, callback)
    assert len(info.value.partial.boxes) == 3


def test_first_frame_errors_and_unwrapped_mode_raise_the_error_itself():
    class BadInit(Stepper):
        def init(self, frame, box):
            raise ValueError("initial box lies wholly outside")

    with pytest.raises(ValueError, match="wholly outside"):
        run_tracker(BadInit(), FRAMES, BOX)
    cause = RuntimeError("backend exploded")
    with pytest.raises(RuntimeError) as info:
        run_tracker(Stepper(fail_at=2, error=cause), FRAMES, BOX, partial_on_error=False)
    assert info.value is cause
    with pytest.raises(ValueError, match="no frames to track"):
        run_tracker(Stepper(), [], BOX)


def test_a_box_of_another_shape_is_refused_naming_the_frame():
    class Bad(Stepper):
        def update(self, frame):
            return np.zeros(3), 0.0

    with pytest.raises(ValueError, match=r"sequence 'x' frame 1: tracker returned a box of shape \(3,\), "
                                         r"expected \(4,\)"):
        run_tracker(Bad(), FRAMES, BOX, where="sequence 'x' ", partial_on_error=False)
    with pytest.raises(TrackingAborted) as info:
        run_tracker(Bad(), FRAMES, BOX)
    assert len(info.value.partial.boxes) == len(info.value.partial.frame_seconds) == 1


def test_several_targets_at_once():
    class Pair:
        def init(self, frame, boxes):
            self.boxes = np.asarray(boxes, dtype=np.float64)

        def update(self, frame):
            self.boxes = self.boxes + 1.0
            return self.boxes, [0.5, 0.25]

    boxes = np.array([BOX, (30.0, 5.0, 4.0, 4.0)])
    run = run_tracker(Pair(), FRAMES[:3], boxes)
    assert run.boxes.shape == (3, 2, 4) and run.scores.shape == (3, 2)
    assert np.isnan(run.scores[0]).all() and run.scores[2].tolist() == [0.5, 0.25]
    np.testing.assert_array_equal(run.boxes[2], boxes + 2.0)
