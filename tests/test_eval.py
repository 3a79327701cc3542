"""Baselines, runner, OTB reader, reports and the eval CLI (no torch, no runtime needed)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from siamtrack.data.readers import AnnotationError, parse_boxes
from siamtrack.data.registry import READERS
from siamtrack.data.sequence import Sequence
from siamtrack.eval.baselines import StaticTracker, TemplateMatchingTracker, make_baseline
from siamtrack.eval.metrics import iou_xywh
from siamtrack.eval.report import format_table, save_json, save_plots
from siamtrack.eval.runner import evaluate_trackers, run_benchmark, run_sequence
from tiny_datasets import write_otb_sequence

REPO = Path(__file__).resolve().parents[1]


def moving_square(length: int = 30, velocity: tuple[float, float] = (2.5, 1.5), side: int = 24,
                  seed: int = 0, name: str = "square") -> Sequence:
    """A random-texture square gliding over fixed clutter, with fresh sensor noise each frame."""
    rng = np.random.default_rng(seed)
    height, width = 120, 160
    background = rng.integers(60, 140, (height, width, 3), dtype=np.uint8)
    texture = rng.integers(0, 256, (side, side, 3), dtype=np.uint8)
    frames, boxes = [], []
    for t in range(length):
        x, y = int(round(10 + velocity[0] * t)), int(round(10 + velocity[1] * t))
        frame = background.astype(np.float64)
        frame[y:y + side, x:x + side] = texture
        frame += rng.normal(0.0, 6.0, frame.shape)
        frames.append(np.clip(frame, 0, 255).astype(np.uint8))
        boxes.append((x, y, side, side))
    return Sequence(name=name, boxes=np.array(boxes, float), frames=frames)


# ----------------------------------------------------------------------------- baselines


def test_template_matching_follows_translating_patch():
    seq = moving_square()
    result = run_sequence(TemplateMatchingTracker(), seq)
    ious = iou_xywh(result.boxes, seq.boxes)
    assert np.mean(ious > 0.7) >= 0.9, ious.round(2)
    assert ious[-1] > 0.7  # still on target at the end, far from where it started
    np.testing.assert_allclose(result.boxes[1:, 2:], seq.boxes[1:, 2:])  # fixed size
    assert np.all(result.scores[1:] > 0.5)


def test_template_matching_subpixel_centre():
    # Blur makes the correlation peak smooth, so the parabola fit recovers a half-pixel shift.
    seq = moving_square(length=2, velocity=(0.0, 0.0))
    frame0 = cv2.GaussianBlur(seq.frame(0), (0, 0), 2.0)
    shifted = cv2.warpAffine(frame0, np.float32([[1, 0, 0.5], [0, 1, 0]]), (160, 120),
                             borderMode=cv2.BORDER_REFLECT)
    tracker = TemplateMatchingTracker()
    tracker.init(frame0, seq.boxes[0])
    box, _ = tracker.update(shifted)
    assert box[0] - seq.boxes[0, 0] == pytest.approx(0.5, abs=0.15)
    assert box[1] - seq.boxes[0, 1] == pytest.approx(0.0, abs=0.15)


def test_static_tracker_stays_put():
    seq = moving_square(length=10)
    result = run_sequence(StaticTracker(), seq)
    np.testing.assert_array_equal(result.boxes, np.tile(seq.boxes[0], (10, 1)))


@pytest.mark.parametrize("tracker", [StaticTracker(), TemplateMatchingTracker()])
def test_baselines_validate_input(tracker):
    frame = moving_square(length=1).frame(0)
    with pytest.raises(RuntimeError, match="before init"):
        tracker.update(frame)
    with pytest.raises(ValueError, match="positive width"):
        tracker.init(frame, (10, 10, 0, 5))
    with pytest.raises(ValueError, match="4 numbers"):
        tracker.init(frame, (10, 10, 5))
    with pytest.raises(ValueError, match="uint8"):
        tracker.init(frame.astype(np.float32), (10, 10, 5, 5))


def test_make_baseline():
    assert isinstance(make_baseline("ncc", search_factor=3.0), TemplateMatchingTracker)
    with pytest.raises(ValueError, match="unknown baseline"):
        make_baseline("no_such_tracker")
    with pytest.raises(ValueError, match="search_factor"):
        TemplateMatchingTracker(search_factor=1.0)


def test_a_registered_baseline_is_built_by_name_with_the_eval_settings_it_names(monkeypatch):
    from omegaconf import OmegaConf

    from siamtrack.cli.eval import _baseline_factory
    from siamtrack.eval import baselines

    # The registry is process-wide: registered into copies, put back after the test.
    monkeypatch.setattr(baselines, "_REGISTERED", dict(baselines._REGISTERED))  # noqa: SLF001
    monkeypatch.setattr(baselines, "BASELINES", dict(baselines.BASELINES))

    @baselines.register_baseline("wide_static", settings={"factor": "wide_factor"})
    class WideStatic(StaticTracker):
        def __init__(self, factor: float = 1.0):
            super().__init__()
            self.factor = factor

    assert baselines.make_baseline("wide_static").factor == 1.0 and "wide_static" in baselines.available_baselines()
    assert baselines.baseline_settings("wide_static") == {"factor": "wide_factor"}
    make = _baseline_factory("wide_static", OmegaConf.create({"wide_factor": 3.0}))
    assert isinstance(make(), WideStatic) and make().factor == 3.0
    assert _baseline_factory("wide_static", OmegaConf.create({"wide_factor": None}))().factor == 1.0  # null: default
    with pytest.raises(ValueError, match=r"unknown baseline 'nope'; choose from \[.*'wide_static'"):
        _baseline_factory("nope", OmegaConf.create({}))


# ----------------------------------------------------------------------------- runner


class RecordingTracker:
    """Answers a fixed offset from the init box and records how it was called."""

    def __init__(self):
        self.init_args = None
        self.updates = 0

    def init(self, frame, box):
        self.init_args = (frame, np.asarray(box, float))

    def update(self, frame):
        self.updates += 1
        return self.init_args[1] + [1.0, 0.0, 0.0, 0.0], 0.25


def test_run_sequence_protocol():
    seq = moving_square(length=6)
    tracker = RecordingTracker()
    result = run_sequence(tracker, seq)
    assert tracker.init_args[0] is seq.frames[0]
    np.testing.assert_array_equal(tracker.init_args[1], seq.boxes[0])
    assert tracker.updates == 5
    np.testing.assert_array_equal(result.boxes[0], seq.boxes[0])
    np.testing.assert_array_equal(result.boxes[1:], np.tile(seq.boxes[0] + [1, 0, 0, 0], (5, 1)))
    assert np.isnan(result.scores[0]) and np.all(result.scores[1:] == 0.25)
    assert result.seconds > 0 and result.fps == pytest.approx(6 / result.seconds)


def test_run_sequence_rejects_bad_box():
    class Bad(RecordingTracker):
        def update(self, frame):
            return np.zeros(3), 0.0

    with pytest.raises(ValueError, match="frame 1.*shape"):
        run_sequence(Bad(), moving_square(length=3))


def test_run_benchmark_uses_fresh_tracker_per_sequence():
    made = []

    def factory():
        made.append(RecordingTracker())
        return made[-1]

    seqs = [moving_square(length=4, seed=s, name=f"s{s}") for s in range(3)]
    result = run_benchmark(factory, seqs, progress=False)
    assert len(made) == 3 and all(t.updates == 3 for t in made)
    assert [m.name for m in result.sequences] == ["s0", "s1", "s2"]
    assert result.aggregate.num_sequences == 3 and result.fps > 0


def test_evaluate_trackers_and_reports(tmp_path):
    seqs = [moving_square(length=20, seed=s, name=f"s{s}") for s in range(2)]
    results = evaluate_trackers({"ncc": TemplateMatchingTracker, "static": StaticTracker}, seqs,
                                progress=False)
    assert list(results) == ["ncc", "static"]
    assert results["ncc"].aggregate.auc > results["static"].aggregate.auc + 0.2
    table = format_table(results)
    assert table.splitlines()[2].startswith("ncc") and "static" in table and "P@20" in table
    path = save_json(results, tmp_path / "r.json", extra={"config": {"seed": 0}})
    data = json.loads(path.read_text())  # strict JSON: NaN scores / IoUs became null
    assert data["config"] == {"seed": 0}
    ncc = data["trackers"]["ncc"]
    assert ncc["aggregate"]["auc"] == pytest.approx(results["ncc"].aggregate.auc)
    assert len(ncc["aggregate"]["success"]) == 21 and len(ncc["aggregate"]["precision"]) == 51
    assert [s["name"] for s in ncc["sequences"]] == ["s0", "s1"] and "fps" in ncc["sequences"][0]
    for png in save_plots(results, tmp_path / "plots"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ----------------------------------------------------------------------------- OTB reader


@pytest.mark.parametrize("sep", [",", "\t", " ", ", ", "  \t"])
def test_groundtruth_separators(tmp_path, sep):
    path = tmp_path / "gt.txt"
    path.write_text(f"1{sep}2.5{sep}30{sep}40\n  5{sep}6{sep}7{sep}8  \n")
    np.testing.assert_array_equal(parse_boxes(path), [[1, 2.5, 30, 40], [5, 6, 7, 8]])


@pytest.mark.parametrize("bad", ["1,2,x,4", "1,2,3", "1,2,3,4,5"])
def test_malformed_groundtruth_names_file_and_line(tmp_path, bad):
    path = tmp_path / "groundtruth_rect.txt"
    path.write_text(f"1,2,3,4\n\n{bad}\n")
    with pytest.raises(AnnotationError, match=r"groundtruth_rect\.txt: line 3") as err:
        parse_boxes(path)
    assert str(path) in str(err.value)


def test_otb_benchmark_reader(tmp_path):
    clips = {sep_name: moving_square(length=4, seed=i, name=sep_name)
             for i, sep_name in enumerate(["b_comma", "a_tab", "c_space"])}
    for sep, clip in zip([",", "\t", " "], clips.values()):
        write_otb_sequence(tmp_path, clip, sep, blank_line=True, attributes="occlusion, fast_motion" if
                           clip.name == "a_tab" else None)
    seqs = READERS["otb"](tmp_path)
    assert [s.name for s in seqs] == ["a_tab", "b_comma", "c_space"]
    for s in seqs:
        assert s.frames is None and len(s.frame_paths) == 4  # read lazily
        np.testing.assert_array_equal(s.boxes, clips[s.name].boxes)
        assert s.frame(3).shape == (120, 160, 3)
    assert seqs[0].attributes == ("occlusion", "fast_motion") and seqs[1].attributes == ()  # <seq>/attributes.txt


def test_otb_benchmark_count_mismatch(tmp_path):
    folder = write_otb_sequence(tmp_path, moving_square(length=3), ",", blank_line=True)
    (folder / "groundtruth_rect.txt").write_text("1,2,3,4\n1,2,3,4\n")
    with pytest.raises(AnnotationError, match=r"groundtruth_rect.txt: fewer boxes \(2\) than frames \(3\)"):
        READERS["otb"](tmp_path)
    with pytest.raises(FileNotFoundError):
        READERS["otb"](tmp_path / "nowhere")


# ----------------------------------------------------------------------------- CLI + imports


def test_eval_cli_end_to_end(tmp_path):
    root = tmp_path / "otb"
    for s in range(2):
        write_otb_sequence(root, moving_square(length=12, seed=s, name=f"seq{s}"), ",\t"[s], blank_line=True)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "siamtrack.cli.eval", "bundle=null", "benchmark=otb", f"root={root}",
           "baselines=[ncc,static]", f"output={out}", f"hydra.run.dir={tmp_path / 'hydra'}", "progress=false"]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "ncc" in proc.stdout and "static" in proc.stdout and "AUC" in proc.stdout
    data = json.loads((out / "results.json").read_text())
    assert set(data["trackers"]) == {"ncc", "static"}
    assert data["config"]["benchmark"] == "otb" and data["config"]["output"] == str(out)
    assert data["trackers"]["ncc"]["aggregate"]["num_sequences"] == 2
    assert data["trackers"]["ncc"]["aggregate"]["auc"] > data["trackers"]["static"]["aggregate"]["auc"]
    assert (out / "success.png").stat().st_size > 0 and (out / "precision.png").stat().st_size > 0


def test_eval_cli_rejects_nothing_to_do(tmp_path):
    cmd = [sys.executable, "-m", "siamtrack.cli.eval", "bundle=null", "baselines=[]",
           f"hydra.run.dir={tmp_path / 'hydra'}"]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=180)
    assert proc.returncode != 0 and "nothing to evaluate" in proc.stderr


def test_eval_package_does_not_import_torch():
    code = ("import sys, siamtrack.eval, siamtrack.eval.metrics, siamtrack.eval.baselines, "
            "siamtrack.eval.runner, siamtrack.eval.report, siamtrack.cli.eval, siamtrack.data.registry, "
            "siamtrack.eval.vot, siamtrack.eval.detection, siamtrack.eval.sweep, siamtrack.eval.bundles, "
            "siamtrack.eval.got10k_interop, siamtrack.runtime; "
            "siamtrack.data.registry.READERS['synthetic'](num_sequences=1, length=2); "  # imports every reader
            "bad = [m for m in ('torch', 'torchvision') if m in sys.modules]; "
            "assert not bad, bad")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_mil_starts_on_a_box_as_tall_as_the_frame():
    # Real close-ups are cut by both frame edges; OpenCV's MIL found no positive sample there and asserted.
    frame = np.random.default_rng(0).integers(0, 255, (72, 160, 3), dtype=np.uint8)
    tracker = make_baseline("mil")
    tracker.init(frame, (40, 0, 50, 72))
    box, _ = tracker.update(frame)
    assert box.shape == (4,) and np.isfinite(box).all()
