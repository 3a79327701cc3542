"""GOT-10k toolkit interop: our wrapper runs inside the official toolkit, and our AUC equals its score."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from siamtrack.data.sequence import Sequence
from siamtrack.eval.baselines import TemplateMatchingTracker
from siamtrack.data.readers import load_otb
from siamtrack.eval.runner import run_sequence
from tiny_datasets import write_otb_sequence

REPO = Path(__file__).resolve().parents[1]


def textured_clip(name: str, seed: int, length: int = 15) -> Sequence:
    """A random-texture square drifting (sub-pixel) over clutter, with sensor noise."""
    rng = np.random.default_rng(seed)
    background = rng.integers(40, 160, (96, 128, 3), dtype=np.uint8)
    texture = rng.integers(0, 256, (20, 20, 3), dtype=np.uint8)
    frames, boxes = [], []
    for t in range(length):
        x, y = 12 + 2.6 * t, 10 + 1.7 * t
        frame = background.astype(np.float64)
        xi, yi = int(round(x)), int(round(y))
        frame[yi:yi + 20, xi:xi + 20] = texture
        frame += rng.normal(0, 5, frame.shape)
        frames.append(np.clip(frame, 0, 255).astype(np.uint8))
        # a slightly loose, fractional annotation so IoUs are not all 1
        boxes.append((x - 0.3, y + 0.2, 20.5, 19.5))
    return Sequence(name=name, boxes=np.array(boxes), frames=frames)


def test_pil_to_bgr():
    from PIL import Image

    from siamtrack.eval.got10k_interop import pil_to_bgr

    rgb = np.zeros((2, 3, 3), np.uint8)
    rgb[..., 0] = 200  # red
    bgr = pil_to_bgr(Image.fromarray(rgb))
    assert bgr.flags.c_contiguous and bgr[0, 0].tolist() == [0, 0, 200]
    assert pil_to_bgr(Image.fromarray(rgb[..., 0])).shape == (2, 3, 3)  # greyscale is converted


def test_toolkit_runs_wrapper_and_agrees_on_auc(tmp_path):
    pytest.importorskip("got10k", reason="optional GOT-10k toolkit (pip install got10k six)")
    from got10k.trackers import Tracker as ToolkitTracker

    from siamtrack.eval.got10k_interop import got10k_tracker, offline_otb_experiment, score_toolkit_results

    root = tmp_path / "otb"
    for clip in (textured_clip("Basketball", 0), textured_clip("Biker", 1)):  # the toolkit knows only official names
        write_otb_sequence(root, clip, fmt="{:.2f}")
    wrapper = got10k_tracker(TemplateMatchingTracker, name="ncc")
    assert isinstance(wrapper, ToolkitTracker) and wrapper.is_deterministic

    experiment = offline_otb_experiment(root, 2015, result_dir=tmp_path / "results",
                                        report_dir=tmp_path / "reports")
    assert experiment.dataset.seq_names == ["Basketball", "Biker"]
    experiment.run(wrapper)
    performance = experiment.report(["ncc"])["ncc"]["overall"]
    assert -1.0 <= wrapper.last_score <= 1.0

    sequences = load_otb(root)
    ours, per_seq = score_toolkit_results(tmp_path / "results" / "OTB2015" / "ncc", sequences)
    assert 0.3 < ours.auc < 0.99  # a non-trivial run, so the comparison means something
    assert ours.auc == pytest.approx(performance["success_score"], abs=1e-9)
    assert ours.precision20 == pytest.approx(performance["precision_score"], abs=1e-9)
    assert ours.success_rate == pytest.approx(performance["success_rate"], abs=1e-9)
    np.testing.assert_allclose(ours.success, performance["success_curve"], atol=1e-9)
    np.testing.assert_allclose(ours.precision, performance["precision_curve"], atol=1e-9)

    # The toolkit fed the wrapper PIL RGB frames; converted back to BGR they give the same boxes
    # as our own runner on cv2-decoded frames (results are recorded with 3 decimals).
    for seq, m in zip(sequences, per_seq):
        direct = run_sequence(TemplateMatchingTracker(), seq)
        recorded = np.loadtxt(tmp_path / "results" / "OTB2015" / "ncc" / f"{seq.name}.txt", delimiter=",")
        np.testing.assert_allclose(recorded[1:], direct.boxes[1:], atol=2e-3)


def test_interop_module_imports_without_got10k():
    # got10k must stay optional: importing the module (and using pil_to_bgr) must not need it.
    code = ("import sys; sys.modules['got10k'] = None\n"
            "import siamtrack.eval.got10k_interop as g\n"
            "try:\n    g.got10k_tracker(object)\nexcept ImportError as e:\n    assert 'pip install got10k' in str(e)\n"
            "else:\n    raise SystemExit('no ImportError')\n"
            "assert 'torch' not in sys.modules")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr


def write_vot_layout(root: Path, length: int = 30) -> list[Sequence]:
    """got10k's VOT layout (list.txt, <seq>/*.jpg, groundtruth.txt): a box drifting 0.5 / 1 px per frame."""
    rng = np.random.default_rng(0)
    clips = []
    for k, name in enumerate(["drift_a", "drift_b"]):
        (root / name).mkdir(parents=True)
        frames = [rng.integers(0, 256, (24, 40, 3), dtype=np.uint8) for _ in range(length)]
        boxes = np.array([(2 + (k + 1) * t / 2, 6, 8, 8) for t in range(length)], float)
        for t, frame in enumerate(frames):
            cv2.imwrite(str(root / name / f"{t + 1:08d}.jpg"), frame)
        np.savetxt(root / name / "groundtruth.txt", boxes, fmt="%g", delimiter=",")
        clips.append(Sequence(name=name, boxes=boxes, frames=frames))
    (root / "list.txt").write_text("drift_a\ndrift_b\n")
    return clips


def test_experiment_vot_runs_inside_the_numpy2_shim(tmp_path):
    pytest.importorskip("got10k", reason="optional GOT-10k toolkit (pip install got10k six)")
    from got10k.experiments import ExperimentVOT

    from siamtrack.eval.baselines import StaticTracker
    from siamtrack.eval.got10k_interop import got10k_tracker, toolkit_numpy2_shim
    from siamtrack.eval.vot import run_vot_sequence

    clips = write_vot_layout(tmp_path / "vot")

    def experiment(results: str):
        return ExperimentVOT(str(tmp_path / "vot"), version=2018, experiments="supervised",
                             result_dir=str(tmp_path / results), report_dir=str(tmp_path / "reports"))

    # As shipped, the toolkit fails under numpy 2 once the static box loses the drifting target.
    if np.lib.NumpyVersion(np.__version__) >= "2.0.0":
        with pytest.raises(AttributeError, match="NaN"):
            experiment("plain").run(got10k_tracker(StaticTracker, name="static"))
    with toolkit_numpy2_shim():
        vot = experiment("shimmed")
        vot.run(got10k_tracker(StaticTracker, name="static"))
        performance = vot.report(["static"])["static"]
    assert "NaN" not in np.__dict__ or np.lib.NumpyVersion(np.__version__) < "2.0.0"  # the alias is undone
    assert ExperimentVOT._calc_iou.__module__ == "got10k.experiments.vot"
    # Its robustness (failures, weighted by its tags: here every frame is "empty") equals our failure count.
    ours = sum(int(run_vot_sequence(StaticTracker(), c).failure_frames.size) for c in clips)
    assert ours >= 3 and performance["robustness"] == pytest.approx(ours)  # a: frame 16; b: 8 and 21
    assert 0 < performance["accuracy"] <= 1
