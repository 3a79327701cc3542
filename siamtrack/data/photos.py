"""Photo libraries: a folder of photographs, or a split of the photos scikit-image ships.

Numpy + cv2 only (no torch), so the photo benchmark can be built by the
evaluation code.

A :class:`PhotoLibrary` lists a folder recursively (the image suffixes of
:mod:`siamtrack.image_files` in any letter case; natural-sorted relative paths,
so the order, and with it every pair, is the same on every machine), decodes every
file once at start-up (the decode check: :func:`~siamtrack.data.sequence.read_frame`,
which also refuses a JPEG cut short), and keeps the photos, downscaled so
the longest side is at most ``max_side``, in a per-process cache.

Broken files: a *training* folder (``strict=False``) skips a file that does
not decode and names it, with the count, in the start-up summary (one bad
download should not stop a run over thousands of photos); a library built
with ``strict=True`` (the packaged splits, and so the photo benchmark, whose
clips must not depend on which files happened to decode) fails on the first
one, naming it. A folder with no image file, or with no readable one, fails
naming the folder.

``PHOTO_SPLITS`` fixes which of scikit-image's real photographs may be used
for what: **eval** photos are only for the photo benchmark (no training recipe
uses them; :class:`~siamtrack.data.image_pairs.ImagePairs` refuses them),
**val** photos are for choosing settings, **train** photos may be trained on.
A root ``skimage:<split>`` names a split wherever a folder is accepted
(``data.root=skimage:train``). scikit-image is needed only then
(``pip install -e '.[dev]'``); it is never imported, its files are read
directly.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import time
from collections import OrderedDict
from pathlib import Path

import cv2
import numpy as np

from siamtrack.data.sequence import FrameReadError, read_frame
from siamtrack.image_files import IMAGE_SUFFIXES, is_image_file, natural_key

PACKAGED_PREFIX = "skimage:"

#: scikit-image's real photographs (file stems under ``skimage/data``) by use. The stereo pair
#: motorcycle_left/right shows one scene, so both halves are in one split. Left out: the synthetic
#: images (chessboard, color, phantom, logo, horse) and the tiny or odd files.
PHOTO_SPLITS: dict[str, tuple[str, ...]] = {
    "train": ("hubble_deep_field", "ihc", "retina", "grass", "page", "text", "cell", "clock_motion"),
    "val": ("astronaut", "motorcycle_left", "motorcycle_right", "brick", "moon"),
    "eval": ("coffee", "rocket", "chelsea", "camera", "coins", "gravel"),
}


def list_images(root: str | Path) -> list[str]:
    """Image files under ``root``, recursively, as natural-sorted relative POSIX paths.

    Raises:
        FileNotFoundError: if ``root`` is not a folder.
        ValueError: if it holds no image file (naming the folder and the suffixes looked for).
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"photo folder not found: {root} (give data.root=<folder of photos> or "
                                f"{PACKAGED_PREFIX}<split>, split one of {sorted(PHOTO_SPLITS)})")
    found = []
    for folder, dirs, files in os.walk(root):
        dirs.sort()
        rel = Path(folder).relative_to(root)
        found += [(rel / f).as_posix() for f in files if is_image_file(f)]
    if not found:
        raise ValueError(f"no image files ({', '.join(IMAGE_SUFFIXES)}, any case) in {root} or its subfolders")
    return sorted(found, key=natural_key)


def packaged_folder() -> Path:
    """scikit-image's ``data`` folder, found without importing scikit-image.

    Raises:
        ModuleNotFoundError: if scikit-image is not installed, saying how to install it.
    """
    spec = importlib.util.find_spec("skimage")
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError("the packaged photos (skimage:<split>) come with scikit-image, which is not "
                                  "installed: pip install -e '.[dev]' (or pip install 'scikit-image>=0.21')")
    return Path(list(spec.submodule_search_locations)[0]) / "data"


def packaged_photos(split: str) -> list[Path]:
    """The files of packaged split ``split`` (in :data:`PHOTO_SPLITS` order).

    Raises:
        ValueError: on an unknown split.
        FileNotFoundError: if this scikit-image lacks one of the photos (naming it).
    """
    if split not in PHOTO_SPLITS:
        raise ValueError(f"unknown photo split {split!r}; expected one of {sorted(PHOTO_SPLITS)}")
    folder = packaged_folder()
    files = []
    for stem in PHOTO_SPLITS[split]:
        hits = [folder / f"{stem}{ext}" for ext in (".png", ".jpg") if (folder / f"{stem}{ext}").is_file()]
        if not hits:
            raise FileNotFoundError(f"packaged photo {stem!r} (split {split}) is missing from {folder}; "
                                    f"this scikit-image is too old or trimmed: pip install 'scikit-image>=0.21'")
        files.append(hits[0])
    return files


