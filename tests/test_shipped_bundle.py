"""The committed bundles (exported/siamfc_photo, training seed 0, and exported/siamfc_photo_s1, seed 1): intact,
traceable to their training run and tracker tuning, track from a clone."""

from __future__ import annotations

import json
import re
import subprocess

import cv2
import numpy as np
import pytest

from conftest import PYTHON, ROOT
from siamtrack.data.photos import PHOTO_SPLITS
from siamtrack.data.sequences import render_sequence
from siamtrack.geometry import iou_xywh
from siamtrack.runtime import load_bundle_meta, load_tracker, run_tracker

SHIPPED = ROOT / "exported" / "siamfc_photo"
#: Both training seeds of the shipped recipe (the README reports their mean).
BUNDLES = {"seed0": SHIPPED, "seed1": ROOT / "exported" / "siamfc_photo_s1"}
#: The tracker settings chosen on the validation suites (README: Shipped bundle), baked in by siamtrack-export bundle=.
TUNED = {"window_influence": 0.3, "scale_step": 1.06, "scale_penalty": 0.99, "template_rate": 0.03}
each_bundle = pytest.mark.parametrize("bundle", list(BUNDLES.values()), ids=list(BUNDLES))
#: The shipped bundles' mean IoU on the clip below is 0.62 (seed 0) and 0.60 (seed 1), the same network untrained 0.06.
MIN_MEAN_IOU = 0.5


@each_bundle
def test_bundle_is_small_and_its_hashes_match(bundle):
    meta = load_bundle_meta(bundle)  # checks every file's sha256 and the graph geometry
    assert meta.family == "siamfc" and meta.geometry.search_size == 255 and meta.precision == "fp32"
    assert sum(p.stat().st_size for b in BUNDLES.values() for p in b.iterdir()) <= 25 * 2**20


@pytest.mark.parametrize("name, seed", [("seed0", 0), ("seed1", 1)])
def test_bundle_records_how_it_was_trained_and_tuned(name, seed):
    meta = load_bundle_meta(BUNDLES[name])
    source = meta.source
    assert re.fullmatch(r"[0-9a-f]{40}", source["commit"]), "trained from a clean, committed tree"
    assert source["command"].startswith(f"siamtrack-train experiment=demo run_name={BUNDLES[name].name}")
    assert source["seed"] == seed
    # the recipe's tracker settings, then the validation-chosen ones baked in: both recorded
    assert source["retuned"] == {"tracker_before": source["config"]["model"]["tracker"], "overrides": TUNED}
    assert dict(meta.tracker) == {**source["config"]["model"]["tracker"], **TUNED}
    config = source["config"]
    assert source["step"] == config["trainer"]["max_steps"] and source["seed"] == config["seed"]
    assert source["data"] == config["data"] and source["train_seconds"] > 0
    # trained on the photo benchmark's train split only: its eval photos were never seen
    sources = config["data"]["train"]["sources"]
    assert config["data"]["images_root"] == "skimage:train" and "images" in sources
    assert not set(PHOTO_SPLITS["eval"]) & set(PHOTO_SPLITS["train"])


@each_bundle
def test_bundle_follows_a_clip(bundle):
    seq = render_sequence(seed=77, index=3, length=40)
    frames = [seq.frame(i) for i in range(len(seq))]
    run = run_tracker(load_tracker(bundle, threads=1), frames, seq.boxes[0])
    overlaps = iou_xywh(np.asarray(run.boxes[1:]), np.asarray(seq.boxes[1:]))
    assert np.isfinite(run.boxes).all() and float(np.mean(overlaps)) > MIN_MEAN_IOU


def test_track_cli_runs_the_shipped_bundle(tmp_path, subprocess_env):
    seq = render_sequence(seed=77, index=3, length=6)
    for i in range(len(seq)):
        cv2.imwrite(str(tmp_path / f"{i:05d}.jpg"), seq.frame(i))
    box = ",".join(f"{v:.1f}" for v in seq.boxes[0])
    proc = subprocess.run([PYTHON, "-m", "siamtrack.cli.track", f"bundle={SHIPPED}", f"input={tmp_path}",
                           f"box=[{box}]", f"output={tmp_path / 'out'}"], cwd=ROOT, env=subprocess_env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    boxes = np.loadtxt(tmp_path / "out" / "boxes.txt", delimiter=",")
    assert boxes.shape == (len(seq), 4) and np.allclose(boxes[0], seq.boxes[0], atol=0.06)
    assert json.loads((SHIPPED / "bundle.json").read_text())["family"] == "siamfc"
