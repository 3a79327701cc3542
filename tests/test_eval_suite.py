"""The evaluation suite end to end: OpenCV baselines, bundle overrides, reports, CLI, Hydra sweeps."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from siamtrack.data.sequence import Sequence
from siamtrack.eval.baselines import OpenCVTracker, StaticTracker, TemplateMatchingTracker, available_opencv_trackers
from siamtrack.eval.bundles import BundleTrackerFactory, apply_tracker_overrides
from siamtrack.eval.metrics import iou_xywh
from siamtrack.eval.report import format_table, save_csv, save_json, save_plots
from siamtrack.eval.runner import evaluate_trackers, run_sequence
from siamtrack.eval.sweep import format_summary, metric_value, summarize_sweep
from siamtrack.eval.vot import VotSettings
from test_eval import moving_square
from test_runtime_bundle import make_square_clip, make_toy_bundle
from tiny_datasets import write_got10k, write_lasot, write_otb_sequence, write_vid, write_vot

REPO = Path(__file__).resolve().parents[1]


def square_sequence(name: str, n: int = 12, step=(5.0, 3.0), attributes=()) -> Sequence:
    """A flat bright square on black: what the toy bundle tracks (NCC cannot: no texture)."""
    frames, boxes = make_square_clip(n=n, step=step)
    return Sequence(name=name, boxes=boxes, frames=frames, attributes=tuple(attributes))


def textured_sequence(name: str, n: int = 12, velocity=(2.5, 1.5), seed: int = 0, attributes=()) -> Sequence:
    """A textured square over clutter: what NCC and OpenCV trackers track."""
    seq = moving_square(length=n, velocity=velocity, seed=seed, name=name)
    seq.attributes = tuple(attributes)
    return seq


@pytest.fixture(scope="module")
def toy_bundle(tmp_path_factory) -> Path:
    return make_toy_bundle(tmp_path_factory.mktemp("bundle") / "toy")


# ----------------------------------------------------------------------------- OpenCV baselines


def test_opencv_availability_is_detected():
    names = available_opencv_trackers()
    assert set(names) <= {"mil", "kcf", "csrt", "mosse", "boosting", "medianflow", "tld"}
    missing = sorted({"kcf", "csrt", "mil"} - set(names))
    for name in missing:  # asking for one this build lacks says so and lists what exists
        with pytest.raises(ValueError, match="available here"):
            OpenCVTracker(name)


@pytest.mark.skipif("mil" not in available_opencv_trackers(), reason="this OpenCV build has no TrackerMIL")
def test_opencv_mil_tracks_a_square():
    seq = textured_sequence("sq", n=12)
    result = run_sequence(OpenCVTracker("mil"), seq)
    assert np.mean(iou_xywh(result.boxes, seq.boxes) > 0.5) >= 0.8
    assert set(np.unique(result.scores[1:])) <= {0.0, 1.0}


@pytest.mark.skipif("mil" not in available_opencv_trackers(), reason="this OpenCV build has no TrackerMIL")
def test_opencv_mil_is_reproducible_for_a_seed():
    """MIL draws samples from OpenCV's RNG and Haar features from libc rand(): seeded at init, same boxes."""
    pytest.importorskip("skimage")
    from siamtrack.data.sequences import photo_benchmark

    seq = photo_benchmark(split="eval", seed=0, num_sequences=1, length=25)[0]
    first = run_sequence(OpenCVTracker("mil", seed=0), seq).boxes
    other = run_sequence(OpenCVTracker("mil", seed=1), seq).boxes  # moves both random states on
    again = run_sequence(OpenCVTracker("mil", seed=0), seq).boxes
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)  # the seed is what chooses the draw


