"""Kernelised correlation filter on HOG features (KCF, Henriques et al., TPAMI 2015), numpy + cv2 only.

The classifier is a Gaussian-kernel ridge regression trained on *every cyclic
shift* of one padded window around the target. Because the data matrix of all
cyclic shifts is circulant, the kernel matrix is circulant too and the dual
ridge-regression solution diagonalises in the Fourier domain:

    alphaf = yf / (kf_xx + lambda),        response = ifft2(alphaf * kf_xz),

where ``yf`` is the FFT of a Gaussian-shaped regression target peaked at zero
shift and ``kf_ab`` the FFT of the kernel correlation of feature maps ``a``
and ``b`` (:func:`gaussian_correlation`). Training and detection cost a few
FFTs of the ``[Hc, Wc, C]`` feature map, element-wise products and no matrix
inversions.

Features are histograms of oriented gradients (:func:`hog_features`) computed
on a square-root gamma-normalised image with cells of ``cell_size`` pixels, 9
unsigned orientation bins and 2×2-cell block normalisation, all vectorised.

Scale is searched with a pyramid of windows (``scale_steps``) around the last
position; the scale with the highest (penalised) peak wins, the peak is
refined to sub-cell precision with parabolas and the model (``alphaf`` and the
template features) is linearly interpolated with learning rate ``interp``.

Coordinates follow :mod:`siamtrack.geometry`: pixel ``i`` covers ``[i, i + 1)``.
"""

from __future__ import annotations

import functools
from typing import Sequence

import cv2
import numpy as np

from siamtrack.geometry import box_center
from siamtrack.runtime.classical._image import patch, subpixel_offset
from siamtrack.runtime.frames import validate_frame, validate_init

__all__ = ["DEFAULT_SCALE_STEPS", "KernelHOGTracker", "gaussian_correlation", "gaussian_labels", "hog_features",
           "cosine_window"]

#: Relative window sizes searched each frame (the defaults of the issue: 0.96³ … 1.05² · 1.1 …).
DEFAULT_SCALE_STEPS: tuple[float, ...] = (0.8847, 0.9216, 0.96, 1.0, 1.05, 1.1025, 1.21275, 1.2734)

NUM_ORIENTATIONS = 9
_EPS = 1e-4  # block-normalisation regulariser (squared-norm units of a gradient histogram)


