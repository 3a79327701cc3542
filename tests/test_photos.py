"""Photo libraries, the packaged split, photo looks and the photo benchmark (numpy side, no torch)."""

from __future__ import annotations

import pickle
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from siamtrack.data.photo_appearance import PhotoSource, recolour, salient_mask
from siamtrack.data.photos import PHOTO_SPLITS, PhotoLibrary, benchmark_record, list_images, packaged_photos
from siamtrack.data.sequence import FrameReadError
from siamtrack.data.sequences import ATTRIBUTES_V2, photo_benchmark, render_sequence

RED, GREEN = (0, 0, 255), (0, 255, 0)  # BGR


def solid(path: Path, colour, size=(96, 128)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), np.full((*size, 3), colour, np.uint8))
    return path


def noisy(path: Path, size=(90, 120), seed=0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = cv2.GaussianBlur(np.random.default_rng(seed).integers(0, 256, (*size, 3), dtype=np.uint8), (0, 0), 2)
    assert cv2.imwrite(str(path), img)
    return path


def test_folder_listing_is_recursive_natural_sorted_and_case_blind(tmp_path):
    for rel in ("img10.jpg", "img2.PNG", "sub/a.bmp", "sub/deeper/b.JpEg", "notes.txt", "img1.gif"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(b"x")
    assert list_images(tmp_path) == ["img2.PNG", "img10.jpg", "sub/a.bmp", "sub/deeper/b.JpEg"]
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "readme.txt").write_text("no photos here")
    with pytest.raises(ValueError, match=f"no image files .* in {re.escape(str(empty))}"):
        PhotoLibrary(empty)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        list_images(tmp_path / "nowhere")


def test_broken_files_are_skipped_and_named_or_fail_in_strict_mode(tmp_path):
    good = noisy(tmp_path / "good.jpg")
    data = good.read_bytes()
    (tmp_path / "cut.jpg").write_bytes(data[: len(data) // 2])  # a download cut short
    (tmp_path / "junk.png").write_bytes(b"not an image at all")
    lib = PhotoLibrary(tmp_path)
    assert lib.names == ["good.jpg"]
    assert sorted(Path(p).name for p, _ in lib.skipped) == ["cut.jpg", "junk.png"]
    assert "skipped 2 unreadable" in lib.summary and "cut.jpg" in lib.summary and "junk.png" in lib.summary
    with pytest.raises(FrameReadError, match="cut.jpg"):
        PhotoLibrary(tmp_path, strict=True)
    good.unlink()
    with pytest.raises(ValueError, match=f"no readable photo in {tmp_path}"):
        PhotoLibrary(tmp_path)


def test_big_photos_are_downscaled_once_and_workers_decode_the_same_pixels(tmp_path):
    noisy(tmp_path / "big.jpg", size=(300, 420))  # a JPEG 4x the kept size: decoded at 1/4 DCT scale
    noisy(tmp_path / "big.png", size=(300, 420), seed=1)
    lib = PhotoLibrary(tmp_path, max_side=100)
    assert [lib.image(i).shape for i in range(2)] == [(71, 100, 3)] * 2
    assert not lib.image(0).flags.writeable  # shared by every pair: must not be pasted onto
    clone = pickle.loads(pickle.dumps(lib))  # what a spawned DataLoader worker gets: no decoded photos
    assert not clone._cache
    for i in range(2):
        assert np.array_equal(clone.image(i), lib.image(i))
        assert np.array_equal(clone.window(i, 5, 7, 80, 60, (20, 15)), lib.window(i, 5, 7, 80, 60, (20, 15)))
    # a window reduced through the pyramid stays close to a direct INTER_AREA reduction
    direct = cv2.resize(lib.image(0)[7:67, 5:85], (20, 15), interpolation=cv2.INTER_AREA).astype(float)
    assert np.abs(lib.window(0, 5, 7, 80, 60, (20, 15)) - direct).mean() < 6


def test_packaged_splits_are_disjoint_complete_and_keep_the_stereo_pair_together():
    names = [n for split in PHOTO_SPLITS.values() for n in split]
    assert len(names) == len(set(names)), "a photo is in two splits"
    assert {"motorcycle_left", "motorcycle_right"} <= set(PHOTO_SPLITS["val"])
    assert set(PHOTO_SPLITS["eval"]) == {"coffee", "rocket", "chelsea", "camera", "coins", "gravel"}
    for split in PHOTO_SPLITS:
        assert [p.stem for p in packaged_photos(split)] == list(PHOTO_SPLITS[split])
    with pytest.raises(ValueError, match="unknown photo split"):
        packaged_photos("test")


def test_salient_region_is_found_and_refused_when_nothing_stands_out():
    rng = np.random.default_rng(0)
    img = np.clip(rng.normal(60, 8, (80, 100, 3)), 0, 255).astype(np.uint8)
    disc = np.zeros((80, 100), np.uint8)
    cv2.circle(disc, (50, 40), 22, 255, -1)
    img[disc > 0] = (40, 200, 230)
    mask = salient_mask(img)
    assert mask is not None
    inter, union = np.count_nonzero((mask > 0) & (disc > 0)), np.count_nonzero((mask > 0) | (disc > 0))
    assert inter / union > 0.9
    assert salient_mask(np.full((80, 100, 3), 120, np.uint8)) is None


def test_recoloured_copies_are_clearly_another_colour():
    rgb = np.zeros((20, 20, 3), np.uint8)
    rgb[:] = (30, 80, 200)
    base = cv2.cvtColor(rgb, cv2.COLOR_BGR2HSV)[0, 0].astype(int)
    for seed in range(5):
        hsv = cv2.cvtColor(recolour(rgb, np.random.default_rng(seed)), cv2.COLOR_BGR2HSV)[0, 0].astype(int)
        turn = abs(hsv[0] - base[0])
        assert min(turn, 180 - turn) >= 14  # hue turned by at least 28 degrees (OpenCV hue: 2-degree steps)
        assert abs(hsv[2] - base[2]) >= 40  # and brightness by a factor of at least 1.28 (clipped at 255)


def test_photo_benchmark_cuts_only_the_eval_photos_and_tags_like_version_2():
    clips = photo_benchmark("eval", seed=0, num_sequences=3, length=4)
    assert [c.name for c in clips] == ["photos_eval_0_000", "photos_eval_0_001", "photos_eval_0_002"]
    for clip in clips:
        assert clip.meta["photos"] and set(clip.meta["photos"]) <= set(PHOTO_SPLITS["eval"])
        assert clip.meta["target"] in PHOTO_SPLITS["eval"] and clip.meta["background"] in PHOTO_SPLITS["eval"]
        assert clip.meta["target"] != clip.meta["background"]
        assert set(clip.attributes) <= set(ATTRIBUTES_V2) and len(clip) == 4
    again = photo_benchmark("eval", seed=0, num_sequences=1, length=4)[0]
    assert all(np.array_equal(a, b) for a, b in zip(again.frames, clips[0].frames))
    # its own stream: the same seed draws another program than the synthetic v2 clips
    synthetic = [render_sequence(0, i, 4, version=2) for i in range(3)]
    assert [s.boxes[0].tolist() for s in synthetic] != [c.boxes[0].tolist() for c in clips]
    record = benchmark_record(clips, "eval")
    assert set(record["used"]) <= set(PHOTO_SPLITS["eval"]) and set(record["photos"]) == set(PHOTO_SPLITS["eval"])
    assert all(len(d) == 12 for d in record["photos"].values()) and set(record["clips"]) == {c.name for c in clips}


def test_photo_clip_ground_truth_is_the_pasted_object(tmp_path):
    # A red photo and a green one: the target is a piece of one pasted on a window of the other (the clutter
    # is cut from the background's photo, so it is invisible); every pixel nearer the target's colour is the
    # target's, and its box must be the ground truth.
    solid(tmp_path / "red.png", RED)
    solid(tmp_path / "green.png", GREEN)
    source = PhotoSource(PhotoLibrary(tmp_path, strict=True))
    for index in range(3):
        clip = render_sequence(1, index, 12, frame_size=(120, 160), attribute_prob=0.0, version=2, source=source)
        colour = RED if clip.meta["target"] == "red.png" else GREEN
        for frame, box in zip(clip.frames, clip.boxes):
            f = frame.astype(int)
            ch = 2 if colour == RED else 1
            mask = f[..., ch] > f[..., 3 - ch]  # nearer the target colour than the background colour
            ys, xs = np.nonzero(mask)
            found = np.array([xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1], float)
            np.testing.assert_allclose(found, box, atol=1.0)  # a pixel at alpha 0.50x may round either way


def test_eval_cli_runs_the_photo_benchmark_and_records_its_photos(tmp_path, caplog, monkeypatch):
    import json

    from hydra import compose, initialize_config_dir

    import siamtrack.cli.eval as cli
    from siamtrack.cli._hydra import CONFIG_DIR

    monkeypatch.setattr(cli, "save_plots", lambda results, out: [])  # seconds of matplotlib, tested elsewhere

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("eval", overrides=["bundle=null", "benchmark=photos", "num_sequences=2", "length=6",
                                         "baselines=[ncc]", "protocols=[ope]", f"output={tmp_path}", "progress=false"])
    cli._eval(cfg)
    out = caplog.text
    assert "photo benchmark: 2 clips cut from split eval" in out and "eval (photo benchmark only)" in out
    record = json.loads((tmp_path / "results.json").read_text())["photos"]
    assert record["split"] == "eval" and record["used"] and set(record["used"]) <= set(PHOTO_SPLITS["eval"])
    assert record["splits"]["eval"] == list(PHOTO_SPLITS["eval"])
    assert sorted(record["clips"]) == ["photos_eval_0_000", "photos_eval_0_001"]


def test_photo_modules_do_not_import_torch(subprocess_env):
    import subprocess
    import sys

    code = ("import sys; import siamtrack.data.photos, siamtrack.data.photo_appearance, siamtrack.data.appearance; "
            "from siamtrack.data.sequences import photo_benchmark; photo_benchmark(num_sequences=1, length=2); "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True, env=subprocess_env)


def test_missing_scikit_image_is_explained_naming_the_extra(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "skimage" else real(name, *a))
    with pytest.raises(ModuleNotFoundError, match=r"scikit-image.*\.\[dev\]"):
        PhotoLibrary("skimage:train")