def test_trackers_run_in_parallel_give_the_boxes_they_give_one_at_a_time(toy_bundle):
    """workers=3: the bundle, NCC and a seeded MIL each in a thread; same boxes, same order, errors surface."""
    pytest.importorskip("skimage")
    import functools

    from siamtrack.data.sequences import photo_benchmark

    seqs = photo_benchmark(split="eval", seed=0, num_sequences=2, length=20)
    trackers = {"bundle": BundleTrackerFactory(toy_bundle, {}), "ncc": TemplateMatchingTracker,
                "mil": functools.partial(OpenCVTracker, "mil")}
    one = evaluate_trackers(trackers, seqs, progress=False, detection=None)
    many = evaluate_trackers(trackers, seqs, progress=False, detection=None, workers=3)
    assert list(many) == list(trackers)
    for name in trackers:
        for a, b in zip(one[name].runs, many[name].runs, strict=True):
            np.testing.assert_array_equal(a.boxes, b.boxes)

    def broken():
        raise RuntimeError("tracker factory failed")

    with pytest.raises(RuntimeError, match="tracker factory failed"):
        evaluate_trackers({"ncc": TemplateMatchingTracker, "broken": broken}, seqs, progress=False, workers=2)
    with pytest.raises(ValueError, match=r"workers=0 must be a positive integer"):
        evaluate_trackers(trackers, seqs, workers=0)


# ----------------------------------------------------------------------------- bundle overrides


def test_apply_tracker_overrides(toy_bundle):
    from siamtrack.runtime import load_bundle_meta

    meta = load_bundle_meta(toy_bundle)
    new = apply_tracker_overrides(meta, {"window_influence": 0.4, "scale_lr": None})
    assert new.tracker["window_influence"] == 0.4 and meta.tracker["window_influence"] == 0.176
    assert new.tracker["scale_lr"] == meta.tracker["scale_lr"]     # None keeps the bundle's value
    with pytest.raises(ValueError, match=r"\['penalty_k'\].*window_influence"):
        apply_tracker_overrides(meta, {"penalty_k": 0.1})
    assert apply_tracker_overrides(meta, {"subpixel": True}, allow_new_keys=True).tracker["subpixel"]


def test_bundle_factory_builds_overridden_trackers(toy_bundle):
    factory = BundleTrackerFactory(toy_bundle, {"window_influence": 0.9}, threads=1)
    tracker = factory()
    assert tracker.params.window_influence == 0.9
    assert factory() is not tracker and factory().backend is tracker.backend   # fresh state, shared sessions
    info = factory.info()
    assert info["kind"] == "bundle" and info["tracker_overrides"] == {"window_influence": 0.9}
    # The override really changes tracking: a heavy cosine window makes it lag behind the square.
    seq = square_sequence("sq", n=6)
    default = BundleTrackerFactory(toy_bundle, threads=1)
    iou_default = np.mean(iou_xywh(run_sequence(default(), seq).boxes, seq.boxes))
    iou_heavy = np.mean(iou_xywh(run_sequence(factory(), seq).boxes, seq.boxes))
    assert iou_default > 0.8 > iou_heavy + 0.2


# ----------------------------------------------------------------------------- reports


@pytest.fixture(scope="module")
def results():
    seqs = [textured_sequence("a", attributes=("fast_motion",)),
            textured_sequence("b", velocity=(3.0, 2.0), seed=1, attributes=("fast_motion", "clutter")),
            textured_sequence("c", velocity=(1.0, 0.0), seed=2)]
    return evaluate_trackers({"ncc": TemplateMatchingTracker, "static": StaticTracker}, seqs, progress=False,
                             vot=VotSettings(eao_range=(2, 12)),
                             info={"ncc": {"kind": "baseline"}, "static": {"kind": "baseline"}})


def test_table_has_every_protocol(results):
    table = format_table(results)
    header = table.splitlines()[0].split()
    assert header == ["tracker", "AUC", "P@20", "NP@.2", "SR@.5", "CLE", "EAO", "Acc", "Fail", "F/100", "F1",
                      "F1max", "FPS"]
    assert table.splitlines()[2].startswith("ncc") and "EAO over lengths 2-12" in table
    assert results["static"].vot.aggregate.failures > results["ncc"].vot.aggregate.failures == 0
    assert set(results["ncc"].attributes) == {"all", "clutter", "fast_motion"}
    assert results["ncc"].attributes["fast_motion"].num_sequences == 2


