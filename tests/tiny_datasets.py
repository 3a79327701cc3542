"""Writers of tiny dataset folders in every layout siamtrack reads (shared by the reader, pair, item and eval tests).

Frames come from the synthetic renderer (GOT-10k, OTB, VOT, VID), from
painted arrays (LaSOT, COCO) or from a given :class:`Sequence`
(:func:`write_otb_sequence`), so every folder is a pure function of its
arguments: the pinned item digests in ``test_real_data_items.py`` depend on
these bytes, so change a writer only together with those digests' reason.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import cv2
import numpy as np

from siamtrack.data.sequence import Sequence
from siamtrack.data.sequences import render_sequence

FRAME = (72, 96)  # (H, W) of the rendered clips: tiny frames keep the tests fast
SIDE = 64  # LaSOT frames and COCO images are SIDE x SIDE
RED, MAGENTA, BLUE = (0, 0, 255), (255, 0, 255), (255, 0, 0)  # BGR
GREY = 128


def clip(index: int, length: int) -> Sequence:
    """Rendered clip ``index`` (seed 9) of ``length`` FRAME-sized frames, target visible throughout."""
    seq = render_sequence(seed=9, index=index, length=length, frame_size=FRAME)
    assert not np.isnan(seq.boxes).any()
    return seq


def write_frames(folder: Path, seq: Sequence, pattern: str = "{:08d}.jpg", start: int = 1) -> None:
    """The frames of ``seq`` as ``folder/<pattern.format(start + t)>`` (cv2's default JPEG quality, 95)."""
    folder.mkdir(parents=True, exist_ok=True)
    for t in range(len(seq)):
        cv2.imwrite(str(folder / pattern.format(t + start)), seq.frame(t))


def box_lines(boxes: np.ndarray, sep: str = ",", fmt: str = "{:.2f}") -> str:
    """One ``x<sep>y<sep>w<sep>h`` line per box."""
    return "".join(sep.join(fmt.format(v) for v in b) + "\n" for b in boxes)


# ------------------------------------------------------------------ GOT-10k, OTB, VOT, VID
def write_got10k(root: Path, split: str = "train", n: int = 3, length: int = 12) -> list[str]:
    """GOT-10k layout; in each sequence frame 3 is marked absent and frame 5 has cover 0. Returns the names."""
    names = []
    for i in range(n):
        name = f"GOT-10k_{split.capitalize()}_{i + 1:06d}"
        folder = root / split / name
        seq = clip(i, length)
        write_frames(folder, seq)
        (folder / "groundtruth.txt").write_text(box_lines(seq.boxes))
        absence = np.zeros(length, int)
        absence[3] = 1
        cover = np.full(length, 8)
        cover[5] = 0
        (folder / "absence.label").write_text("".join(f"{v}\n" for v in absence))
        (folder / "cover.label").write_text("".join(f"{v}\n" for v in cover))
        names.append(name)
    (root / split / "list.txt").write_text("\n".join(names) + "\n")
    return names


def write_otb_sequence(root: Path, seq: Sequence, sep: str = ",", suffix: str = ".jpg", fmt: str = "{:g}",
                       attributes: str | None = None, blank_line: bool = False) -> Path:
    """One OTB sequence ``root/<seq.name>/img/0001<suffix> ...`` + ``groundtruth_rect.txt``; returns its folder.

    Args:
        root: The benchmark folder.
        seq: Frames and boxes to write.
        sep: Field separator of the ground truth.
        suffix: Frame file suffix (``.png``: exact pixels).
        fmt: Number format of the ground truth.
        attributes: Text of an ``attributes.txt`` (the sequence's tags), or ``None`` for none.
        blank_line: End the ground truth with an empty line (readers must skip it).
    """
    folder = root / seq.name
    write_frames(folder / "img", seq, "{:04d}" + suffix)
    (folder / "groundtruth_rect.txt").write_text(box_lines(seq.boxes, sep, fmt) + ("\n" if blank_line else ""))
    if attributes:
        (folder / "attributes.txt").write_text(attributes)
    return folder


def write_otb(root: Path, length: int = 10) -> None:
    """Two OTB-style sequences: img/ + tab-separated groundtruth_rect.txt; frames in place + spaces."""
    a, b = clip(0, length), clip(1, length)
    write_frames(root / "Alpha" / "img", a, "{:04d}.jpg")
    (root / "Alpha" / "groundtruth_rect.txt").write_text(box_lines(a.boxes, "\t"))
    write_frames(root / "Beta", b, "{:04d}.png")
    (root / "Beta" / "groundtruth.txt").write_text(box_lines(b.boxes, " "))


def write_vot(root: Path, length: int = 10) -> np.ndarray:
    """Two VOT-style sequences: color/ + polygons; frames in place + rectangles. Returns the polygon boxes."""
    a, b = clip(2, length), clip(3, length)
    write_frames(root / "ball" / "color", a)
    x, y, w, h = a.boxes.T
    # A diamond inscribed in each box: its axis-aligned bounding box is the box itself.
    poly = np.stack([x + w / 2, y, x + w, y + h / 2, x + w / 2, y + h, x, y + h / 2], 1)
    (root / "ball" / "groundtruth.txt").write_text("".join(",".join(f"{v:.3f}" for v in p) + "\n" for p in poly))
    write_frames(root / "car", b)
    (root / "car" / "groundtruth.txt").write_text(box_lines(b.boxes))
    (root / "list.txt").write_text("ball\ncar\n")
    return a.boxes


VID_OBJECT = ("<object><trackid>{tid}</trackid><name>n01</name><bndbox><xmax>{x2}</xmax><xmin>{x1}</xmin>"
              "<ymax>{y2}</ymax><ymin>{y1}</ymin></bndbox><occluded>0</occluded><generated>0</generated></object>\n")


def write_vid(root: Path, length: int = 8, split: str = "train") -> None:
    """One VID video with two tracks: track 0 in every frame, track 3 only in frames 2..5."""
    seq = clip(4, length)
    rel = Path(f"ILSVRC2015_VID_{split}_0000") / f"ILSVRC2015_{split}_00000000"
    write_frames(root / "Data" / "VID" / split / rel, seq, "{:06d}.JPEG", start=0)
    ann = root / "Annotations" / "VID" / split / rel
    ann.mkdir(parents=True)
    for t, (x, y, w, h) in enumerate(seq.boxes):
        objs = VID_OBJECT.format(tid=0, x1=int(x), y1=int(y), x2=int(x + w), y2=int(y + h))
        if 2 <= t <= 5:
            objs += VID_OBJECT.format(tid=3, x1=5, y1=6, x2=25, y2=30)
        (ann / f"{t:06d}.xml").write_text(f"<annotation>\n<folder>{rel}</folder>\n<filename>{t:06d}</filename>\n"
                                          f"<size><width>{FRAME[1]}</width><height>{FRAME[0]}</height></size>\n"
                                          f"{objs}</annotation>\n")


# ------------------------------------------------------------------ LaSOT
# Per sequence: frame count, frames flagged fully occluded, frames flagged out of view, frames whose
# groundtruth line is 0,0,0,0 (LaSOT writes that where the target is gone).
LASOT = {"cat-1": (12, [3, 4], [7], []), "cat-2": (8, [], [], []), "dog-1": (10, [5], [5, 6], [2])}


def lasot_box(t: int) -> list[float]:
    return [10.0 + t, 12.0, 20.0, 18.0]


def write_lasot(root: Path, splits: bool = True) -> None:
    """LaSOT layout; flagged frames are painted red, every other frame has no red at all (R = 0)."""
    rng = np.random.default_rng(0)
    for name, (n, occluded, out_of_view, blank) in LASOT.items():
        folder = root / name.rsplit("-", 1)[0] / name
        (folder / "img").mkdir(parents=True)
        hidden = set(occluded) | set(out_of_view)
        for t in range(n):
            frame = np.zeros((SIDE, SIDE, 3), np.uint8)
            if t in hidden:
                frame[..., 2] = 255
            else:
                frame[..., :2] = rng.integers(40, 200, (SIDE, SIDE, 2))
            cv2.imwrite(str(folder / "img" / f"{t + 1:08d}.png"), frame)  # png: exact colours, no JPEG ringing
        lines = ["0,0,0,0" if t in blank else ",".join(f"{v:g}" for v in lasot_box(t)) for t in range(n)]
        (folder / "groundtruth.txt").write_text("\n".join(lines) + "\n")
        for file, flagged in (("full_occlusion.txt", occluded), ("out_of_view.txt", out_of_view)):
            (folder / file).write_text(",".join("1" if t in flagged else "0" for t in range(n)) + "\n")
        (folder / "nlp.txt").write_text("a thing\n")
    if splits:
        (root / "training_set.txt").write_text("dog-1\ncat-1\nfox-3\n")  # fox-3 is not on disk
        (root / "testing_set.txt").write_text("cat-2\n")


def expected_lasot(name: str) -> np.ndarray:
    """The boxes the LaSOT reader should give sequence ``name``: NaN where flagged or blank."""
    n, occluded, out_of_view, blank = LASOT[name]
    boxes = np.array([lasot_box(t) for t in range(n)])
    boxes[occluded + out_of_view + blank] = np.nan
    return boxes


# ------------------------------------------------------------------ COCO
def coco_image(box_colours: dict[tuple, tuple]) -> np.ndarray:
    image = np.full((SIDE, SIDE, 3), GREY, np.uint8)
    for (x, y, w, h), colour in box_colours.items():
        image[y:y + h, x:x + w] = colour
    return image


def coco_dict() -> dict:
    """Three images (the third without boxes) and six boxes: two kept, one crowd, tiny, extreme, empty."""
    return {
        "images": [{"id": 1, "file_name": "a/1.png", "width": SIDE, "height": SIDE},
                   {"id": 2, "file_name": "b.png", "width": SIDE, "height": SIDE},
                   {"id": 3, "file_name": "c.png", "width": SIDE, "height": SIDE}],
        "annotations": [
            {"id": 101, "image_id": 1, "bbox": [20, 24, 24, 16], "iscrowd": 0, "area": 384, "category_id": 1},
            {"id": 102, "image_id": 1, "bbox": [0, 0, 30, 30], "iscrowd": 1, "area": 900, "category_id": 1},
            {"id": 103, "image_id": 1, "bbox": [50, 50, 4, 4], "iscrowd": 0, "area": 16, "category_id": 2},
            {"id": 104, "image_id": 2, "bbox": [2, 50.5, 48, 6], "iscrowd": 0, "area": 288, "category_id": 2},
            {"id": 105, "image_id": 2, "bbox": [8, 6, 30, 26], "iscrowd": 0, "area": 780, "category_id": 3},
            {"id": 106, "image_id": 2, "bbox": [5, 5, 0, 10], "iscrowd": 0, "area": 0, "category_id": 3},
        ],
        "categories": [{"id": 1, "name": "x"}, {"id": 2, "name": "y"}, {"id": 3, "name": "z"}],
    }


def write_coco(root: Path, data: dict | None = None, suffix: str = ".png") -> Path:
    """The images of :func:`coco_dict` under ``root/images`` and its JSON; returns the JSON's path.

    Grey images; object 101 is red in its left half and magenta in its right half (R - G = 255 on both, so
    its extent shows in R - G and a mirror shows in B), object 105 is blue.
    """
    data = copy.deepcopy(data or coco_dict())
    (root / "images" / "a").mkdir(parents=True)
    pictures = {1: coco_image({(20, 24, 12, 16): RED, (32, 24, 12, 16): MAGENTA}),
                2: coco_image({(8, 6, 30, 26): BLUE}), 3: coco_image({})}
    for image in data["images"]:
        image["file_name"] = str(Path(image["file_name"]).with_suffix(suffix))
        cv2.imwrite(str(root / "images" / image["file_name"]), pictures[image["id"]])
    path = root / "instances.json"
    path.write_text(json.dumps(data, indent=1))
    return path
