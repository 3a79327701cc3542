"""The GOT-10k protocol against the got10k toolkit itself: ExperimentGOT10k on a tiny GOT-10k-layout folder.

The folder has absent / occluded frames (absence.label, cover.label), ground-truth and predicted boxes
partly outside the image (clipped the toolkit's way), IoUs exactly at 0.5 and 0.75 (strict ">"), and
sequences of different lengths (frames are pooled, so the pooled AO is not the mean of per-sequence AOs).
The tracker is scripted: its boxes are known and multiples of 0.25, so the toolkit's 3-decimal result
files hold them exactly.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from siamtrack.data.readers import LoadReport, load_got10k
from siamtrack.eval.baselines import StaticTracker
from siamtrack.eval.metrics import evaluate_sequence
from siamtrack.eval.runner import run_benchmark

got10k = pytest.importorskip("got10k", reason="optional GOT-10k toolkit (pip install got10k)")

WIDTH, HEIGHT = 40, 30
ABSENT = (5.0, 5.0, 10.0, 10.0)  # the box GOT-10k files still hold on an absent frame

# name -> frames: (ground truth, absence, cover, scripted prediction); IoUs after the toolkit's clipping
SEQUENCES = {
    "GOT-10k_Val_000001": [
        ((10, 8, 12, 10), 0, 8, (10, 8, 12, 10)),
        ((10, 8, 12, 10), 0, 8, (10, 8, 24, 10)),     # 120 / 240 = 0.5 exactly: not a success at 0.5
        ((30, 20, 16, 12), 0, 6, (30, 20, 10, 10)),   # gt cut to (30, 20, 10, 10): IoU 1
        ((-4, 5, 12, 10), 0, 7, (0, 5, 8, 10)),       # gt *moved* to (0, 5, 12, 10): 80 / 120
        (ABSENT, 1, 0, (100, 100, 5, 5)),             # absent: left out
        ((12, 10, 10, 10), 0, 0, (0, 0, 3, 3)),       # cover 0 (fully occluded): left out
        ((12, 10, 10, 10), 0, 4, (12, 10, 10, 7.5)),  # 75 / 100 = 0.75 exactly: not a success at 0.75
    ],
    "GOT-10k_Val_000002": [
        ((5, 5, 8, 8), 0, 8, (5, 5, 8, 8)),
        ((5, 5, 8, 8), 0, 8, (5, 5, 8, 8)),           # 1
        ((5, 5, 8, 8), 0, 8, (9, 5, 8, 8)),           # 32 / 96
        ((5, 5, 8, 8), 0, 8, (5, 5, -3, 8)),          # negative width, clipped to 0: IoU 0
        ((5, 5, 8, 8), 0, 8, (38, 5, 8, 8)),          # cut to (38, 5, 2, 8): 0
    ],
    "GOT-10k_Val_000003": [
        ((20, 15, 10, 10), 0, 8, (20, 15, 10, 10)),
        ((20, 15, 10, 10), 0, 8, (21, 15, 10, 10)),   # 90 / 110
        ((20, 15, 10, 10), 0, 8, (20, 15, 10, 10)),   # 1
        ((20, 15, 10, 10), 0, 8, (25, 20, 10, 10)),   # 25 / 175
        ((20, 15, 10, 10), 0, 8, (-10, -10, 5, 5)),   # moved to (0, 0, 5, 5): 0
        ((20, 15, 10, 10), 0, 8, (20.25, 15.5, 9.75, 9.5)),  # 92.625 / 100
    ],
}
# The counted frames' IoUs, by hand (frame 0 and the two excluded frames left out).
HAND_IOUS = [0.5, 1.0, 80 / 120, 0.75, 1.0, 32 / 96, 0.0, 0.0, 90 / 110, 1.0, 25 / 175, 0.0, 92.625 / 100]


def write_got10k(root: Path) -> Path:
    """``root/val/<seq>/`` with frames, groundtruth.txt, the three label files and meta_info.ini."""
    rng = np.random.default_rng(0)
    val = root / "val"
    for name, frames in SEQUENCES.items():
        folder = val / name
        folder.mkdir(parents=True)
        for i in range(len(frames)):
            cv2.imwrite(str(folder / f"{i + 1:08d}.jpg"), rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8))
        (folder / "groundtruth.txt").write_text("".join(",".join(f"{v:g}" for v in f[0]) + "\n" for f in frames))
        (folder / "absence.label").write_text("".join(f"{f[1]}\n" for f in frames))
        (folder / "cover.label").write_text("".join(f"{f[2]}\n" for f in frames))
        (folder / "cut_by_image.label").write_text("".join(f"{int(f[0][0] < 0 or f[0][0] + f[0][2] > WIDTH)}\n"
                                                           for f in frames))
        (folder / "meta_info.ini").write_text(
            "[METAINFO]\nurl: none\nbegin: 00:00:00\nend: 00:00:01\nanno_fps: 10Hz\nobject_class: square\n"
            f"motion_class: drift\nmajor_class: toy\nroot_class: object\nmotion_adverb: slowly\n"
            f"resolution: ({WIDTH}, {HEIGHT})\n")
    (val / "list.txt").write_text("\n".join(SEQUENCES) + "\n")
    return root


class ScriptedTracker:
    """Plays each sequence's scripted boxes; the sequence is recognised by its initial box."""

    SCRIPTS = {tuple(float(v) for v in f[0][0]): [np.array(p, float) for _, _, _, p in f]
               for f in SEQUENCES.values()}

    def init(self, frame, box) -> None:
        self.boxes = self.SCRIPTS[tuple(float(v) for v in np.round(np.asarray(box, float), 3))]
        self.t = 0

    def update(self, frame):
        self.t += 1
        return self.boxes[self.t].copy(), 1.0