def split_of(root: str) -> str | None:
    """The packaged split a root names (``"skimage:train"`` → ``"train"``), or ``None`` for a folder."""
    return root[len(PACKAGED_PREFIX):] if str(root).startswith(PACKAGED_PREFIX) else None


def _reduction(shape: tuple[int, int], max_side: int, jpeg: bool) -> int:
    """JPEG DCT downscale factor (1, 2, 4 or 8) that still leaves the longest side >= ``max_side``."""
    if not jpeg:
        return 1
    k = 1
    while k < 8 and max(shape) / (2 * k) >= max_side:
        k *= 2
    return k


_REDUCED = {2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4, 8: cv2.IMREAD_REDUCED_COLOR_8}


def _canonical(path: Path, shape: tuple[int, int], max_side: int, full: np.ndarray | None = None) -> np.ndarray:
    """The photo as the library holds it: decoded (a big JPEG at reduced DCT scale), longest side <= ``max_side``.

    A pure function of the file, its full-size ``shape`` and ``max_side``, so
    the start-up decode and a worker's later one give the same pixels.
    """
    data = np.fromfile(str(path), np.uint8)
    k = _reduction(shape, max_side, bytes(data[:3]) == b"\xff\xd8\xff")
    if k > 1:
        image = cv2.imdecode(data, _REDUCED[k])
    else:
        image = full if full is not None else cv2.imdecode(data, cv2.IMREAD_COLOR)
    if image is None:
        raise FrameReadError(f"cannot decode image file (corrupt or not an image): {path}")
    h, w = image.shape[:2]
    if max(h, w) > max_side:
        s = max_side / max(h, w)
        image = cv2.resize(image, (max(1, round(w * s)), max(1, round(h * s))), interpolation=cv2.INTER_AREA)
    image.flags.writeable = False  # shared by every pair: a paste onto it would corrupt later pairs
    return image


