"""One frame listing for readers, photos and the runtime: one suffix list, one natural order."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from siamtrack.data.photos import list_images
from siamtrack.data.readers.common import require_frames
from siamtrack.image_files import IMAGE_SUFFIXES, is_image_file, list_image_files, natural_key
from siamtrack.runtime.video import FrameReader

NAMES = ["f10.png", "F2.JPG", "f1.jpg", "f01.jpg", "f3.TIFF", "f4.webp", "b.bmp", "notes.txt", "f5.gif"]
ORDER = ["b.bmp", "f01.jpg", "f1.jpg", "F2.JPG", "f3.TIFF", "f4.webp", "f10.png"]


def test_natural_key_orders_numbers_by_value_case_insensitively_and_breaks_ties_by_text():
    assert sorted(["img10", "img9", "Img1", "img1", "img01", "a"], key=natural_key) == \
        ["a", "Img1", "img01", "img1", "img9", "img10"]
    assert is_image_file("x.JpEg") and is_image_file(Path("a/b.tif")) and not is_image_file("x.gif")
    assert ".jpg" in IMAGE_SUFFIXES and all(s == s.lower() for s in IMAGE_SUFFIXES)


def test_readers_photos_and_the_runtime_list_a_folder_alike(tmp_path):
    frame = np.full((8, 8, 3), 90, np.uint8)
    for name in NAMES:
        cv2.imwrite(str(tmp_path / name), frame) if is_image_file(name) else (tmp_path / name).write_text("x")
    (tmp_path / "sub.jpg").mkdir()  # a folder named like an image is not a frame
    assert [p.name for p in list_image_files(tmp_path)] == ORDER
    assert [p.name for p in require_frames(tmp_path)] == ORDER
    assert list_images(tmp_path) == ORDER
    assert [p.name for p in FrameReader(tmp_path).files] == ORDER
    with pytest.raises(FileNotFoundError, match="does not exist"):
        list_image_files(tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match=r"sub.jpg: no \.jpg/\.jpeg/\.png"):
        require_frames(tmp_path / "sub.jpg")