# ------------------------------------------------------------------------------------------- HOG
def _gradients(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference gradient magnitude and unsigned orientation.

    Colour images take, per pixel, the gradient of the channel with the largest
    magnitude (Dalal & Triggs), which keeps colour edges between equally
    bright regions.

    Args:
        image: ``[H, W]`` or ``[H, W, 3]`` float32.

    Returns:
        ``(magnitude [H, W], orientation [H, W] in [0, pi))``.
    """
    gx = cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=1, borderType=cv2.BORDER_REPLICATE)  # [-1, 0, 1]
    gy = cv2.Sobel(image, cv2.CV_32F, 0, 1, ksize=1, borderType=cv2.BORDER_REPLICATE)
    h, w = image.shape[:2]
    # cartToPolar wants 2-D single-channel arrays; channels side by side are fine (element-wise).
    mag, ang = cv2.cartToPolar(gx.reshape(h, -1), gy.reshape(h, -1))  # ang in [0, 2 pi)
    if image.ndim == 3:
        mag, ang = mag.reshape(h, w, 3), ang.reshape(h, w, 3)
        # Strongest channel per pixel; chained np.where is much cheaper than take_along_axis here.
        m0, m1, m2 = mag[..., 0], mag[..., 1], mag[..., 2]
        use0 = (m0 >= m1) & (m0 >= m2)
        use1 = ~use0 & (m1 >= m2)
        mag = np.where(use0, m0, np.where(use1, m1, m2))
        ang = np.where(use0, ang[..., 0], np.where(use1, ang[..., 1], ang[..., 2]))
    # Unsigned orientation: a dark-to-bright edge and its reverse land in the same bin.
    theta = np.where(ang >= np.pi, ang - np.float32(np.pi), ang)
    return mag, np.clip(theta, 0.0, np.nextafter(np.float32(np.pi), np.float32(0)))


def _axis_votes(n_pix: int, n_cells: int, cell_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Linear votes of the pixels of one axis for their two nearest cell centres.

    Pixel ``p`` (centre ``p + 0.5``) sits at ``u = (p + 0.5) / cell - 0.5`` in
    cell coordinates, where cell centres are integers; it votes ``1 - frac(u)``
    for cell ``floor(u)`` and ``frac(u)`` for the next. Beyond the outer cell
    centres both votes go to the border cell, so every pixel's magnitude is
    counted exactly once (the border cells are not starved).

    Returns:
        ``(index [2, n_pix] int64, weight [2, n_pix] float64)``; weights sum to 1 per pixel.
    """
    u = (np.arange(n_pix) + 0.5) / cell_size - 0.5
    i0 = np.floor(u).astype(np.int64)
    f = u - i0
    i = np.clip(np.stack([i0, i0 + 1]), 0, n_cells - 1)
    return i, np.stack([1.0 - f, f])


@functools.lru_cache(maxsize=16)
def _spatial_votes(h: int, w: int, cell_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Flat cell index and weight of each pixel's four bilinear spatial votes (cached per geometry).

    Returns:
        ``(cell [4, H * W] int64 flat cell index, weight [4, H * W] float64)``.
    """
    hc, wc = h // cell_size, w // cell_size
    yi, wy = _axis_votes(h, hc, cell_size)
    xi, wx = _axis_votes(w, wc, cell_size)
    cell = (yi[:, None, :, None] * wc + xi[None, :, None, :]).reshape(4, h * w)
    weight = (wy[:, None, :, None] * wx[None, :, None, :]).reshape(4, h * w)
    cell.flags.writeable = weight.flags.writeable = False  # shared through the cache
    return cell, weight


def _cell_histograms(mag: np.ndarray, theta: np.ndarray, cell_size: int) -> np.ndarray:
    """Per-cell orientation histograms with bilinear orientation and spatial votes.

    Each pixel votes ``mag`` into its two nearest orientation bins (linear in
    the angle, bins centred at ``(b + 0.5) · pi / 9``, wrapping from bin 8 to
    bin 0) and its four nearest cell centres (bilinear in position), so the
    histograms change smoothly when the image shifts by less than a cell; the
    total of the histograms is the total gradient magnitude. All
    eight votes per pixel go through one ``np.bincount`` on flat
    ``cell · 9 + bin`` indices.

    Args:
        mag: ``[H, W]`` gradient magnitude, ``H`` and ``W`` multiples of ``cell_size``.
        theta: ``[H, W]`` orientation in ``[0, pi)``.
        cell_size: Cell side in pixels.

    Returns:
        ``[H / cell_size, W / cell_size, 9]`` float64 histograms.
    """
    h, w = mag.shape
    hc, wc = h // cell_size, w // cell_size
    nb = NUM_ORIENTATIONS
    cell, sweight = _spatial_votes(h, w, cell_size)  # [4, HW]
    ob = theta.reshape(-1).astype(np.float64) * (nb / np.pi) - 0.5
    o0 = np.floor(ob)
    of = ob - o0
    o0 = o0.astype(np.int64) % nb
    o1 = (o0 + 1) % nb
    mag = mag.reshape(-1).astype(np.float64)
    index = np.concatenate([cell * nb + o0, cell * nb + o1])  # [8, HW]
    weight = np.concatenate([sweight * (mag * (1.0 - of)), sweight * (mag * of)])  # [8, HW]
    hist = np.bincount(index.ravel(), weights=weight.ravel(), minlength=hc * wc * nb)
    return hist.reshape(hc, wc, nb)


def _block_normalise(hist: np.ndarray, clip: float = 0.2) -> np.ndarray:
    """Normalise each cell by the four 2×2-cell blocks that contain it (Felzenszwalb et al.).

    For cell ``(i, j)`` the blocks are the 2×2 groups whose top-left cell is
    ``(i - 1 + a, j - 1 + b)``, ``a, b ∈ {0, 1}``; their energies (sum of squared
    histogram entries) come from the edge-replicated energy map, so border
    cells are normalised too and the map keeps its size. Each normalised copy
    is clipped at ``clip`` (Dalal & Triggs' L2-Hys cap against single strong edges).

    Args:
        hist: ``[Hc, Wc, 9]`` cell histograms.

    Returns:
        ``[Hc, Wc, 36]`` features: the 9 bins under each of the 4 normalisations.
    """
    energy = np.sum(hist * hist, axis=2)  # [Hc, Wc]
    padded = np.pad(energy, 1, mode="edge")  # [Hc + 2, Wc + 2]
    # Block energy with top-left padded cell (r, c): sum of the 2×2 padded cells from there.
    blocks = padded[:-1, :-1] + padded[1:, :-1] + padded[:-1, 1:] + padded[1:, 1:]  # [Hc + 1, Wc + 1]
    hc, wc = energy.shape
    out = []
    for a in (0, 1):
        for b in (0, 1):
            norm = 1.0 / np.sqrt(blocks[a:a + hc, b:b + wc] + _EPS)
            out.append(np.minimum(hist * norm[..., None], clip))
    return np.concatenate(out, axis=2)


def hog_features(image: np.ndarray, cell_size: int = 4, gamma: bool = True, border: int = 0) -> np.ndarray:
    """HOG feature map of a patch: sqrt gamma, 9 unsigned bins, 2×2-cell block normalisation.

    Args:
        image: ``[H, W]`` or ``[H, W, 3]`` patch, uint8 or float on the 0..255
            scale; after dropping ``border``, ``H`` and ``W`` are cropped down
            to multiples of ``cell_size``.
        cell_size: Cell side in pixels (>= 2).
        gamma: Square-root gamma compression first, which evens out the
            contrast of bright and dark regions (Dalal & Triggs).
        border: Pixels dropped on every side *after* the gradients, so the
            kept pixels' central differences see real neighbours instead of a
            replicated edge.

    Returns:
        ``[(H - 2 border) // cell_size, (W - 2 border) // cell_size, 36]``
        float64 feature map: per cell, the 9 orientation bins under each of
        the 4 block normalisations (:func:`_block_normalise`).

    Raises:
        ValueError: for a bad cell size or shape, or a patch smaller than one cell.
    """
    if int(cell_size) != cell_size or cell_size < 2:
        raise ValueError(f"cell_size must be an integer >= 2, got {cell_size!r}")
    cell_size, border = int(cell_size), int(border)
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
        raise ValueError(f"image must be [H, W] or [H, W, 3], got shape {image.shape}")
    h = ((image.shape[0] - 2 * border) // cell_size) * cell_size
    w = ((image.shape[1] - 2 * border) // cell_size) * cell_size
    if h <= 0 or w <= 0:
        raise ValueError(f"image {image.shape[:2]} (border {border}) is smaller than one {cell_size}-pixel cell")
    img = image[:h + 2 * border, :w + 2 * border].astype(np.float32) * np.float32(1.0 / 255.0)
    if gamma:
        img = np.sqrt(np.maximum(img, 0.0))
    mag, theta = _gradients(img)
    if border:
        mag, theta = mag[border:-border, border:-border], theta[border:-border, border:-border]
    return _block_normalise(_cell_histograms(mag, theta, cell_size))


# ------------------------------------------------------------------------ kernel ridge regression
def _fft(x: np.ndarray) -> np.ndarray:
    """Real FFT over the two spatial axes: ``[Hc, Wc(, C)]`` → ``[Hc, Wc // 2 + 1(, C)]`` complex."""
    return np.fft.rfft2(x, axes=(0, 1))


def _ifft(xf: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Inverse of :func:`_fft` for a real ``[Hc, Wc]`` signal."""
    return np.fft.irfft2(xf, s=shape, axes=(0, 1))


def _gaussian_correlation_f(xf: np.ndarray, x_sq: float, zf: np.ndarray, z_sq: float, sigma: float,
                            shape: tuple[int, int], n: int) -> np.ndarray:
    """:func:`gaussian_correlation` from real FFTs and squared norms (the tracker's fast path)."""
    cross = _ifft(np.sum(np.conj(xf) * zf, axis=2), shape)
    # Rounding can make the squared distance slightly negative for identical maps.
    dist = np.maximum(x_sq + z_sq - 2.0 * cross, 0.0)
    return np.exp(-dist / (sigma * sigma * n))


def gaussian_correlation(x: np.ndarray, z: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian kernel between ``x`` and every cyclic shift of ``z``, via the FFT.

    ``k[s] = exp(-||x - shift(z, -s)||² / (sigma² · N))`` where
    ``shift(z, -s)[t] = z[t + s]`` (indices modulo the map size, i.e.
    ``np.roll(z, -s, axis=(0, 1))``) and ``N`` is the number of feature values
    (the KCF normalisation, which makes ``sigma`` independent of the map size).
    The cross term ``Σ_t x[t] · z[t + s]`` for all ``s`` at once is
    ``ifft2(Σ_c conj(fft2(x_c)) · fft2(z_c))``: ``Hc · Wc`` dot products in
    ``O(C · Hc · Wc · log(Hc · Wc))``.

    Args:
        x: ``[Hc, Wc, C]`` real feature map.
        z: ``[Hc, Wc, C]`` real feature map.
        sigma: Kernel bandwidth (> 0).

    Returns:
        ``[Hc, Wc]`` float64 kernel values ``k[s]`` for every shift ``s = (dy, dx)``.

    Raises:
        ValueError: for maps of different or non-3-D shapes.
    """
    x, z = np.asarray(x, dtype=np.float64), np.asarray(z, dtype=np.float64)
    if x.ndim != 3 or x.shape != z.shape:
        raise ValueError(f"x and z must be [Hc, Wc, C] maps of one shape, got {x.shape} and {z.shape}")
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0, got {sigma}")
    return _gaussian_correlation_f(_fft(x), float(np.sum(x * x)), _fft(z), float(np.sum(z * z)), sigma,
                                   x.shape[:2], x.size)


def gaussian_labels(shape: tuple[int, int], sigma: float) -> np.ndarray:
    """Gaussian regression target peaked at zero shift, wrapped around the map.

    ``y[s] = exp(-|s|² / (2 sigma²))`` with ``s`` the shift of minimal size
    modulo ``shape`` (so ``y[0, 0] = 1`` and ``y[-1, 0] = y[1, 0]``): the
    classifier answers 1 for the unshifted window and decays with the shift.

    Args:
        shape: ``(Hc, Wc)``.
        sigma: Bandwidth in cells.

    Returns:
        ``[Hc, Wc]`` float64.
    """
    hc, wc = shape
    dy = (np.arange(hc) + hc // 2) % hc - hc // 2
    dx = (np.arange(wc) + wc // 2) % wc - wc // 2
    return np.exp(-(dy[:, None] ** 2 + dx[None, :] ** 2) / (2.0 * sigma * sigma))


def cosine_window(shape: tuple[int, int]) -> np.ndarray:
    """``[Hc, Wc]`` Hann window: tapers the features to 0 at the window border.

    Without it the cyclic shifts wrap the window's opposite edges together,
    which the classifier would learn as if it were image content.
    """
    return np.outer(np.hanning(shape[0]), np.hanning(shape[1]))


def _wrapped(index: int, size: int) -> int:
    """Cyclic index → signed shift in ``(-size / 2, size / 2]``."""
    return index - size if index > size // 2 else index


# ----------------------------------------------------------------------------------- tracker
class KernelHOGTracker:
    """KCF with HOG features and a scale pyramid.

    Args:
        padding: Extra context around the target: the window is ``1 + padding``
            times the target size (1.5 → 2.5×).
        cell_size: HOG cell side in template pixels (4–6 typical).
        template_size: The window is resized so that ``sqrt(width · height)`` of
            the template is about this many pixels (fixes the cost per frame
            whatever the target size); rounded so both sides are whole cells.
        lambda_: Ridge-regression regulariser.
        kernel_sigma: Gaussian kernel bandwidth (in normalised feature distance).
        output_sigma_factor: Regression target bandwidth as a fraction of the
            target size (``sigma = sqrt(w · h) · factor / cell`` in cells).
        interp: Learning rate of the linear model update (0: never adapt).
        scale_steps: Window scales searched per frame, relative to the current one.
        scale_penalty: Multiplies the peak of every scale but 1 (favours
            keeping the size, which damps scale jitter).
        scale_lr: Fraction of the winning scale change applied each frame.
        color: Take HOG gradients on the strongest colour channel (else grey).
        min_size: Smallest box side reported (pixels).

    Raises:
        ValueError: for out-of-range hyper-parameters.
    """

    def __init__(self, padding: float = 1.5, cell_size: int = 4, template_size: int = 96,
                 lambda_: float = 1e-4, kernel_sigma: float = 0.5, output_sigma_factor: float = 0.1,
                 interp: float = 0.02, scale_steps: Sequence[float] = DEFAULT_SCALE_STEPS,
                 scale_penalty: float = 0.97, scale_lr: float = 0.6, color: bool = True,
                 min_size: float = 4.0) -> None:
        if not padding > 0:
            raise ValueError(f"padding must be > 0, got {padding}")
        if int(cell_size) != cell_size or not 2 <= cell_size <= 16:
            raise ValueError(f"cell_size must be an integer in [2, 16], got {cell_size!r}")
        if not template_size >= 8 * cell_size:
            raise ValueError(f"template_size must be >= 8 cells ({8 * cell_size} px), got {template_size}")
        if not (lambda_ > 0 and kernel_sigma > 0 and output_sigma_factor > 0):
            raise ValueError("lambda_, kernel_sigma and output_sigma_factor must be > 0, got "
                             f"{lambda_}, {kernel_sigma}, {output_sigma_factor}")
        if not 0.0 <= interp <= 1.0:
            raise ValueError(f"interp must be in [0, 1], got {interp}")
        steps = np.asarray(list(scale_steps), dtype=np.float64)
        if steps.ndim != 1 or steps.size == 0 or not np.all(np.isfinite(steps) & (steps > 0)):
            raise ValueError(f"scale_steps must be positive numbers, got {list(scale_steps)!r}")
        if not (0.0 < scale_penalty <= 1.0 and 0.0 <= scale_lr <= 1.0):
            raise ValueError(f"scale_penalty must be in (0, 1] and scale_lr in [0, 1], got {scale_penalty}, {scale_lr}")
        self.padding = float(padding)
        self.cell_size = int(cell_size)
        self.template_size = int(template_size)
        self.lambda_ = float(lambda_)
        self.kernel_sigma = float(kernel_sigma)
        self.output_sigma_factor = float(output_sigma_factor)
        self.interp = float(interp)
        self.scale_steps = steps
        self.scale_penalty = float(scale_penalty)
        self.scale_lr = float(scale_lr)
        self.color = bool(color)
        self.min_size = float(min_size)
        self._center: np.ndarray | None = None  # [2] target centre, image pixels
        self._size: np.ndarray | None = None  # [2] target (w, h), image pixels
        self._model_x: np.ndarray | None = None  # [Hc, Wc, C] template features (windowed)
        self._model_xf: np.ndarray | None = None  # [Hc, Wc // 2 + 1, C] its real FFT
        self._model_x_sq = 0.0  # ||template||²
        self._model_alphaf: np.ndarray | None = None  # [Hc, Wc // 2 + 1] dual coefficients (FFT)

    # --------------------------------------------------------------------------- set-up
    def _setup(self, size: np.ndarray) -> None:
        """Fix the template geometry from the initial target size ``(w, h)``."""
        window = size * (1.0 + self.padding)
        # Template pixels per image pixel: the window's geometric mean side maps to template_size.
        ratio = self.template_size / float(np.sqrt(window[0] * window[1]))
        # Whole cells per side, even (symmetric Hann window, a well-defined "zero shift" cell); >= 8.
        cells = np.maximum(8, 2 * np.round(window * ratio / (2 * self.cell_size))).astype(int)  # [Wc, Hc]
        self._cells = (int(cells[1]), int(cells[0]))  # (Hc, Wc)
        self._tmpl_px = cells * self.cell_size  # [2] template (w, h) in template pixels
        # Exact window of the whole-cell template, aspect as rounded; it follows the target's scale.
        self._window_rel = self._tmpl_px / ratio / size  # [2] window / target per axis
        self._cos = cosine_window(self._cells)[..., None]  # [Hc, Wc, 1]
        target_cells = size * ratio / self.cell_size
        sigma = float(np.sqrt(target_cells[0] * target_cells[1])) * self.output_sigma_factor
        self._yf = _fft(gaussian_labels(self._cells, sigma))

    def _features(self, image: np.ndarray, center: np.ndarray, window: np.ndarray) -> np.ndarray:
        """Windowed HOG of the ``window`` ``(w, h)`` (image pixels) around ``center``.

        The crop is one template pixel larger on every side than the template
        so the central-difference gradients of the border pixels see real
        image content; the extra ring is dropped before binning.

        Returns:
            ``[Hc, Wc, 36]`` float64 feature map times the cosine window.
        """
        tw, th = (int(v) for v in self._tmpl_px)
        scale = window / self._tmpl_px  # image pixels per template pixel, per axis
        src_w = max(2, int(round((tw + 2) * scale[0])))
        src_h = max(2, int(round((th + 2) * scale[1])))
        crop = patch(image, center, src_w, src_h)
        # INTER_AREA averages when shrinking (no aliasing), interpolates when enlarging.
        crop = cv2.resize(crop, (tw + 2, th + 2), interpolation=cv2.INTER_AREA)
        return hog_features(crop, self.cell_size, gamma=True, border=1) * self._cos

    def _image(self, frame: np.ndarray) -> np.ndarray:
        return frame if self.color else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)

    def _train(self, feat: np.ndarray, rate: float) -> None:
        """Ridge regression on all cyclic shifts of ``feat``; blend into the model with ``rate``.

        The template is blended in the spatial domain (the FFT is linear, so
        it is the same as blending spectra) and its FFT and squared norm are
        cached for detection.
        """
        xf = _fft(feat)
        x_sq = float(np.sum(feat * feat))
        kxx = _gaussian_correlation_f(xf, x_sq, xf, x_sq, self.kernel_sigma, self._cells, feat.size)
        alphaf = self._yf / (_fft(kxx) + self.lambda_)
        if rate >= 1.0 or self._model_x is None:
            self._model_x, self._model_alphaf = feat, alphaf
        else:
            self._model_x = (1.0 - rate) * self._model_x + rate * feat
            self._model_alphaf = (1.0 - rate) * self._model_alphaf + rate * alphaf
        self._model_xf = _fft(self._model_x)
        self._model_x_sq = float(np.sum(self._model_x * self._model_x))

    # --------------------------------------------------------------------------- protocol
    def init(self, frame: np.ndarray, box) -> None:
        """Train the classifier on the window around ``box``.

        Args:
            frame: ``[H, W, 3]`` uint8 BGR (or ``[H, W]`` grey).
            box: ``(x, y, w, h)`` initial target box (continuous pixel coordinates).

        Raises:
            ValueError: for a bad frame or box, or a box wholly outside the frame.
        """
        frame, box = validate_init(frame, box)
        self._size = box[2:].copy()
        self._center = box_center(box)
        self._model_x = self._model_xf = self._model_alphaf = None
        self._setup(self._size)
        self._train(self._features(self._image(frame), self._center, self._size * self._window_rel), 1.0)

    def detect(self, feat: np.ndarray) -> np.ndarray:
        """Classifier response over all cyclic shifts of a windowed feature map.

        Args:
            feat: ``[Hc, Wc, C]`` windowed features of a search window.

        Returns:
            ``[Hc, Wc]`` response; entry ``(dy, dx)`` (cyclic) scores the target
            moved by ``(dy, dx)`` cells from the window centre.
        """
        if self._model_xf is None:
            raise RuntimeError("KernelHOGTracker used before init")
        kxz = _gaussian_correlation_f(self._model_xf, self._model_x_sq, _fft(feat), float(np.sum(feat * feat)),
                                      self.kernel_sigma, self._cells, feat.size)
        return _ifft(self._model_alphaf * _fft(kxz), self._cells)

    def update(self, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """Search the scale pyramid around the last position, move there and adapt.

        Args:
            frame: ``[H, W, 3]`` uint8 BGR (or ``[H, W]`` grey).

        Returns:
            ``([4] float64 xywh, score)``; the score is the classifier's peak
            response (about 1 on a perfect match, near 0 on background).
        """
        if self._model_xf is None or self._center is None or self._size is None:
            raise RuntimeError("KernelHOGTracker.update called before init")
        image = self._image(validate_frame(frame))
        best = None
        for step in self.scale_steps:
            window = self._size * self._window_rel * step
            response = self.detect(self._features(image, self._center, window))
            peak = float(response.max())
            score = peak * (1.0 if step == 1.0 else self.scale_penalty)
            if best is None or score > best[0]:
                best = (score, peak, step, window, response)
        _, peak, step, window, response = best
        dy, dx = self._peak_shift(response)
        # Cells → image pixels along each axis.
        cell_px = window / self._cells[::-1]
        self._center = self._center + np.array([dx, dy]) * cell_px
        new_size = self._size * (1.0 + self.scale_lr * (step - 1.0))
        self._size = np.maximum(new_size, self.min_size)
        # Retrain on the window centred on the new estimate (KCF), at the new size.
        self._train(self._features(image, self._center, self._size * self._window_rel), self.interp)
        box = np.concatenate([self._center - self._size / 2.0, self._size])
        return box, peak

    @staticmethod
    def _peak_shift(response: np.ndarray) -> tuple[float, float]:
        """Signed ``(dy, dx)`` cell shift of the response peak, refined with parabolas (cyclic)."""
        hc, wc = response.shape
        py, px = np.unravel_index(int(np.argmax(response)), response.shape)
        fy = subpixel_offset(response[(py - 1) % hc, px], response[py, px], response[(py + 1) % hc, px])
        fx = subpixel_offset(response[py, (px - 1) % wc], response[py, px], response[py, (px + 1) % wc])
        return _wrapped(int(py), hc) + fy, _wrapped(int(px), wc) + fx