def _pyramid(image: np.ndarray, smallest: int = 24) -> list[np.ndarray]:
    """``image`` and its successive halvings (``INTER_AREA``) down to a shorter side of ``smallest``, read-only."""
    levels = [image]
    while min(levels[-1].shape[:2]) >= 2 * smallest:
        h, w = levels[-1].shape[:2]
        half = cv2.resize(levels[-1], (w // 2, h // 2), interpolation=cv2.INTER_AREA)
        half.flags.writeable = False
        levels.append(half)
    return levels


class PhotoLibrary:
    """Decoded photos by index, with their names.

    Args:
        root: A folder (searched recursively) or ``skimage:<split>``.
        max_side: Longest side photos are kept at (bigger ones are downscaled once, at load).
        strict: Fail on a file that does not decode instead of skipping it
            (always on for ``skimage:<split>``).
        cache_size: Photos kept decoded per process (least recently used go).

    Attributes:
        root: As given.
        names: Photo names: relative paths for a folder, file stems for a packaged split.
        paths: Their files.
        skipped: ``(path, reason)`` of the files that did not decode.
        summary: One line: what was read and skipped.

    Raises:
        FileNotFoundError: if the folder is missing.
        ValueError: if it holds no image file or no readable one (naming it).
        FrameReadError: with ``strict``, on the first file that does not decode (naming it).
    """

    def __init__(self, root: str | Path, max_side: int = 640, strict: bool = False, cache_size: int = 256):
        self.root, self.max_side, self.cache_size = str(root), int(max_side), int(cache_size)
        if self.max_side < 16:
            raise ValueError(f"max_side must be at least 16 px, got {max_side}")
        split = split_of(self.root)
        if split is not None:
            files = packaged_photos(split)
            names = [f.stem for f in files]
            strict = True
        else:
            rel = list_images(root)
            files, names = [Path(root) / r for r in rel], rel
        self._cache: OrderedDict[int, list[np.ndarray]] = OrderedDict()  # index -> pyramid
        start = time.perf_counter()
        self.names, self.paths, self.shapes, self.skipped = [], [], [], []
        for name, path in zip(names, files):
            try:
                full = read_frame(path)
            except (FrameReadError, FileNotFoundError) as err:
                if strict:
                    raise
                self.skipped.append((str(path), str(err)))
                continue
            self.shapes.append(full.shape[:2])
            self.names.append(name)
            self.paths.append(path)
            if len(self._cache) < self.cache_size:
                self._cache[len(self.names) - 1] = _pyramid(_canonical(path, full.shape[:2], self.max_side, full))
        skipped = ""
        if self.skipped:
            shown = ", ".join(Path(p).name for p, _ in self.skipped[:5]) + (" ..." if len(self.skipped) > 5 else "")
            skipped = f"; skipped {len(self.skipped)} unreadable: {shown}"
        self.summary = (f"photos {self.root}: {len(self.names)} of {len(files)} files used (longest side "
                        f"<= {self.max_side} px, checked in {time.perf_counter() - start:.1f} s){skipped}")
        if not self.names:
            raise ValueError(f"no readable photo in {self.root}: all {len(files)} image files failed to decode "
                             f"(first: {self.skipped[0][1]})")

    def __len__(self) -> int:
        return len(self.names)

    def _levels(self, index: int) -> list[np.ndarray]:
        hit = self._cache.get(index)
        if hit is not None:
            self._cache.move_to_end(index)
            return hit
        levels = _pyramid(_canonical(self.paths[index], self.shapes[index], self.max_side))
        self._cache[index] = levels
        if len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return levels

    def image(self, index: int) -> np.ndarray:
        """Photo ``index``, ``[H, W, 3]`` uint8 BGR, read-only (decoded once per process, then cached)."""
        return self._levels(index)[0]

    def window(self, index: int, x: int, y: int, w: int, h: int, size: tuple[int, int]) -> np.ndarray:
        """The window ``(x, y, w, h)`` of photo ``index`` (its pixels) resized to ``size = (width, height)``.

        A big reduction starts from the photo's pyramid level closest above
        the output size (halved photos, cached with it), so it costs about the
        output's area rather than the window's.

        Returns:
            ``[height, width, 3]`` uint8 BGR (a new array).
        """
        levels = self._levels(index)
        k = 0
        while k + 1 < len(levels) and w >> (k + 1) >= size[0] and h >> (k + 1) >= size[1]:
            k += 1
        img = levels[k]
        x0, y0 = x >> k, y >> k
        x1, y1 = max(x0 + 1, min((x + w) >> k, img.shape[1])), max(y0 + 1, min((y + h) >> k, img.shape[0]))
        crop = img[y0:y1, x0:x1]
        shrink = crop.shape[1] > size[0] or crop.shape[0] > size[1]
        return cv2.resize(crop, size, interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)

    def __getstate__(self) -> dict:
        # Worker processes (spawn) decode what they use themselves instead of receiving every photo.
        state = dict(self.__dict__)
        state["_cache"] = OrderedDict()
        return state


def benchmark_record(sequences: list, split: str | None, root: str | None = None) -> dict:
    """What a photo benchmark was cut from, for a results file.

    Args:
        sequences: The benchmark's clips (their ``meta`` as :func:`~siamtrack.data.sequences.photo_benchmark` sets it).
        split: The packaged split used (``None`` with ``root``).
        root: The folder used instead of a packaged split.

    Returns:
        ``{"split", "root", "photos": {name: sha1[:12]} of the library, "used": names any clip used,
        "splits": PHOTO_SPLITS, "clips": {clip name: meta}}``.
    """
    files = [Path(root) / r for r in list_images(root)] if root else packaged_photos(split)
    names = list_images(root) if root else [f.stem for f in files]
    used = sorted({n for seq in sequences for n in seq.meta.get("photos", ())})
    return {"split": None if root else split, "root": str(root) if root else None,
            "photos": {n: hashlib.sha1(f.read_bytes()).hexdigest()[:12] for n, f in zip(names, files)},
            "used": used, "splits": {k: list(v) for k, v in PHOTO_SPLITS.items()},
            "clips": {seq.name: seq.meta for seq in sequences}}


def describe_splits() -> str:
    """The packaged photo splits as printable lines (``split: photo, photo, ...``)."""
    uses = {"train": "may be trained on", "val": "for choosing settings", "eval": "photo benchmark only"}
    return "\n".join(f"{split:>5} ({uses[split]}): {', '.join(names)}" for split, names in PHOTO_SPLITS.items())


__all__ = ["PHOTO_SPLITS", "PhotoLibrary", "list_images", "packaged_photos", "describe_splits", "split_of",
           "benchmark_record"]
