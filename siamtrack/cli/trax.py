"""``siamtrack-trax``: serve an exported bundle as a TraX tracker (VOT toolkit).

::

    siamtrack-trax bundle=/abs/path/exported/<name>

The process speaks the TraX protocol (the ``vot-trax`` package, optional extra
``siamtrack[trax]``) on the streams the client gives it: stdin/stdout, the VOT
toolkit's default, or the TCP port in ``TRAX_SOCKET`` (``socket = true`` in
``trackers.ini``). libtrax picks the transport; nothing here chooses it.

- **Regions in**: rectangles and polygons. A polygon becomes its axis-aligned
  bounding box (``min``/``max`` of its points), as siamtrack's VOT reader
  (:func:`siamtrack.data.readers.parse_boxes`) converts polygon ground truth.
- **Regions out**: rectangles ``(x, y, w, h)``, with the tracker's raw score in
  the object property ``confidence`` on every frame after the first (the key
  the VOT toolkit's Python integration uses). libtrax writes rectangles with
  four decimals, so that is the precision a client receives.
- **Images**: ``path`` (files, what the VOT toolkit sends), ``memory`` (raw
  RGB or 8-bit grey) and ``buffer`` (encoded JPEG/PNG); ``color`` channel only.
  Files and buffers are decoded with OpenCV (``IMREAD_COLOR``), exactly as
  :class:`siamtrack.data.sequence.Sequence` and ``siamtrack-track`` read them.
- **Sessions**: every ``initialize`` (re)starts tracking, so the toolkit's
  re-initialisations after a failure reuse the loaded ONNX sessions. With
  ``multiobject=true`` the server announces multi-object support and runs one
  tracker per object on one shared onnxruntime session pair.
- The client's ``quit`` ends the process with status 0. A missing bundle, an
  unreadable or unsupported image, or a region that is not a rectangle or
  polygon ends it with status 1 and a one-line message on stderr (also sent to
  the client as the quit reason). stdout carries the protocol only: logging
  goes to stderr.
- The client's messages reach libtrax only whole (:mod:`siamtrack.cli.trax_guard`):
  a client that closes the stream or resets the connection in the middle of a
  message, goes silent in one for ``message_timeout_s`` (60) or sends one
  larger than ``max_message_mb`` (256) ends the session with status 1 and a
  one-line reason, where vot-trax's own reader would spin and crash.

``backend=<name>`` picks the backend (``configs/backend/<name>.yaml``; default
``onnxruntime``). Runs on the torch-free runtime (numpy + cv2 + onnxruntime) only.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Callable, NoReturn

import cv2
import numpy as np
from omegaconf import OmegaConf

from siamtrack.cli._hydra import run_hydra
from siamtrack.cli.trax_guard import open_server
from siamtrack.geometry import validate_box
from siamtrack.runtime import BundleError, Tracker, load_bundle_meta
from siamtrack.runtime.settings import app_backend, bundle_tracker_factory

try:
    import trax
    import trax.server
except ImportError:  # optional extra (siamtrack[trax]); the app names the install line when it starts
    trax = None

__all__ = ["TraxInputError", "decode_image", "region_to_box", "serve", "main"]

log = logging.getLogger("siamtrack.trax")

_USAGE = "usage: siamtrack-trax bundle=/absolute/path/to/exported/<name> [multiobject=true] [threads=1]"
_INSTALL = "siamtrack-trax needs the vot-trax package: pip install 'siamtrack[trax]' (or pip install 'vot-trax>=4')"

#: The guard's settings (``configs/trax.yaml``): key -> (default, what it is).
_GUARD_SETTINGS = {"max_message_mb": (256, "largest client message in MiB"),
                   "message_timeout_s": (60, "longest silence in the middle of a message, in seconds")}


class TraxInputError(ValueError):
    """Something the client sent that this server cannot track on (named in the message)."""


def region_to_box(region) -> np.ndarray:
    """A TraX rectangle or polygon as an ``(x, y, w, h)`` box.

    Args:
        region: ``trax.Rectangle`` or ``trax.Polygon`` (anything with
            ``type`` ``"rectangle"`` and ``bounds()``, or ``"polygon"`` and
            iteration over ``(x, y)`` points).

    Returns:
        ``[4]`` float64; a polygon gives its axis-aligned bounding box.

    Raises:
        TraxInputError: for another region type (special, mask) or a box
            with non-positive width or height.
    """
    kind = getattr(region, "type", None)
    if kind == "rectangle":
        box = np.asarray(region.bounds(), dtype=np.float64)
    elif kind == "polygon":
        points = np.asarray(list(region), dtype=np.float64).reshape(-1, 2)
        low, high = points.min(axis=0), points.max(axis=0)
        box = np.concatenate([low, high - low])
    else:
        raise TraxInputError(f"initialization region is a {kind or type(region).__name__} region; "
                             "siamtrack-trax accepts rectangles and polygons")
    try:
        return validate_box(box, f"initialization {kind}")
    except ValueError as err:
        raise TraxInputError(str(err)) from err


def decode_image(image) -> np.ndarray:
    """A TraX image as an ``[H, W, 3]`` uint8 BGR frame.

    Args:
        image: ``trax.FileImage`` (``path``), ``trax.MemoryImage`` (``memory``,
            RGB or 8-bit grey) or ``trax.BufferImage`` (``buffer``, JPEG/PNG bytes).

    Returns:
        ``[H, W, 3]`` uint8 BGR (grey memory images are expanded to three channels).

    Raises:
        TraxInputError: for a URL or 16-bit image, or a file/buffer OpenCV cannot decode.
    """
    kind = image.type()
    if kind == "path":
        path = image.path()
        frame = cv2.imread(path, cv2.IMREAD_COLOR)
        if frame is None:
            reason = "no such file" if not Path(path).is_file() else "OpenCV cannot decode it"
            raise TraxInputError(f"cannot read image {path}: {reason}")
        return frame
    if kind == "buffer":
        data = np.frombuffer(image.buffer(), dtype=np.uint8)
        frame = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
        if frame is None:
            raise TraxInputError(f"cannot decode the {data.size}-byte image buffer (JPEG or PNG expected)")
        return frame
    if kind == "memory":
        array = image.array()
        if array.dtype != np.uint8:
            raise TraxInputError(f"memory image of dtype {array.dtype} is not supported; send 8-bit RGB or grey")
        if array.shape[2] == 1:
            return cv2.cvtColor(np.ascontiguousarray(array[:, :, 0]), cv2.COLOR_GRAY2BGR)
        return cv2.cvtColor(array, cv2.COLOR_RGB2BGR)  # TraX memory images are RGB
    raise TraxInputError(f"{kind} images are not supported; send path, memory or buffer images")


def _colour_frame(request) -> np.ndarray:
    """The ``color`` channel of a request, decoded."""
    if "color" not in (request.image or {}):
        raise TraxInputError(f"{request.type} message carries no color image "
                             f"(channels: {sorted(request.image or {})})")
    return decode_image(request.image["color"])


def _rectangle(box: np.ndarray):
    return trax.Rectangle.create(*(float(v) for v in box))


def serve(server, make_tracker: Callable[[], Tracker], multiobject: bool = False) -> int:
    """Answer TraX requests until the client quits.

    Args:
        server: A connected ``trax.server.Server`` (or anything with its
            ``wait()``/``status(objects, properties)`` interface).
        make_tracker: Builds a fresh tracker; called once per object on every
            ``initialize``.
        multiobject: Accept several objects in ``initialize``.

    Returns:
        Frames answered, ``initialize`` messages included.

    Raises:
        TraxInputError: for a frame before ``initialize``, new objects in a
            ``frame`` message, several objects without ``multiobject``, or a
            bad region or image (see :func:`region_to_box`, :func:`decode_image`).
        ValueError: from the tracker (e.g. a box wholly outside the frame).
    """
    trackers: list[Tracker] = []
    answered = 0
    while True:
        request = server.wait()
        if request.type == "quit":
            return answered
        if request.type == "initialize":
            objects = list(request.objects or [])
            if not objects:
                raise TraxInputError("initialize carries no object to track")
            if len(objects) > 1 and not multiobject:
                raise TraxInputError(f"initialize carries {len(objects)} objects; this server tracks one "
                                     "(start it with multiobject=true for several)")
            boxes = [region_to_box(region) for region, _ in objects]
            frame = _colour_frame(request)
            trackers = [make_tracker() for _ in boxes]
            for tracker, box in zip(trackers, boxes):
                tracker.init(frame, box)
            server.status([(_rectangle(box), {}) for box in boxes])
        elif request.type == "frame":
            if not trackers:
                raise TraxInputError("frame message before initialize")
            if request.objects:
                raise TraxInputError("new objects in a frame message are not supported; send initialize")
            frame = _colour_frame(request)
            results = [tracker.update(frame) for tracker in trackers]
            server.status([(_rectangle(box), {"confidence": repr(float(score))}) for box, score in results])
        else:
            raise TraxInputError(f"unexpected TraX message {request.type!r}")
        answered += 1


def _bundle_path(bundle: str) -> Path:
    """``bundle`` as a path, with a hint when a relative one is missing (the toolkit runs in a temp folder)."""
    path = Path(bundle)
    if not path.is_absolute() and not path.exists():
        raise BundleError(f"bundle folder {bundle} does not exist (relative to {Path.cwd()}); the VOT toolkit "
                          "starts trackers in a temporary folder, so give bundle= an absolute path")
    return path


def _fail(server, reason: str) -> NoReturn:
    """End the session with ``reason`` (the client shows it) and exit with status 1, ``reason`` on stderr."""
    message = f"siamtrack-trax: error: {reason}"
    try:
        server.quit(reason=message)
    except trax.TraxException:
        pass  # the client is gone; stderr still gets the message
    raise SystemExit(message)


def _positive(value, key: str, what: str) -> float:
    """``value`` as a float if it is a finite number > 0, else :class:`SystemExit` naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < float("inf"):
        raise SystemExit(f"siamtrack-trax: error: {key}={value!r} must be a number > 0 ({what})")
    return float(value)


