"""LaSOT and COCO pair sources: readers, filters, exact labels, errors, decode failures, mixing and training."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from conftest import PYTHON, ROOT, compose_train
from siamtrack.data.pairs import MixedPairs, StillPairs, TrackingPairs
from siamtrack.data.readers import AnnotationError, FrameReadError, LoadReport, load_coco, load_lasot, read_frame
from siamtrack.data.sequence import Sequence
from siamtrack.data.synthetic import worker_init
from siamtrack.image_files import is_image_file
from tiny_datasets import (SIDE, coco_dict, expected_lasot, lasot_box, write_coco, write_got10k, write_lasot, write_otb,
                           write_vid, write_vot)

QUIET = dict(illumination={"prob": 0.0}, blur={"prob": 0.0}, noise={"prob": 0.0}, grayscale_prob=0.0)


# ------------------------------------------------------------------ LaSOT on disk
def test_lasot_reader_blanks_occluded_and_out_of_view_frames_and_follows_the_split_files(tmp_path):
    write_lasot(tmp_path)
    report = LoadReport()
    seqs = load_lasot(tmp_path, "train", report)
    assert [s.name for s in seqs] == ["dog-1", "cat-1"]  # split-file order
    for s in seqs:
        np.testing.assert_array_equal(s.boxes, expected_lasot(s.name))
    assert seqs[1].frame_paths[0].endswith("cat/cat-1/img/00000001.png")
    assert report.frames == 22 and report.hidden == 5 and report.absent == 6  # dog-1 frame 5 is flagged twice
    assert any("1 of 3 sequences not on disk (e.g. fox-3)" in n for n in report.notes)
    assert [s.name for s in load_lasot(tmp_path, "test")] == ["cat-2"]

    (tmp_path / "training_set.txt").unlink()  # train = the complement of the test split
    report = LoadReport()
    assert [s.name for s in load_lasot(tmp_path, "train", report)] == ["cat-1", "dog-1"]
    assert "split=train uses the 2 sequences not in testing_set.txt" in report.notes[0]
    (tmp_path / "testing_set.txt").unlink()  # no split files: everything, with a note
    report = LoadReport()
    assert [s.name for s in load_lasot(tmp_path, "test", report)] == ["cat-1", "cat-2", "dog-1"]
    assert "using all 3 sequences" in report.notes[0]
    with pytest.raises(ValueError, match="LaSOT split must be one of"):
        load_lasot(tmp_path, "val")


def test_lasot_pairs_never_use_occluded_or_out_of_view_frames(tmp_path, caplog):
    write_lasot(tmp_path, splits=False)
    ds = TrackingPairs("lasot", str(tmp_path), length=300, min_size=4.0, **QUIET)
    out = caplog.text
    assert "3 tracks, 30 frames; using 3 tracks, 24 frames; skipped frames: 6 absent (5 of them occluded" in out
    for i in range(0, 300, 5):
        item = ds[i]
        assert item["exemplar"][2].max() == 0 and item["search"][2].max() == 0, f"item {i} used a flagged frame"
    # The same check can fail: with the flags ignored, red frames are drawn.
    plain = [Sequence(s.name, [lasot_box(t) for t in range(len(s))], frame_paths=s.frame_paths)
             for s in load_lasot(tmp_path)]
    loose = TrackingPairs(sequences=plain, length=300, min_size=4.0, verbose=False, **QUIET)
    assert any(loose[i]["search"][2].max() > 0 for i in range(0, 300, 5))


@pytest.mark.parametrize("file, text, message", [
    ("out_of_view.txt", "0,0,1\n", r"out_of_view.txt: 3 flags for 12 frames"),
    ("full_occlusion.txt", "0,0,2" + ",0" * 9, r"full_occlusion.txt: line 1: field 3 \(frame 3\) is '2'; expected 0"),
    ("full_occlusion.txt", "0,0,0,,0" + ",0" * 7, r"full_occlusion.txt: line 1: field 4 \(frame 4\) is an empty field"),
    ("out_of_view.txt", "0,0,0,0,0,0\n0,0,0,0,0,yes\n", r"out_of_view.txt: line 2: field 6 \(frame 12\) is 'yes'"),
    ("groundtruth.txt", "1,2,3,4\n1,2,3\n", r"groundtruth.txt: line 2: expected 4 numbers"),
    ("groundtruth.txt", "1,2,3,4\n" * 11, r"groundtruth.txt: fewer boxes \(11\) than frames \(12\)"),
])
def test_lasot_malformed_files_name_the_file_and_line(tmp_path, file, text, message):
    write_lasot(tmp_path)
    path = tmp_path / "cat" / "cat-1" / file
    path.write_text(text)
    with pytest.raises(AnnotationError, match=message) as err:
        load_lasot(tmp_path)
    assert str(path) in str(err.value)


def test_lasot_split_file_listing_nothing_on_disk_is_explained(tmp_path):
    write_lasot(tmp_path)
    (tmp_path / "training_set.txt").write_text("zebra-1\nzebra-2\n")
    with pytest.raises(FileNotFoundError, match=r"training_set.txt: none of its 2 sequences"):
        load_lasot(tmp_path)


# ------------------------------------------------------------------ COCO on disk
def test_coco_reader_keeps_boxes_and_skips_crowd_and_empty_ones(tmp_path):
    path = write_coco(tmp_path)
    report = LoadReport()
    images = load_coco(tmp_path / "images", path, report)
    assert images.image_paths == [str(tmp_path / "images" / "a/1.png"), str(tmp_path / "images" / "b.png")]
    np.testing.assert_array_equal(images.boxes, [[20, 24, 24, 16], [50, 50, 4, 4], [2, 50.5, 48, 6], [8, 6, 30, 26]])
    np.testing.assert_array_equal(images.image_index, [0, 0, 1, 1])
    np.testing.assert_array_equal(images.box_ids, [101, 103, 104, 105])
    assert (report.sequences, report.frames, report.crowd, report.absent) == (6, 3, 1, 1)
    assert report.notes == ["1 image(s) without a usable box, left out"]
    assert images.frame(1).shape == (SIDE, SIDE, 3)


def test_coco_filters_are_counted_and_only_kept_boxes_are_sampled(tmp_path, caplog):
    path = write_coco(tmp_path)
    ds = StillPairs(str(tmp_path / "images"), str(path), length=50, min_size=8.0)
    assert (f"coco:{tmp_path / 'images'} (instances.json): 3 images, 6 boxes; using 2 boxes in 2 images; skipped "
            "boxes: 1 crowd, 1 empty, 1 too small (<8 px), 0 too large (>2000 px), 1 extreme aspect (>6)"
            ) in caplog.text
    assert ds.skipped == {"crowd": 1, "empty": 1, "too_small": 1, "too_large": 0, "extreme_aspect": 1}
    drawn = {ds.sample_object(np.random.default_rng(i)) for i in range(200)}
    assert {int(ds.images.box_ids[k]) for k in drawn} == {101, 105}
    loose = StillPairs(str(tmp_path / "images"), str(path), min_size=2.0, max_aspect=10.0, verbose=False)
    assert len(loose.objects) == 4
    with pytest.raises(ValueError, match="no usable box"):
        StillPairs(str(tmp_path / "images"), str(path), min_size=100.0, verbose=False)
    with pytest.raises(ValueError, match=r"data.annotations=<instances.json>"):
        StillPairs(str(tmp_path / "images"), None)


def edges(redness: np.ndarray, centre: float) -> tuple[float, float]:
    """Where a 1-D profile falls through 0.5 on either side of ``centre`` (linear interpolation, crop pixels).

    Pixel ``u`` of a crop covers ``[u, u + 1)``: its value belongs to coordinate ``u + 0.5``.
    """
    c = int(centre)
    assert redness[c] > 0.9
    hi = c + int(np.argmax(redness[c:] < 0.5))
    lo = c - int(np.argmax(redness[c::-1] < 0.5))
    right = hi - 1 + (redness[hi - 1] - 0.5) / (redness[hi - 1] - redness[hi]) + 0.5
    left = lo + 1 - (redness[lo + 1] - 0.5) / (redness[lo + 1] - redness[lo]) + 0.5
    return left, right


def red_pairs(ds: StillPairs, count: int):
    """``(index, item, search-crop edge errors, exemplar-crop edge errors)`` of the red object's pairs.

    Errors: measured minus labelled ``(left, right, top, bottom)`` edges, in crop pixels.
    """
    s_z = np.sqrt((24 + 20) * (16 + 20))  # context 0.5: p = (w + h) / 2
    k = 127 / s_z
    exemplar_box = [63.5 - 12 * k, 63.5 - 8 * k, 24 * k, 16 * k]  # the object, centred
    for i in range(count):
        item = ds.pair(i)
        z = item["exemplar"].astype(np.float64)
        if (z[63, 63, 2] - z[63, 63, 1]) < 200:
            continue  # the blue object's pair
        errors = []
        for crop, box in ((item["search"], item["box"]), (item["exemplar"], exemplar_box)):
            crop = crop.astype(np.float64)
            redness = (crop[..., 2] - crop[..., 1]) / 255  # 0 on grey, 1 on the object
            x, y, w, h = box
            cx, cy = x + w / 2, y + h / 2
            errors.append(np.array([*edges(redness[int(cy)], cx), *edges(redness[:, int(cx)], cy)])
                          - [x, x + w, y, y + h])
        yield i, item, *errors


def test_coco_search_box_covers_exactly_the_painted_object(tmp_path):
    """The object's edges in both crops sit where the labels say, to 0.05 crop pixel (shift, stretch, mirror).

    A one-pixel label error anywhere in the chain would be off by 1 crop pixel (mirror) or about 3 (the crops
    magnify the 64-pixel image about 3x).
    """
    path = write_coco(tmp_path)
    ds = StillPairs(str(tmp_path / "images"), str(path), min_size=8.0, aspect_jitter=0.0, verbose=False, **QUIET)
    assert (ds.config.shift, ds.config.stretch, ds.config.flip_prob) == (64, 0.18, 0.5)  # the still-image defaults
    seen = {"mirrored": 0, "plain": 0}
    centres = []
    for i, item, search_err, exemplar_err in red_pairs(ds, 40):
        np.testing.assert_allclose(search_err, 0, atol=0.05, err_msg=f"item {i}: search crop")
        np.testing.assert_allclose(exemplar_err, 0, atol=0.05, err_msg=f"item {i}: exemplar crop")
        x, y, w, h = item["box"]
        left_half = item["search"][int(y + h / 2), int(x + w / 4)]
        seen["mirrored" if left_half[0] > 200 else "plain"] += 1  # magenta on the left: mirrored
        centres.append(x + w / 2)
    assert min(seen.values()) >= 3, seen
    assert np.ptp(centres) > 64  # the shift moved the object well off-centre


def test_coco_width_stretch_keeps_the_box_on_the_object(tmp_path):
    """With ``aspect_jitter`` the frame is resampled twice: edges within 0.75 crop pixel, unbiased."""
    path = write_coco(tmp_path)
    ds = StillPairs(str(tmp_path / "images"), str(path), min_size=8.0, verbose=False, **QUIET)
    assert ds.config.aspect_jitter == 0.18
    errors, aspects = [], []
    for i, item, search_err, exemplar_err in red_pairs(ds, 40):
        np.testing.assert_allclose(search_err[:2], 0, atol=0.75, err_msg=f"item {i}: search crop, width")
        np.testing.assert_allclose(search_err[2:], 0, atol=0.05, err_msg=f"item {i}: search crop, height")
        np.testing.assert_allclose(exemplar_err, 0, atol=0.05, err_msg=f"item {i}: exemplar crop")
        errors.append(search_err[:2])
        aspects.append(float(item["box"][2] / item["box"][3]))
    assert np.abs(np.mean(errors, 0)).max() < 0.15  # resampling blur, not a shifted label
    assert np.ptp(np.log(aspects)) > 0.15  # the aspect ratio (24/16 in the image) did change


def test_coco_negatives_come_from_another_image(tmp_path):
    path = write_coco(tmp_path)
    ds = StillPairs(str(tmp_path / "images"), str(path), min_size=8.0, negative_prob=1.0, verbose=False, **QUIET)
    for i in range(6):
        item = ds.pair(i)
        assert item["negative"] and item["box"][0] + item["box"][2] < 0
        z, x = item["exemplar"].astype(int), item["search"].astype(int)
        z_red = (z[..., 2] - z[..., 1]).max() > 200  # exemplar of object 101 (red/magenta, image 1)
        x_blue = (x[..., 0] - x[..., 2]).max() > 200  # search crop of image 2 (the blue object; magenta has R)
        assert z_red == x_blue, f"item {i}: the search crop comes from the exemplar's own image"


def _mutate(data: dict, where: str, key: str, value) -> dict:
    kind, k = where.split(":")
    entry = data[kind][int(k)]
    if value is _DELETE:
        del entry[key]
    else:
        entry[key] = value
    return data


_DELETE = object()


@pytest.mark.parametrize("where, key, value, message", [
    ("annotations:3", "bbox", _DELETE, r"annotations\[3\] \(id 104\): missing key 'bbox'"),
    ("annotations:0", "image_id", _DELETE, r"annotations\[0\] \(id 101\): missing key 'image_id'"),
    ("annotations:1", "bbox", "1,2,3,4", r"annotations\[1\] \(id 102\): 'bbox' must be 4 finite numbers"),
    ("annotations:1", "bbox", [1, 2, 3], r"annotations\[1\] \(id 102\): 'bbox' must be 4 finite numbers"),
    ("annotations:1", "bbox", [1, 2, True, 3], r"annotations\[1\] \(id 102\): 'bbox' must be 4 finite numbers"),
    ("annotations:4", "image_id", 99, r"annotations\[4\] \(id 105\): image_id 99 is not in 'images'"),
    ("annotations:4", "image_id", "2", r"annotations\[4\] \(id 105\): 'image_id' must be an integer"),
    ("annotations:2", "iscrowd", 2, r"annotations\[2\] \(id 103\): 'iscrowd' must be 0 or 1"),
    ("annotations:2", "category_id", "cat", r"annotations\[2\] \(id 103\): 'category_id' has the wrong type"),
    ("annotations:0", "bbox", [20, 24, -4, 16], r"annotations\[0\] \(id 101\): negative box size"),
    ("annotations:0", "bbox", [20, 24, 50, 45], r"annotations\[0\] \(id 101\): bbox .* reaches outside its 64x64"),
    ("images:1", "file_name", _DELETE, r"images\[1\] \(id 2\): missing key 'file_name'"),
    ("images:0", "width", "64", r"images\[0\] \(id 1\): 'width' must be a positive number"),
    ("images:2", "id", 1, r"images\[2\] \(id 1\): duplicate image id 1 \(also images\[0\]\)"),
])
def test_coco_malformed_entries_name_the_file_and_the_entry(tmp_path, where, key, value, message):
    path = write_coco(tmp_path)
    path.write_text(json.dumps(_mutate(json.loads(path.read_text()), where, key, value)))
    with pytest.raises(AnnotationError, match=message) as err:
        load_coco(tmp_path / "images", path)
    assert str(err.value).startswith(f"{path}: ")


def test_coco_malformed_file_or_missing_image_is_explained(tmp_path):
    path = write_coco(tmp_path)
    good = path.read_text()
    path.write_text(good.replace('"id": 2,', '"id": 2', 1))
    with pytest.raises(AnnotationError, match=r"instances.json: line \d+ column \d+: malformed JSON"):
        load_coco(tmp_path / "images", path)
    path.write_text(json.dumps([coco_dict()]))
    with pytest.raises(AnnotationError, match=r"instances.json: expected a JSON object"):
        load_coco(tmp_path / "images", path)
    path.write_text(json.dumps({"images": []}))
    with pytest.raises(AnnotationError, match=r"instances.json: top-level key 'annotations' is missing"):
        load_coco(tmp_path / "images", path)
    path.write_text(good)
    (tmp_path / "images" / "b.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"instances.json: images\[1\] \(id 2\), used by annotations\[3\] "
                                                r"\(id 104\): image file not found: .*b.png"):
        load_coco(tmp_path / "images", path)
    (tmp_path / "images" / "c.png").unlink()  # an image without boxes may be missing
    data = coco_dict()
    del data["annotations"][3:]
    path.write_text(json.dumps(data))
    assert len(load_coco(tmp_path / "images", path)) == 2  # 101 and 103; 102 is a crowd


# ------------------------------------------------------------------ frames that do not decode
def test_read_frame_refuses_truncated_and_undecodable_files_and_keeps_good_ones(tmp_path):
    image = np.random.default_rng(0).integers(0, 255, (SIDE, SIDE, 3), dtype=np.uint8)
    for name, params in (("base.jpg", []), ("prog.jpg", [cv2.IMWRITE_JPEG_PROGRESSIVE, 1]), ("p.png", [])):
        path = tmp_path / name
        cv2.imwrite(str(path), image, params)
        data = path.read_bytes()
        assert read_frame(path).shape == (SIDE, SIDE, 3)
        (tmp_path / f"tail_{name}").write_bytes(data + b"\x00" * 7 + b"trailer")  # bytes after the end: fine
        assert read_frame(tmp_path / f"tail_{name}").shape == (SIDE, SIDE, 3)
        cut = tmp_path / f"cut_{name}"
        cut.write_bytes(data[: len(data) * 2 // 3])
        assert cv2.imread(str(cut)) is not None or name.endswith(".png")  # cv2 alone accepts a cut JPEG
        with pytest.raises(FrameReadError, match=f"cut_{name}"):
            read_frame(cut)
    (tmp_path / "junk.jpg").write_bytes(b"not an image")
    with pytest.raises(FrameReadError, match=r"cannot decode image file .*junk.jpg"):
        read_frame(tmp_path / "junk.jpg")
    with pytest.raises(FileNotFoundError, match="nothing.jpg"):
        read_frame(tmp_path / "nothing.jpg")


def _truncate_all(root: Path) -> None:
    for path in root.rglob("*"):
        if is_image_file(path):
            data = path.read_bytes()
            path.write_bytes(data[: len(data) // 2])


@pytest.mark.parametrize("layout", ["got10k", "otb", "vot", "vid", "lasot", "coco"])
def test_a_pair_whose_frame_does_not_decode_names_the_file(tmp_path, layout):
    if layout == "coco":
        path = write_coco(tmp_path, suffix=".jpg")
        ds = StillPairs(str(tmp_path / "images"), str(path), min_size=4.0, verbose=False)
    else:
        {"got10k": lambda r: write_got10k(r, n=2, length=6), "otb": write_otb, "vot": write_vot, "vid": write_vid,
         "lasot": write_lasot}[layout](tmp_path)
        ds = TrackingPairs(layout, str(tmp_path), min_size=4.0, verbose=False)
    _truncate_all(tmp_path)
    with pytest.raises(FrameReadError, match=rf"(truncated JPEG|cannot decode).*: {re.escape(str(tmp_path))}/\S+"):
        ds[0]


# ------------------------------------------------------------------ determinism, mixing, training
def test_items_are_the_same_across_dataloader_workers(tmp_path):
    write_lasot(tmp_path / "lasot", splits=False)
    path = write_coco(tmp_path / "coco")
    sources = {"lasot": {"weight": 1.0, "dataset": TrackingPairs("lasot", str(tmp_path / "lasot"), min_size=4.0,
                                                                 verbose=False)},
               "coco": {"weight": 1.0, "dataset": StillPairs(str(tmp_path / "coco" / "images"), str(path),
                                                             min_size=8.0, negative_prob=0.3, verbose=False)}}
    mix = MixedPairs(sources, seed=5, length=12, verbose=False)
    assert {mix.source_of(i)[0] for i in range(12)} == {0, 1}
    batches = [list(DataLoader(mix, batch_size=4, num_workers=w, worker_init_fn=worker_init,
                                  multiprocessing_context="spawn" if w else None)) for w in (0, 2)]
    for a, b in zip(*batches):
        for key in a:
            assert torch.equal(a[key], b[key]), key
    assert torch.equal(mix[11]["search"], batches[0][2]["search"][3])  # item i alone = item i in a batch
    coco = sources["coco"]["dataset"]
    other = StillPairs(str(tmp_path / "coco" / "images"), str(path), seed=1, min_size=8.0, negative_prob=0.3,
                       verbose=False)
    assert not torch.equal(coco[0]["search"], other[0]["search"])


def test_mix_config_takes_lasot_and_coco(tmp_path, caplog):
    from hydra.utils import instantiate

    write_lasot(tmp_path / "lasot")
    path = write_coco(tmp_path / "coco")
    cfg = compose_train("data=mix", f"data.lasot_root={tmp_path / 'lasot'}",
                        f"data.coco_root={tmp_path / 'coco/images'}", f"data.coco_annotations={path}",
                        "+data.train.sources.coco.dataset.min_size=8", "+data.train.sources.lasot.dataset.min_size=4",
                        "data.train.sources.coco.weight=2")
    mix = instantiate(cfg.data.train)
    assert mix.names == ["synthetic", "lasot", "coco"]
    np.testing.assert_allclose(mix.weights, [0.25, 0.25, 0.5])
    out = caplog.text
    assert "source 'got10k' has no root set, left out" in out and "lasot:" in out and "(train)" in out
    coco = mix.datasets[2]
    assert isinstance(coco, StillPairs) and coco.config.shift == 64.0 and coco.config.min_size == 8.0
    k = next(i for i in range(50) if mix.source_of(i)[0] == 2)
    assert mix[k]["search"].shape == (3, 255, 255)
    cfg = compose_train("data=mix", f"data.coco_root={tmp_path / 'coco/images'}")
    with pytest.raises(Exception, match="data.coco_annotations"):
        instantiate(cfg.data.train)


def test_any_registered_reader_joins_the_mix_by_name_without_editing_mix_yaml(tmp_path, caplog):
    from hydra.utils import instantiate

    from siamtrack.data.registry import READERS, register_reader

    @register_reader("dogs_only", root_help="a LaSOT folder", splits=("train", "test"))
    def load_dogs(root, split="train", report=None) -> list[Sequence]:
        """LaSOT's dog tracks."""
        return [s for s in load_lasot(root, split, report) if s.name.startswith("dog")]

    try:
        write_lasot(tmp_path / "lasot")
        cfg = compose_train("data=mix", "data.search_size=239", f"+data.sources.dogs_only.root={tmp_path / 'lasot'}",
                            "+data.sources.dogs_only.weight=3", "+data.sources.dogs_only.min_size=4")
        mix = instantiate(cfg.data.train)
        assert mix.names == ["synthetic", "dogs_only"]
        np.testing.assert_allclose(mix.weights, [0.25, 0.75])
        dogs = mix.datasets[1]
        assert isinstance(dogs, TrackingPairs) and [t.name for t in dogs.tracks] == ["dog-1"]
        # the mix's own settings (data.seed, crop sizes, frame range) unless the source sets its own
        assert dogs.config.search_size == 239 and dogs.config.min_size == 4 and dogs.seed == cfg.data.seed
        k = next(i for i in range(50) if mix.source_of(i)[0] == 1)
        assert mix[k]["search"].shape == (3, 239, 239)
        # no root: left out with a line, as the built-in sources are
        assert instantiate(compose_train("data=mix", "+data.sources.dogs_only.weight=2").data.train).names == [
            "synthetic"]
        assert "source 'dogs_only' has no root set, left out" in caplog.text
        # (instantiate wraps what the mix raises; siamtrack-train reports its message)
        with pytest.raises(Exception, match=r"data\.sources\.lasot: 'lasot' is a source of this mix already"):
            instantiate(compose_train("data=mix", "+data.sources.lasot.root=/x").data.train)
        with pytest.raises(Exception, match=r"unknown dataset 'nope'; registered: .*dogs_only"):
            instantiate(compose_train("data=mix", "+data.sources.nope.root=/x").data.train)
        with pytest.raises(Exception, match=r"'realvideo' is for evaluation only"):
            instantiate(compose_train("data=mix", "+data.sources.realvideo.root=/x").data.train)
    finally:
        READERS._readers.pop("dogs_only", None)  # noqa: SLF001 (the registry is process-wide)


