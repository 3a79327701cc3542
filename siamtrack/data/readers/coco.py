"""COCO instances: still images with object boxes, read with the stdlib ``json`` module.

Not sequences: an :class:`AnnotatedImages` (one row per box; crowd boxes left
out) that :class:`~siamtrack.data.pairs.StillPairs` turns into pairs (two
augmentations of one image). Registered as the ``"images"`` kind, so the
registry lists it and evaluation refuses it with a reason.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from siamtrack.data.readers.common import AnnotationError, LoadReport
from siamtrack.data.registry import register_reader
from siamtrack.data.sequence import FrameReadError, read_frame

__all__ = ["AnnotatedImages", "COCO_BOUNDS_TOLERANCE", "load_coco"]


@dataclass
class AnnotatedImages:
    """Still images with object boxes (COCO); images stay on disk.

    One row per box, so a dataset of 100k images and 800k boxes costs a few
    arrays rather than 800k objects (DataLoader workers copy it).

    Attributes:
        name: Label for messages.
        image_paths: ``M`` image files.
        image_ids: ``[M]`` int64 ids of the images in the JSON file.
        boxes: ``[N, 4]`` float64 ``(x, y, w, h)`` in image pixels (0-based continuous).
        image_index: ``[N]`` int64 index into ``image_paths`` of each box's image.
        box_ids: ``[N]`` int64 annotation ids (-1 where the file gives none).
    """

    name: str
    image_paths: list[str]
    image_ids: np.ndarray
    boxes: np.ndarray
    image_index: np.ndarray
    box_ids: np.ndarray

    def __len__(self) -> int:
        return len(self.boxes)

    def frame(self, image: int) -> np.ndarray:
        """Image ``image`` (an index into ``image_paths``) as ``[H, W, 3]`` uint8 BGR.

        Raises:
            FileNotFoundError: if the file is missing.
            FrameReadError: if it does not decode or is a truncated JPEG.
        """
        try:
            return read_frame(self.image_paths[image])
        except (FileNotFoundError, FrameReadError) as err:
            raise type(err)(f"{self.name}: image id {int(self.image_ids[image])}: {err}") from None


def _is_number(value) -> bool:
    # JSON true/false load as bool, a subclass of int: not a number here.
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_int(value) -> bool:
    return _is_number(value) and float(value).is_integer()


#: How far (pixels) a COCO box may reach outside its image before it is called malformed.
COCO_BOUNDS_TOLERANCE = 2.0


@register_reader("coco", kind="images", root_help="COCO image folder, with annotations=<instances.json>",
                 options=("annotations",))
def load_coco(root: str | Path, annotations: str | Path | None = None,
              report: LoadReport | None = None) -> AnnotatedImages:
    """Read a COCO instances file (``instances_train2017.json`` or any file in its format).

    Used keys: ``images[*]``: ``id``, ``file_name`` (relative to ``root``),
    ``width``, ``height``; ``annotations[*]``: ``image_id``, ``bbox``
    ``[x, y, w, h]`` (pixels), ``iscrowd`` (0 or 1; taken as 0 where missing,
    counted in a note), and ``id``, ``category_id``, ``area`` checked for type
    when present. Crowd boxes (a region of many objects) and zero-size boxes
    are left out and counted; images without a box left are dropped. Size and
    aspect filters belong to the pair sampler (:class:`~siamtrack.data.pairs.StillPairs`).

    The whole file is parsed in memory (``instances_train2017.json``: about
    450 MB of text, a few GB while parsing); only compact arrays are kept.

    Args:
        root: Image folder (``file_name`` is relative to it).
        annotations: The JSON file.
        report: Filled with counts when given (``sequences`` = boxes read,
            ``frames`` = images listed, ``absent`` = zero-size boxes, ``crowd``).

    Returns:
        The boxes kept and their images.

    Raises:
        ValueError: if ``root`` or ``annotations`` is not given.
        FileNotFoundError: if the root, the JSON file or an image file that a
            kept box needs is missing (naming the JSON file and the entries).
        AnnotationError: naming the JSON file and the entry (``images[k]``,
            ``annotations[k]`` with its id) of a missing key, a value of the wrong
            type, an unknown or duplicate image id, a negative box size or a box
            outside its image; or the line and column of malformed JSON.
    """
    if not root or not annotations:
        raise ValueError("COCO pairs need an image folder and an annotation file: data.root=<images> "
                         "data.annotations=<instances.json> (data=mix: data.coco_root, data.coco_annotations)")
    root, path = Path(root), Path(annotations)
    if not root.is_dir():
        raise FileNotFoundError(f"COCO image folder not found: {root}")
    if not path.is_file():
        raise FileNotFoundError(f"COCO annotation file not found: {path}")
    try:
        data = json.loads(path.read_bytes())
    except json.JSONDecodeError as err:
        raise AnnotationError(f"{path}: line {err.lineno} column {err.colno}: malformed JSON ({err.msg})") from None
    except UnicodeDecodeError as err:
        raise AnnotationError(f"{path}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    if not isinstance(data, dict):
        raise AnnotationError(f"{path}: expected a JSON object with 'images' and 'annotations', "
                              f"got a {type(data).__name__}")
    for key in ("images", "annotations"):
        if not isinstance(data.get(key), list):
            what = "missing" if key not in data else f"a {type(data[key]).__name__}, not a list"
            raise AnnotationError(f"{path}: top-level key {key!r} is {what} (a COCO instances file expected)")

    def entry_error(kind: str, k: int, entry, message: str) -> AnnotationError:
        ident = entry.get("id") if isinstance(entry, dict) else None
        return AnnotationError(f"{path}: {kind}[{k}]" + (f" (id {ident})" if ident is not None else "")
                               + f": {message}")

    index_of: dict[int, int] = {}
    files, sizes, ids = [], [], []
    for k, image in enumerate(data["images"]):
        if not isinstance(image, dict):
            raise entry_error("images", k, image, f"expected an object, got {image!r:.60}")
        for key in ("id", "file_name", "width", "height"):
            if key not in image:
                raise entry_error("images", k, image, f"missing key {key!r}")
        if not _is_int(image["id"]):
            raise entry_error("images", k, image, f"'id' must be an integer, got {image['id']!r}")
        if not isinstance(image["file_name"], str) or not image["file_name"]:
            raise entry_error("images", k, image, f"'file_name' must be a non-empty string, got {image['file_name']!r}")
        for key in ("width", "height"):
            if not _is_number(image[key]) or not image[key] > 0:
                raise entry_error("images", k, image, f"{key!r} must be a positive number, got {image[key]!r}")
        iid = int(image["id"])
        if iid in index_of:
            raise entry_error("images", k, image, f"duplicate image id {iid} (also images[{index_of[iid]}])")
        index_of[iid] = k
        files.append(image["file_name"])
        sizes.append((float(image["width"]), float(image["height"])))
        ids.append(iid)

    report = report if report is not None else LoadReport()
    boxes, owners, box_ids = [], [], []
    first_use: dict[int, tuple[int, int | None]] = {}  # image -> (index, id) of its first kept box
    no_crowd_key = 0
    for k, ann in enumerate(data["annotations"]):
        if not isinstance(ann, dict):
            raise entry_error("annotations", k, ann, f"expected an object, got {ann!r:.60}")
        for key in ("image_id", "bbox"):
            if key not in ann:
                raise entry_error("annotations", k, ann, f"missing key {key!r}")
        if "id" in ann and not _is_int(ann["id"]):
            raise entry_error("annotations", k, ann, f"'id' must be an integer, got {ann['id']!r}")
        if not _is_int(ann["image_id"]):
            raise entry_error("annotations", k, ann, f"'image_id' must be an integer, got {ann['image_id']!r}")
        if int(ann["image_id"]) not in index_of:
            raise entry_error("annotations", k, ann, f"image_id {ann['image_id']} is not in 'images'")
        bbox = ann["bbox"]
        if not (isinstance(bbox, list) and len(bbox) == 4 and all(_is_number(v) for v in bbox)
                and all(math.isfinite(v) for v in bbox)):
            raise entry_error("annotations", k, ann, f"'bbox' must be 4 finite numbers [x, y, w, h], got {bbox!r:.80}")
        crowd = ann.get("iscrowd", 0)
        if "iscrowd" not in ann:
            no_crowd_key += 1
        elif isinstance(crowd, bool) or crowd not in (0, 1):
            raise entry_error("annotations", k, ann, f"'iscrowd' must be 0 or 1, got {crowd!r}")
        for key in ("category_id", "area"):
            if key in ann and not (_is_int(ann[key]) if key == "category_id" else _is_number(ann[key])):
                raise entry_error("annotations", k, ann, f"{key!r} has the wrong type: {ann[key]!r}")
        x, y, w, h = (float(v) for v in bbox)
        if w < 0 or h < 0:
            raise entry_error("annotations", k, ann, f"negative box size w={w:g}, h={h:g}")
        img = index_of[int(ann["image_id"])]
        width, height = sizes[img]
        tol = COCO_BOUNDS_TOLERANCE
        if x < -tol or y < -tol or x + w > width + tol or y + h > height + tol:
            raise entry_error("annotations", k, ann, f"bbox {bbox} reaches outside its {width:g}x{height:g} image "
                              f"(images[{img}]); COCO boxes are [x, y, width, height] in pixels (is it "
                              "[x1, y1, x2, y2], or normalised?)")
        report.sequences += 1
        if crowd == 1:
            report.crowd += 1
            continue
        if w == 0 or h == 0:
            report.absent += 1
            continue
        boxes.append((x, y, w, h))
        owners.append(img)
        box_ids.append(int(ann["id"]) if "id" in ann else -1)
        first_use.setdefault(img, (k, ann.get("id")))
    report.frames += len(files)
    if no_crowd_key:
        report.notes.append(f"{no_crowd_key} annotation(s) without 'iscrowd', taken as 0 (not crowd)")

    used = sorted(first_use)
    for img in used:
        file = root / files[img]
        if not file.is_file():
            k, ann_id = first_use[img]
            raise FileNotFoundError(f"{path}: images[{img}] (id {ids[img]}), used by annotations[{k}]"
                                    + (f" (id {ann_id})" if ann_id is not None else "")
                                    + f": image file not found: {file}")
    unused = len(files) - len(used)
    if unused:
        report.notes.append(f"{unused} image(s) without a usable box, left out")
    remap = np.full(len(files), -1, np.int64)
    remap[used] = np.arange(len(used))
    return AnnotatedImages(name=f"{path.name}", image_paths=[str(root / files[i]) for i in used],
                           image_ids=np.asarray([ids[i] for i in used], np.int64),
                           boxes=np.asarray(boxes, np.float64).reshape(-1, 4),
                           image_index=remap[np.asarray(owners, np.int64)].reshape(-1),
                           box_ids=np.asarray(box_ids, np.int64))
