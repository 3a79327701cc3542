"""The committed bundle (exported/siamfc_mobilenetv2: SiamFC on ImageNet MobileNetV2 features, the demo recipe
trained longer): intact, traceable to its training run and pretrained weights, tracks from a clone."""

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

SHIPPED = ROOT / "exported" / "siamfc_mobilenetv2"
BUNDLES = {"seed0": SHIPPED}
each_bundle = pytest.mark.parametrize("bundle", list(BUNDLES.values()), ids=list(BUNDLES))
#: The offline ImageNet MobileNetV2 weights the backbone started from (siamtrack.assets, sha256-pinned).
MOBILENET_V2_SHA256 = "2f518e773d4402dde55f981ae3078a72ba95c3adccae1d55051a4be844d50197"
#: The shipped bundle's mean IoU on the clip below is 0.62.
MIN_MEAN_IOU = 0.5


@each_bundle
def test_bundle_is_small_and_its_hashes_match(bundle):
    meta = load_bundle_meta(bundle)  # checks every file's sha256 and the graph geometry
    assert meta.family == "siamfc_mobilenetv2" and meta.geometry.search_size == 255 and meta.precision == "fp32"
    assert sum(p.stat().st_size for b in BUNDLES.values() for p in b.iterdir()) <= 25 * 2**20


@pytest.mark.parametrize("name, seed", [("seed0", 0)])
def test_bundle_records_how_it_was_trained_and_tuned(name, seed):
    meta = load_bundle_meta(BUNDLES[name])
    source = meta.source
    assert re.fullmatch(r"[0-9a-f]{40}", source["commit"]), "trained from a clean, committed tree"
    assert source["command"].startswith(f"siamtrack-train experiment=demo run_name={BUNDLES[name].name}")
    assert source["seed"] == seed
    # the recipe's tracker settings as trained (relative paths only: the bundle moves with the checkout)
    assert dict(meta.tracker) == source["config"]["model"]["tracker"] and "retuned" not in source
    assert not source["checkpoint"].startswith("/")
    # the backbone started from the pinned offline ImageNet weights, recorded by name and hash
    backbone = source["pretrained"]["model.backbone"]
    assert backbone["source"] == "mobilenet_v2" and backbone["sha256"] == MOBILENET_V2_SHA256
    assert backbone["initialised"] == 0, "every backbone tensor came from the weights file"
    config = source["config"]
    assert source["step"] == config["trainer"]["max_steps"] and source["seed"] == config["seed"]
    assert source["data"] == config["data"] and source["train_seconds"] > 0
    # trained on the photo benchmark's train split only: its eval photos were never seen
    sources = config["data"]["train"]["sources"]
    assert config["data"]["images_root"] == "skimage:train" and "images" in sources
    # the real-video clips are for validation and evaluation only
    assert not any("realvideo" in json.dumps(value) for value in sources.values())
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
    assert json.loads((SHIPPED / "bundle.json").read_text())["family"] == "siamfc_mobilenetv2"