def test_trainer_trains_on_a_lasot_folder(tmp_path):
    from siamtrack.engine.build import build_trainer

    write_lasot(tmp_path / "lasot")
    cfg = compose_train("data=lasot", f"data.root={tmp_path / 'lasot'}", "data.min_size=4", "trainer.max_steps=3")
    trainer = build_trainer(cfg, tmp_path / "run")
    assert isinstance(trainer.train_set, TrackingPairs) and [t.name for t in trainer.train_set.tracks] == ["dog-1",
                                                                                                           "cat-1"]
    result = trainer.fit()
    assert result["step"] == 3 and np.isfinite(result["final"]["loss"])


def test_siamtrack_train_runs_on_a_coco_folder(tmp_path, subprocess_env):
    path = write_coco(tmp_path, suffix=".jpg")
    proc = subprocess.run([PYTHON, "-m", "siamtrack.cli.train", "data=coco", f"data.root={tmp_path / 'images'}",
                           f"data.annotations={path}", "data.min_size=8", "trainer.max_steps=3", "experiment=tiny",
                           f"hydra.run.dir={tmp_path / 'run'}"], cwd=ROOT, env=subprocess_env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert "using 2 boxes in 2 images" in proc.stdout and "checkpoint:" in proc.stdout
    assert "synthetic-only option(s) ['clutter', 'frame_size', 'target_size'] ignored" in proc.stdout