@pytest.fixture(scope="module")
def toolkit(tmp_path_factory):
    """The toolkit's own run and report of the scripted and the static tracker."""
    from got10k.experiments import ExperimentGOT10k

    from siamtrack.eval.got10k_interop import got10k_tracker

    tmp = tmp_path_factory.mktemp("got10k")
    root = write_got10k(tmp / "data")
    experiment = ExperimentGOT10k(str(root), subset="val", result_dir=str(tmp / "results"),
                                  report_dir=str(tmp / "reports"))
    for name, make in (("scripted", ScriptedTracker), ("static", StaticTracker)):
        experiment.run(got10k_tracker(make, name=name))
    report = experiment.report(["scripted", "static"])
    return root, tmp / "results" / "GOT-10k", report


def test_siamtrack_got10k_protocol_equals_experiment_got10k(toolkit):
    root, _, report = toolkit
    overall = report["scripted"]["overall"]
    sequences = load_got10k(root, "val")
    result = run_benchmark(ScriptedTracker, sequences, progress=False, detection=None, got10k=True)
    got = result.got10k
    # The hand-computed IoUs, pooled: the toolkit and siamtrack both reproduce them.
    assert got.num_frames == len(HAND_IOUS) == 13 and got.num_excluded == 2
    assert got.ao == pytest.approx(np.mean(HAND_IOUS), abs=1e-12)
    assert got.sr50 == pytest.approx(np.mean(np.array(HAND_IOUS) > 0.5), abs=1e-12) == 7 / 13
    assert got.sr75 == pytest.approx(np.mean(np.array(HAND_IOUS) > 0.75), abs=1e-12) == 5 / 13
    # ... and the toolkit's numbers, to 1e-9.
    assert got.ao == pytest.approx(overall["ao"], abs=1e-9)
    assert got.sr50 == pytest.approx(overall["sr"], abs=1e-9)
    assert got.sr75 == pytest.approx(overall["succ_curve"][75], abs=1e-9)  # its curve at 0.75
    np.testing.assert_allclose(got.success, overall["succ_curve"], atol=1e-9)
    for seq in result.got10k_sequences:
        assert seq.ao == pytest.approx(report["scripted"]["seq_wise"][seq.name]["ao"], abs=1e-9)
        assert seq.sr50 == pytest.approx(report["scripted"]["seq_wise"][seq.name]["sr"], abs=1e-9)
        assert seq.image_size == (WIDTH, HEIGHT)
    # Pooling matters here: the mean of per-sequence AOs is another number, and so is the one-pass mean IoU.
    assert abs(np.mean([s.ao for s in result.got10k_sequences]) - got.ao) > 1e-3
    assert abs(result.aggregate.mean_iou - got.ao) > 0.05


def test_score_toolkit_results_reads_the_got10k_layout(toolkit):
    from siamtrack.eval.got10k_interop import read_toolkit_results, score_toolkit_results

    root, results, report = toolkit
    sequences = load_got10k(root, "val")
    for name in ("scripted", "static"):
        got, per_seq = score_toolkit_results(results / name, sequences, protocol="got10k")
        overall = report[name]["overall"]
        assert got.ao == pytest.approx(overall["ao"], abs=1e-9)
        assert got.sr50 == pytest.approx(overall["sr"], abs=1e-9)
        assert got.sr75 == pytest.approx(overall["succ_curve"][75], abs=1e-9)
        assert got.speed_fps == pytest.approx(overall["speed_fps"], rel=1e-9)  # from <seq>_time.txt
        assert [s.num_runs for s in per_seq] == [1, 1, 1]
    # The one-pass metrics read the same files (first repetition) as the boxes the tracker gave.
    ope, _ = score_toolkit_results(results / "scripted", sequences)
    boxes = read_toolkit_results(results / "scripted", sequences)
    for seq in sequences:
        np.testing.assert_array_equal(boxes[seq.name][1:], [f[3] for f in SEQUENCES[seq.name]][1:])
    direct = np.mean([evaluate_sequence(boxes[s.name], s.boxes).auc for s in sequences])
    assert ope.auc == pytest.approx(direct, abs=1e-12)


