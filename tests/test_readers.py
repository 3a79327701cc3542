"""Dataset readers on tiny datasets written on the fly (frames from the synthetic renderer)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from siamtrack.data.readers import AnnotationError, LoadReport, load_folders, load_got10k, load_vid, parse_boxes
from siamtrack.data.registry import READERS
from tiny_datasets import FRAME, clip, write_got10k, write_otb, write_vid, write_vot


# ---------------------------------------------------------------- the layouts
def test_got10k_reader_marks_absent_and_low_cover_frames(tmp_path):
    names = write_got10k(tmp_path)
    report = LoadReport()
    seqs = load_got10k(tmp_path, "train", min_cover=1, report=report)
    assert [s.name for s in seqs] == names
    assert report.sequences == 3 and report.frames == 36 and report.absent == 3 and report.low_cover == 3
    s = seqs[0]
    assert np.isnan(s.boxes[3]).all() and np.isnan(s.boxes[5]).all() and not np.isnan(s.boxes[4]).any()
    np.testing.assert_allclose(s.boxes[0], clip(0, 12).boxes[0], atol=0.006)
    assert s.frame(0).shape == (*FRAME, 3)
    assert not np.isnan(load_got10k(tmp_path, "train", min_cover=0)[0].boxes[5]).any()


def test_otb_style_reader_handles_img_folders_frames_in_place_and_separators(tmp_path):
    write_otb(tmp_path)
    seqs = load_folders(tmp_path, "otb")
    assert [s.name for s in seqs] == ["Alpha", "Beta"]
    assert [len(s) for s in seqs] == [10, 10]
    np.testing.assert_allclose(seqs[1].boxes, clip(1, 10).boxes, atol=0.006)
    assert seqs[0].frame_paths[0].endswith("img/0001.jpg") and seqs[1].frame(9).shape == (*FRAME, 3)


def test_vot_reader_converts_polygons_to_axis_aligned_boxes(tmp_path):
    boxes = write_vot(tmp_path)
    seqs = READERS["vot"](tmp_path)
    assert [s.name for s in seqs] == ["ball", "car"]
    np.testing.assert_allclose(seqs[0].boxes, boxes, atol=0.002)
    assert "color" in seqs[0].frame_paths[0]
    with pytest.raises(AnnotationError, match="line 1: expected 4 numbers.*8 field"):  # OTB: rectangles only
        parse_boxes(tmp_path / "ball" / "groundtruth.txt")


def test_vid_reader_splits_videos_into_tracks(tmp_path):
    write_vid(tmp_path)
    seqs = load_vid(tmp_path)
    assert [s.name for s in seqs] == ["ILSVRC2015_VID_train_0000/ILSVRC2015_train_00000000/0",
                                      "ILSVRC2015_VID_train_0000/ILSVRC2015_train_00000000/3"]
    assert not np.isnan(seqs[0].boxes).any()
    present = ~np.isnan(seqs[1].boxes[:, 0])
    assert present.tolist() == [False, False, True, True, True, True, False, False]
    np.testing.assert_array_equal(seqs[1].boxes[2], [5, 6, 20, 24])
    assert seqs[0].frame(7).shape == (*FRAME, 3)


# ------------------------------------------------------------------ errors
@pytest.mark.parametrize("line, message", [
    ("1,2,3", r"line 2: expected 4 numbers.*3 field"),
    ("1,2,x,4", r"line 2: non-numeric"),
    ("1,2,-3,4", r"line 2: negative box size"),
])
def test_malformed_annotation_names_file_and_line(tmp_path, line, message):
    path = tmp_path / "groundtruth.txt"
    path.write_text(f"1,2,3,4\n{line}\n")
    with pytest.raises(AnnotationError, match=message) as err:
        parse_boxes(path)
    assert str(path) in str(err.value)


def test_nan_and_zero_size_lines_mean_absent(tmp_path):
    path = tmp_path / "gt.txt"
    path.write_text("1 2 3 4\nnan nan nan nan\n5,6,0,0\n")
    boxes = parse_boxes(path)
    assert boxes.shape == (3, 4) and np.isnan(boxes[1:]).all() and not np.isnan(boxes[0]).any()


def test_fewer_boxes_than_frames_is_an_error_naming_the_file(tmp_path):
    write_got10k(tmp_path, n=1, length=6)
    gt = next((tmp_path / "train").glob("*/groundtruth.txt"))
    gt.write_text("".join(gt.read_text().splitlines(keepends=True)[:4]))
    with pytest.raises(AnnotationError, match=r"groundtruth.txt: fewer boxes \(4\) than frames \(6\)"):
        load_got10k(tmp_path)


def test_bad_label_file_names_file_and_line(tmp_path):
    write_got10k(tmp_path, n=1, length=6)
    label = next((tmp_path / "train").glob("*/absence.label"))
    label.write_text("0\n0\n2\n0\n0\n0\n")
    with pytest.raises(AnnotationError, match=r"absence.label: line 3: value 2 outside \[0, 1\]"):
        load_got10k(tmp_path)


def test_vid_errors_name_the_file_the_line_and_missing_frames(tmp_path):
    write_vid(tmp_path)
    ann = next((tmp_path / "Annotations").rglob("000004.xml"))
    good = ann.read_text()
    ann.write_text(good.replace("<xmin>", "<xmin>abc", 1))
    with pytest.raises(AnnotationError, match=r"000004.xml: line \d+: <xmin> is not a number"):
        load_vid(tmp_path)
    ann.write_text(good.replace("</annotation>", ""))
    with pytest.raises(AnnotationError, match=r"000004.xml: line \d+: malformed XML"):
        load_vid(tmp_path)
    ann.write_text(good)
    frame = next((tmp_path / "Data").rglob("000002.JPEG"))
    frame.unlink()
    with pytest.raises(FileNotFoundError, match=r"frame file missing: .*000002.JPEG"):
        load_vid(tmp_path)


def test_unreadable_frame_names_the_path(tmp_path):
    write_otb(tmp_path)
    seq = load_folders(tmp_path, "otb")[0]
    Path(seq.frame_paths[2]).unlink()
    with pytest.raises(FileNotFoundError, match="0003.jpg"):
        seq.frame(2)


def test_missing_root_or_layout_is_explained(tmp_path):
    with pytest.raises(FileNotFoundError, match="no <seq>/groundtruth.txt"):
        load_got10k(tmp_path)
    registered = ", ".join(sorted(READERS))
    with pytest.raises(ValueError, match=re.escape(f"unknown dataset 'nonsense'; registered: {registered} (a new")):
        READERS["nonsense"](tmp_path)
    with pytest.raises(ValueError, match="needs a root"):
        READERS["got10k"](None)
