"""Procedural scene rendering: textures, cluttered backgrounds and target sprites.

Numpy + cv2 only (no torch), so the synthetic benchmark can be built by the
torch-free evaluation code. Every function draws its randomness from the
``numpy.random.Generator`` it is given, which keeps samples a pure function of
their seed. Images are ``uint8`` BGR, as cv2 and the runtime expect.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

TEXTURE_KINDS = ("noise", "stripes", "checks", "gradient", "blobs")
SHAPE_KINDS = ("ellipse", "polygon", "rectangle", "composite")


def random_color(rng: np.random.Generator) -> np.ndarray:
    """A saturated-or-not random BGR colour, ``[3]`` float32 in 0..255."""
    hsv = np.array([[[rng.uniform(0, 180), rng.uniform(40, 255), rng.uniform(40, 255)]]], np.float32)
    return cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2BGR)[0, 0].astype(np.float32)


def noise_field(rng: np.random.Generator, h: int, w: int, cell: float) -> np.ndarray:
    """Smooth value noise with features about ``cell`` pixels wide.

    Returns:
        ``[h, w]`` float32 in ``[0, 1]``.
    """
    gh, gw = max(2, int(math.ceil(h / cell)) + 1), max(2, int(math.ceil(w / cell)) + 1)
    grid = rng.random((gh, gw), dtype=np.float32)
    return cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC).clip(0.0, 1.0)


def pattern(rng: np.random.Generator, h: int, w: int, kind: str) -> np.ndarray:
    """A scalar pattern in ``[0, 1]`` of the given texture ``kind``, ``[h, w]`` float32."""
    if kind == "noise":
        field = noise_field(rng, h, w, rng.uniform(3, 12))
        return 0.6 * field + 0.4 * noise_field(rng, h, w, rng.uniform(1.5, 3))
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    angle = rng.uniform(0, math.pi)
    u = xx * math.cos(angle) + yy * math.sin(angle)
    if kind == "stripes":
        period = rng.uniform(4, 16)
        return 0.5 + 0.5 * np.sin(2 * math.pi * u / period + rng.uniform(0, 2 * math.pi))
    if kind == "checks":
        period = rng.uniform(4, 14)
        v = -xx * math.sin(angle) + yy * math.cos(angle)
        return ((np.floor(u / period) + np.floor(v / period)) % 2).astype(np.float32)
    if kind == "gradient":
        span = max(float(u.max() - u.min()), 1.0)
        return (u - u.min()) / span
    if kind == "blobs":
        return (noise_field(rng, h, w, rng.uniform(4, 10)) > rng.uniform(0.4, 0.6)).astype(np.float32)
    raise ValueError(f"unknown texture kind {kind!r}; expected one of {TEXTURE_KINDS}")


def texture(rng: np.random.Generator, h: int, w: int, kind: str | None = None) -> np.ndarray:
    """A two- or three-colour texture of ``kind`` (random when ``None``).

    Returns:
        ``[h, w, 3]`` uint8 BGR.
    """
    kind = kind or TEXTURE_KINDS[rng.integers(len(TEXTURE_KINDS))]
    t = pattern(rng, h, w, kind)[..., None]
    c0, c1 = random_color(rng), random_color(rng)
    img = c0 * (1 - t) + c1 * t
    if rng.random() < 0.5:  # a third colour through a second, smoother pattern
        t2 = noise_field(rng, h, w, rng.uniform(6, 20))[..., None] * rng.uniform(0.2, 0.6)
        img = img * (1 - t2) + random_color(rng) * t2
    return img.clip(0, 255).astype(np.uint8)


def shape_mask(rng: np.random.Generator, h: int, w: int, kind: str | None = None) -> np.ndarray:
    """An anti-aliased object mask that touches all four sides of its ``h × w`` box.

    Returns:
        ``[h, w]`` float32 alpha in ``[0, 1]``.
    """
    kind = kind or SHAPE_KINDS[rng.integers(len(SHAPE_KINDS))]
    ss = 4  # draw 4× larger then shrink: cheap anti-aliasing
    canvas = np.zeros((h * ss, w * ss), np.uint8)
    if kind == "ellipse":
        cv2.ellipse(canvas, (w * ss // 2, h * ss // 2), (w * ss // 2, h * ss // 2), 0, 0, 360, 255, -1)
    elif kind == "rectangle":
        canvas[:] = 255
    elif kind == "polygon":
        n = int(rng.integers(3, 9))
        ang = np.sort(rng.uniform(0, 2 * math.pi, n))
        rad = rng.uniform(0.6, 1.0, n)
        pts = np.stack([np.cos(ang) * rad, np.sin(ang) * rad], 1)
        pts = (pts - pts.min(0)) / np.maximum(pts.max(0) - pts.min(0), 1e-6)
        pts = (pts * [w * ss - 1, h * ss - 1]).astype(np.int32)
        cv2.fillPoly(canvas, [pts], 255)
    elif kind == "composite":  # a body plus one or two attached parts
        cv2.ellipse(canvas, (w * ss // 2, h * ss // 2), (w * ss // 3, h * ss // 2), 0, 0, 360, 255, -1)
        for _ in range(int(rng.integers(1, 3))):
            x0, y0 = int(rng.uniform(0, 0.5) * w * ss), int(rng.uniform(0, 0.5) * h * ss)
            cv2.rectangle(canvas, (x0, y0), (x0 + w * ss // 2, y0 + h * ss // 2), 255, -1)
    else:
        raise ValueError(f"unknown shape kind {kind!r}; expected one of {SHAPE_KINDS}")
    return cv2.resize(canvas, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0


@dataclass
class Sprite:
    """A textured object: colours ``[h, w, 3]`` uint8 and alpha ``[h, w]`` float32."""

    rgb: np.ndarray
    alpha: np.ndarray
    texture_kind: str

    @property
    def size(self) -> tuple[int, int]:
        """``(w, h)`` of the sprite canvas."""
        return self.rgb.shape[1], self.rgb.shape[0]


def random_sprite(rng: np.random.Generator, w: int, h: int, texture_kind: str | None = None) -> Sprite:
    """A target-like object of canvas size ``w × h`` with its own texture and edge."""
    w, h = max(int(round(w)), 4), max(int(round(h)), 4)
    kind = texture_kind or TEXTURE_KINDS[rng.integers(len(TEXTURE_KINDS))]
    rgb = texture(rng, h, w, kind)
    alpha = shape_mask(rng, h, w)
    if rng.random() < 0.5:  # a darker or lighter rim, as real objects often have
        rim = alpha - cv2.erode(alpha, np.ones((3, 3), np.uint8), iterations=int(rng.integers(1, 3)))
        rgb = (rgb * (1 - rim[..., None]) + random_color(rng) * rim[..., None]).astype(np.uint8)
    return Sprite(rgb, alpha, kind)


def sprite_matrix(sprite: Sprite, center: tuple[float, float], scale_xy: tuple[float, float],
                  angle_deg: float) -> np.ndarray:
    """Affine map (``[2, 3]``) from sprite pixels to frame pixels.

    The sprite is scaled by ``scale_xy``, rotated by ``angle_deg`` about its
    centre and moved so its centre lands on ``center`` (continuous coordinates).
    """
    w, h = sprite.size
    a = math.radians(angle_deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    lin = rot @ np.diag(scale_xy)
    # Sprite pixel centre (w/2, h/2) in continuous coords maps to `center`.
    offset = np.asarray(center) - lin @ np.array([w / 2.0, h / 2.0])
    # cv2 works on pixel indices (centre of pixel i at i): shift by 0.5 on both sides.
    offset = offset + lin @ np.array([0.5, 0.5]) - 0.5
    return np.hstack([lin, offset[:, None]])


def paste(frame: np.ndarray, sprite: Sprite, matrix: np.ndarray, opacity: float = 1.0) -> np.ndarray | None:
    """Alpha-blend ``sprite`` into ``frame`` in place through the affine ``matrix``.

    Only the region the sprite covers is warped, which keeps large frames cheap.

    Returns:
        The tight ``(x, y, w, h)`` box of the pasted object (alpha > 0.5) in
        frame coordinates, or ``None`` when it falls wholly outside the frame.
    """
    fh, fw = frame.shape[:2]
    w, h = sprite.size
    corners = np.array([[0, 0, 1], [w, 0, 1], [0, h, 1], [w, h, 1]], np.float64) - [0.5, 0.5, 0]
    pts = corners @ matrix.T
    x0, y0 = np.floor(pts.min(0)).astype(int) - 1
    x1, y1 = np.ceil(pts.max(0)).astype(int) + 2
    cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, fw), min(y1, fh)
    if cx1 <= cx0 or cy1 <= cy0:
        return None
    local = matrix.copy()
    local[:, 2] -= [cx0, cy0]
    size = (cx1 - cx0, cy1 - cy0)
    rgb = cv2.warpAffine(sprite.rgb, local, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    alpha = cv2.warpAffine(sprite.alpha, local, size, flags=cv2.INTER_LINEAR, borderValue=0.0) * opacity
    roi = frame[cy0:cy1, cx0:cx1]
    a = alpha[..., None]
    roi[:] = (roi * (1 - a) + rgb * a).astype(np.uint8)
    ys, xs = np.nonzero(alpha > 0.5 * opacity)
    if len(xs) == 0:
        return None
    return np.array([cx0 + xs.min(), cy0 + ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1], np.float64)


def background(rng: np.random.Generator, h: int, w: int, clutter: int) -> np.ndarray:
    """A cluttered background: multi-scale colour noise, a gradient and ``clutter`` shapes.

    Returns:
        ``[h, w, 3]`` uint8 BGR.
    """
    base = texture(rng, h, w, TEXTURE_KINDS[rng.integers(len(TEXTURE_KINDS))]).astype(np.float32)
    fine = noise_field(rng, h, w, rng.uniform(8, 40))[..., None]
    img = base * (0.6 + 0.4 * fine) * rng.uniform(0.6, 1.1)
    if rng.random() < 0.5:  # a repeated pattern over part of the scene
        mask = noise_field(rng, h, w, rng.uniform(60, 160))[..., None] > 0.6
        img = np.where(mask, texture(rng, h, w, "checks" if rng.random() < 0.5 else "stripes"), img)
    img = img.clip(0, 255).astype(np.uint8)
    for _ in range(clutter):
        side = rng.uniform(8, 90)
        ar = math.exp(rng.uniform(-1, 1))
        sprite = random_sprite(rng, side * math.sqrt(ar), side / math.sqrt(ar))
        m = sprite_matrix(sprite, (rng.uniform(0, w), rng.uniform(0, h)), (1.0, 1.0), rng.uniform(0, 360))
        paste(img, sprite, m)
    return img


def photometric(image: np.ndarray, gain: float, bias: float, cast: np.ndarray | None = None) -> np.ndarray:
    """``image · gain (· cast per channel) + bias``, clipped, as uint8."""
    scale = gain * (cast if cast is not None else np.ones(3, np.float32))
    return np.clip(image.astype(np.float32) * scale.astype(np.float32) + bias, 0, 255).astype(np.uint8)