def test_repetitions_are_pooled_like_the_toolkit(toolkit, tmp_path):
    # A "stochastic" tracker's three repetitions in ExperimentGOT10k's layout, written by hand.
    from got10k.experiments import ExperimentGOT10k

    from siamtrack.eval.got10k_interop import score_toolkit_results

    root, _, _ = toolkit
    rng = np.random.default_rng(1)
    results = tmp_path / "results"
    for name, frames in SEQUENCES.items():
        folder = results / "GOT-10k" / "noisy" / name
        folder.mkdir(parents=True)
        gt = np.array([f[0] for f in frames], float)
        for r in range(1, 4):
            boxes = gt + np.round(rng.normal(0, 3, gt.shape) * 4) / 4  # quarter-pixel noise: exact in %.3f
            np.savetxt(folder / f"{name}_{r:03d}.txt", boxes, fmt="%.3f", delimiter=",")
        # one column per repetition (the toolkit's report needs the file); a NaN and a 0 it must drop
        times = rng.uniform(0.001, 0.01, (len(frames), 3))
        times[1, 0], times[2, 1] = np.nan, 0.0
        np.savetxt(folder / f"{name}_time.txt", times, fmt="%.8f", delimiter=",")
    experiment = ExperimentGOT10k(str(root), subset="val", result_dir=str(results), report_dir=str(tmp_path / "r"))
    overall = experiment.report(["noisy"])["noisy"]["overall"]
    got, per_seq = score_toolkit_results(results / "GOT-10k" / "noisy", load_got10k(root, "val"),
                                         protocol="got10k")
    assert [s.num_runs for s in per_seq] == [3, 3, 3] and got.num_frames == 3 * 13
    assert 0.1 < got.ao < 0.9
    assert got.ao == pytest.approx(overall["ao"], abs=1e-9)
    assert got.sr50 == pytest.approx(overall["sr"], abs=1e-9)
    assert got.sr75 == pytest.approx(overall["succ_curve"][75], abs=1e-9)
    assert got.speed_fps == pytest.approx(overall["speed_fps"], rel=1e-9)


def test_siamtrack_eval_benchmark_got10k(toolkit, tmp_path, capsys, caplog, monkeypatch):
    # siamtrack-eval's own config and entry function (composed in-process: a subprocess adds seconds; the
    # plots, seconds of matplotlib checked in test_eval_suite.py, are left out).
    from hydra import compose, initialize_config_dir

    import siamtrack.cli.eval as cli
    from siamtrack.cli._hydra import CONFIG_DIR

    monkeypatch.setattr(cli, "save_plots", lambda results, out: [])

    root, _, report = toolkit
    out = tmp_path / "out"
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("eval", overrides=["bundle=null", "baselines=[static]", "benchmark=got10k", f"root={root}",
                                         "split=val", "protocols=[ope]", f"output={out}", "progress=false"])
    cli._eval(cfg)
    stdout = capsys.readouterr().out
    assert "benchmark got10k: 3 sequences, 18 frames" in [r.getMessage() for r in caplog.records]  # what was read
    header = stdout.splitlines()[0].split()  # then the table, on stdout
    assert header[:9] == ["tracker", "AUC", "P@20", "NP@.2", "SR@.5", "CLE", "AO", "SR0.50", "SR0.75"]
    assert "GOT-10k protocol" in stdout
    static = json.loads((out / "results.json").read_text())["trackers"]["static"]["got10k"]["aggregate"]
    overall = report["static"]["overall"]
    assert static["ao"] == pytest.approx(overall["ao"], abs=1e-9)
    assert static["sr50"] == pytest.approx(overall["sr"], abs=1e-9)
    assert static["sr75"] == pytest.approx(overall["succ_curve"][75], abs=1e-9)
    assert "got10k_ao" in (out / "sequences.csv").read_text().splitlines()[0]


def test_absent_but_visible_frames_are_reported(tmp_path):
    root = write_got10k(tmp_path / "data")
    folder = root / "val" / "GOT-10k_Val_000002"
    (folder / "absence.label").write_text("0\n0\n1\n0\n0\n")  # absent, but cover still 8
    report = LoadReport()
    sequences = load_got10k(root, "val", report=report)
    assert report.notes == ["frames marked absent but with cover > 0, left out here while ExperimentGOT10k counts "
                            "them: GOT-10k_Val_000002 (1)"]
    assert np.isnan(sequences[1].boxes[2]).all()