def _serve(cfg) -> None:
    """Hydra task: see the module docstring."""
    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:
        raise SystemExit(f"siamtrack-trax: error: missing required setting(s) {', '.join(missing)}; {_USAGE}")
    if trax is None:
        raise SystemExit(f"siamtrack-trax: error: {_INSTALL}")
    # Load and verify the bundle before the handshake, so a bad one fails with no half-open session.
    try:
        bundle = _bundle_path(str(cfg.bundle))
        meta = load_bundle_meta(bundle)
        # One session pair for every object and re-initialisation; an unknown head type fails here,
        # not at the first initialize.
        make_tracker = bundle_tracker_factory(bundle, meta=meta, **app_backend(cfg))
    except ValueError as err:  # BundleError is one
        raise SystemExit(f"siamtrack-trax: error: {err}") from err

    limits = {key: _positive(cfg.get(key, default), key, what) for key, (default, what) in _GUARD_SETTINGS.items()}
    name = cfg.get("name") or bundle.resolve().name
    try:
        server, guard = open_server(
            int(limits["max_message_mb"] * 2 ** 20), limits["message_timeout_s"],
            region_formats=[trax.Region.RECTANGLE, trax.Region.POLYGON],
            image_formats=[trax.Image.PATH, trax.Image.MEMORY, trax.Image.BUFFER], image_channels=["color"],
            tracker_name=name, tracker_family="siamtrack",
            tracker_description=f"siamtrack {meta.family} bundle ({meta.head.type} head)",
            multiobject=bool(cfg.multiobject))
    except (trax.TraxException, ConnectionError) as err:  # e.g. TRAX_SOCKET names a port nobody listens on
        raise SystemExit(f"siamtrack-trax: error: cannot open the TraX connection: {err}") from err
    log.info("serving bundle %s (%s, %s head) over TraX", bundle, meta.family, meta.head.type)
    try:
        answered = serve(server, make_tracker, multiobject=bool(cfg.multiobject))
    except trax.TraxException as err:  # the client broke the protocol
        _fail(server, f"TraX connection failed: {guard.failure or err}")
    except ValueError as err:  # TraxInputError or the tracker refusing the input
        _fail(server, str(err))
    if guard.failure:  # the guard ended the session: the client left or misbehaved
        _fail(server, f"TraX connection failed: {guard.failure}")
    log.info("client quit after %d frames", answered)


def main() -> None:
    """Console-script entry point (``siamtrack-trax``)."""
    run_hydra(_serve, "trax")


if __name__ == "__main__":
    main()