def test_json_csv_and_plots(results, tmp_path):
    data = json.loads(save_json(results, tmp_path / "r.json").read_text())
    ncc = data["trackers"]["ncc"]
    assert ncc["info"] == {"kind": "baseline"}
    assert set(ncc) >= {"aggregate", "attributes", "sequences", "detection", "vot"}
    assert ncc["vot"]["aggregate"]["eao_range"] == [2, 12] and len(ncc["vot"]["aggregate"]["eao_curve"]) == 12
    assert ncc["vot"]["sequences"][0]["states"][0] == 1
    assert ncc["detection"]["confusion"] and ncc["attributes"]["clutter"]["num_sequences"] == 1
    assert len(ncc["aggregate"]["norm_precision"]) == 51

    paths = {p.name: p for p in save_csv(results, tmp_path)}
    assert set(paths) == {"summary.csv", "sequences.csv", "attributes.csv", "curves.csv"}
    rows = list(csv.DictReader(paths["summary.csv"].open()))
    assert [r["tracker"] for r in rows] == ["ncc", "static"]
    assert float(rows[0]["AUC"]) == pytest.approx(results["ncc"].aggregate.auc)
    curves = list(csv.DictReader(paths["curves.csv"].open()))
    assert {r["curve"] for r in curves} >= {"success", "precision", "norm_precision", "expected_overlap",
                                            "pr_precision", "pr_recall"}
    assert len(list(csv.DictReader(paths["attributes.csv"].open()))) == 2 * 3

    names = [p.name for p in save_plots(results, tmp_path / "plots")]
    assert names == ["success.png", "precision.png", "norm_precision.png", "attributes.png", "eao.png", "pr.png"]
    for name in names:
        assert (tmp_path / "plots" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ----------------------------------------------------------------------------- sweep summary


def fake_job(folder: Path, overrides: list[str], auc: float, cle: float, kind: str = "bundle") -> None:
    folder.mkdir(parents=True)
    trackers = {"toy": {"info": {"kind": kind, "tracker_overrides": {}}, "fps": 10.0,
                        "aggregate": {"auc": auc, "cle": cle}},
                "ncc": {"info": {"kind": "baseline"}, "fps": 99.0, "aggregate": {"auc": 0.99, "cle": 0.1}}}
    (folder / "results.json").write_text(json.dumps({"trackers": trackers, "overrides": overrides}))


def test_summarize_sweep(tmp_path):
    fake_job(tmp_path / "0", ["bundle=b", "tracker.window_influence=0.1"], auc=0.5, cle=9.0)
    fake_job(tmp_path / "1", ["bundle=b", "tracker.window_influence=0.3"], auc=0.6, cle=12.0)
    (tmp_path / "2").mkdir()
    (tmp_path / "2" / "results.json").write_text("{truncated")           # a crashed job
    summary = summarize_sweep(tmp_path, metric="auc")
    # baselines are not ranked; the setting is what differs between jobs
    assert [(r["job"], r["setting"]) for r in summary["rows"]] == [("1", "tracker.window_influence=0.3"),
                                                                   ("0", "tracker.window_influence=0.1")]
    assert summary["best"]["value"] == 0.6 and len(summary["skipped"]) == 1
    assert summarize_sweep(tmp_path, metric="cle", write=False)["best"]["job"] == "0"   # lower is better
    assert json.loads((tmp_path / "sweep_summary.json").read_text())["best"]["job"] == "1"
    assert "best: tracker.window_influence=0.3" in format_summary(summary)
    assert metric_value({"aggregate": {"auc": None}}, "auc") is None
    with pytest.raises(ValueError, match="unknown sweep metric"):
        summarize_sweep(tmp_path, metric="nope")
    with pytest.raises(FileNotFoundError):
        summarize_sweep(tmp_path / "empty")


# ----------------------------------------------------------------------------- CLI


def run_cli(args: list[str], cwd: Path, env: dict) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "siamtrack.cli.eval", *args, "progress=false", "threads=1"]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=240, env=env)


