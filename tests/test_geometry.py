"""Crop geometry: context sizes, mean padding, coordinate maps."""

import math

import numpy as np
import pytest

from siamtrack import geometry


def test_context_sizes_match_siamfc_formula():
    s_z, s_x = geometry.context_sizes(40, 20)
    p = (40 + 20) / 2
    assert s_z == pytest.approx(math.sqrt((40 + p) * (20 + p)))
    assert s_x == pytest.approx(s_z * 255 / 127)


def test_identity_crop_reproduces_the_image():
    img = np.random.default_rng(0).integers(0, 255, (50, 50, 3), dtype=np.uint8)
    assert np.array_equal(geometry.crop_square(img, (25, 25), 50, 50), img)


def test_crop_outside_frame_is_mean_padded():
    img = np.zeros((20, 20, 3), np.uint8)
    img[:, :10] = 200  # mean colour 100
    crop = geometry.crop_square(img, (0.0, 10.0), 40, 40)
    assert np.all(crop[:, :10] == 100)  # wholly left of the frame


def test_a_known_box_lands_where_image_to_crop_says():
    img = np.zeros((200, 300, 3), np.uint8)
    img[60:100, 150:230] = 255  # box (150, 60, 80, 40)
    box = np.array([150, 60, 80, 40.0])
    centre, side, out = (170.0, 90.0), 160.0, 80
    crop = geometry.crop_square(img, centre, side, out)
    ys, xs = np.nonzero(crop[..., 0] > 127)
    mapped = geometry.image_to_crop(box, centre, side, out)
    assert xs.min() == pytest.approx(mapped[0], abs=0.6) and xs.max() + 1 == pytest.approx(mapped[0] + mapped[2], abs=0.6)
    assert ys.min() == pytest.approx(mapped[1], abs=0.6) and ys.max() + 1 == pytest.approx(mapped[1] + mapped[3], abs=0.6)


@pytest.mark.parametrize("box, msg", [((0, 0, 0, 5), "positive"), ((0, 0, 5, -1), "positive"),
                                      ((0, np.nan, 5, 5), "finite"), ((1, 2, 3), "4 numbers")])
def test_validate_box_rejects_bad_boxes(box, msg):
    with pytest.raises(ValueError, match=msg):
        geometry.validate_box(box)


def test_iou_hand_values():
    assert geometry.iou_xywh([0, 0, 10, 10], [5, 0, 10, 10]) == pytest.approx(50 / 150)
    assert geometry.iou_xywh([0, 0, 10, 10], [10, 0, 10, 10]) == 0.0