def test_cli_bundles_baselines_vot_attributes(tmp_path, toy_bundle, subprocess_env):
    root = tmp_path / "otb"
    write_otb_sequence(root, textured_sequence("s0", n=10), suffix=".png", attributes="fast_motion, occlusion")
    write_otb_sequence(root, textured_sequence("s1", n=10, seed=1), suffix=".png")
    attrs = tmp_path / "attrs.txt"
    attrs.write_text("s1: clutter\nghost: occlusion  # not in the benchmark\n")
    out = tmp_path / "out"
    proc = run_cli([f"bundle=[{toy_bundle},{toy_bundle}]", "name=[toy_a,toy_b]", "tracker.window_influence=0.3",
                    "baselines=[ncc,static,opencv]", "benchmark=otb", f"root={root}", f"attributes={attrs}",
                    "vot.eao_range=[2,10]", "workers=3", f"output={out}", f"hydra.run.dir={tmp_path / 'h'}"],
                   tmp_path, subprocess_env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # unknown names in the attributes file: a logged warning, on the console and in Hydra's eval.log
    assert "warning: " in proc.stdout and "ghost" in proc.stdout and "ghost" in (tmp_path / "h/eval.log").read_text()
    for col in ("AUC", "NP@.2", "EAO", "F1max"):
        assert col in proc.stdout
    data = json.loads((out / "results.json").read_text())
    trackers = data["trackers"]
    assert list(trackers)[:4] == ["toy_a", "toy_b", "ncc", "static"]
    assert set(list(trackers)[4:]) == set(available_opencv_trackers())
    toy = trackers["toy_a"]
    assert toy["info"]["tracker"]["window_influence"] == 0.3 and toy["info"]["kind"] == "bundle"
    assert set(toy["attributes"]) == {"all", "clutter", "fast_motion", "occlusion"}
    assert toy["vot"]["aggregate"]["eao_range"] == [2, 10]
    assert "tracker.window_influence=0.3" in data["overrides"]
    for name in ("summary.csv", "curves.csv", "success.png", "eao.png", "pr.png", "attributes.png"):
        assert (out / name).stat().st_size > 0, name


def test_cli_rejects_bad_overrides(tmp_path, toy_bundle, subprocess_env):
    proc = run_cli([f"bundle={toy_bundle}", "tracker.penalty_k=0.1", f"hydra.run.dir={tmp_path / 'h'}"],
                   tmp_path, subprocess_env)
    assert proc.returncode != 0 and "penalty_k" in proc.stderr
    proc = run_cli(["bundle=null", "tracker.window_influence=0.2", f"hydra.run.dir={tmp_path / 'h2'}"],
                   tmp_path, subprocess_env)
    assert proc.returncode != 0 and "no bundle" in proc.stderr
    proc = run_cli([f"bundle={toy_bundle}", "workers=0", f"hydra.run.dir={tmp_path / 'h3'}"], tmp_path, subprocess_env)
    assert proc.returncode != 0 and "workers=0 must be a positive integer" in proc.stderr


def test_cli_multirun_sweep_summary(tmp_path, toy_bundle, subprocess_env):
    root = tmp_path / "otb"
    write_otb_sequence(root, square_sequence("s0", n=8), suffix=".png")
    sweep = tmp_path / "sweep"
    proc = run_cli(["-m", f"bundle={toy_bundle}", "baselines=[]", "benchmark=otb", f"root={root}",
                    "protocols=[ope]", "tracker.window_influence=0.0,1.0", f"hydra.sweep.dir={sweep}"],
                   tmp_path, subprocess_env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (sweep / "0" / "results.json").is_file() and (sweep / "1" / "results.json").is_file()
    summary = json.loads((sweep / "sweep_summary.json").read_text())
    assert summary["metric"] == "auc" and len(summary["rows"]) == 2
    assert {r["setting"] for r in summary["rows"]} == {"tracker.window_influence=0.0",
                                                       "tracker.window_influence=1.0"}
    assert summary["best"]["tracker_overrides"]["window_influence"] in (0.0, 1.0)
    assert "best: tracker.window_influence=" in proc.stdout
    assert (sweep / "sweep_summary.csv").is_file()


def test_load_attributes_formats(tmp_path):
    from siamtrack.data.readers import apply_attributes, load_attributes

    text = tmp_path / "a.txt"
    text.write_text("# name then tags\nBasketball occlusion\tfast_motion\nBiker: scale_variation, clutter\nBolt\n")
    assert load_attributes(text) == {"Basketball": ("occlusion", "fast_motion"),
                                     "Biker": ("scale_variation", "clutter"), "Bolt": ()}
    js = tmp_path / "a.json"
    js.write_text('{"Basketball": ["occlusion"], "Biker": "clutter, fast_motion"}')
    attrs = load_attributes(js)
    assert attrs == {"Basketball": ("occlusion",), "Biker": ("clutter", "fast_motion")}
    seqs = [textured_sequence("Basketball", n=2), textured_sequence("Other", n=2, attributes=("x",))]
    assert apply_attributes(seqs, attrs) == ["Biker"]
    assert seqs[0].attributes == ("occlusion",) and seqs[1].attributes == ("x",)


@pytest.mark.parametrize("benchmark, write, names", [  # split=null: the reader's evaluation split
    ("got10k", lambda root: write_got10k(root, "val", n=2, length=8), ["GOT-10k_Val_000001", "GOT-10k_Val_000002"]),
    ("lasot", write_lasot, ["cat-2"]),  # LaSOT's evaluation split: test (testing_set.txt)
    ("vot", write_vot, ["ball", "car"]),
    ("vid", lambda root: write_vid(root, split="val"),
     ["ILSVRC2015_VID_val_0000/ILSVRC2015_val_00000000/0", "ILSVRC2015_VID_val_0000/ILSVRC2015_val_00000000/3"]),
])
def test_eval_cli_reads_every_training_layout(benchmark, write, names, tmp_path, toy_bundle, caplog, monkeypatch):
    # siamtrack-eval's own config and entry function, composed in-process (a subprocess adds seconds); the
    # plots (seconds of matplotlib, checked by the tests above) are left out.
    from hydra import compose, initialize_config_dir

    import siamtrack.cli.eval as cli
    from siamtrack.cli._hydra import CONFIG_DIR

    monkeypatch.setattr(cli, "save_plots", lambda results, out: [])

    root, out = tmp_path / benchmark, tmp_path / "out"
    write(root)
    overrides = [f"bundle={toy_bundle}", "name=toy", "baselines=[static]", f"benchmark={benchmark}", f"root={root}",
                 "vot.eao_range=[2,8]", f"output={out}", "progress=false", "threads=1"]
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("eval", overrides=overrides)
    cli._eval(cfg)
    logged = caplog.text  # what was read, as the app's console and eval.log show it
    assert f"benchmark {benchmark}: {len(names)} sequences" in logged
    # VID's track 3 appears in frame 2: it is evaluated from there
    assert ("1 sequence(s) whose target appears after frame 0 start at its first box" in logged) == (benchmark == "vid")
    trackers = json.loads((out / "results.json").read_text())["trackers"]
    assert list(trackers) == ["toy", "static"]
    assert [s["name"] for s in trackers["toy"]["sequences"]] == names
    assert trackers["toy"]["vot"]["aggregate"]["eao_range"] == [2, 8]  # default protocols: ope + vot
    assert ("got10k" in trackers["toy"]) == (benchmark == "got10k")  # benchmark=got10k implies its protocol
