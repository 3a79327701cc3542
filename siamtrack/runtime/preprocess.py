"""Crop → network input conversion as described by a bundle's ``input`` block."""

from __future__ import annotations

from typing import Any, Mapping

import cv2
import numpy as np

from siamtrack.runtime.bundle import InputSpec

__all__ = ["InputTransform", "mean_colour"]


def mean_colour(frame: np.ndarray) -> tuple[float, float, float]:
    """Per-channel mean of a ``[H, W, 3]`` frame, the SiamFC padding colour.

    Computed once per frame so every scale of the pyramid pads identically.
    """
    b, g, r, _ = cv2.mean(frame)
    return (b, g, r)


class InputTransform:
    """Turn a ``[S, S, 3]`` uint8 BGR crop into one normalised CHW float32 image.

    With ``range = [lo, hi]`` the pixel ``v ∈ [0, 255]`` is first mapped to
    ``lo + v · (hi − lo) / 255`` (SiamFC: ``[0, 255]``, i.e. unchanged; ImageNet
    backbones: ``[0, 1]``), then ``(x − mean) / std`` per channel, with
    ``mean``/``std`` given in the model's colour order. The two steps fold into
    one multiply-add per channel.

    Args:
        spec: The bundle's :class:`~siamtrack.runtime.bundle.InputSpec`
            (``layout`` "NCHW", ``colour_order`` "BGR" or "RGB", ``range``,
            ``mean``, ``std``), or the ``input`` block as a mapping, validated
            by :meth:`InputSpec.from_dict <siamtrack.runtime.bundle.InputSpec.from_dict>`.

    Raises:
        BundleError: for another layout or colour order, or malformed mean/std/range.
    """

    def __init__(self, spec: InputSpec | Mapping[str, Any]) -> None:
        if not isinstance(spec, InputSpec):
            spec = InputSpec.from_dict(spec)
        self.rgb = spec.rgb
        lo, hi = spec.value_range
        mean, std = spec.normalisation
        # v -> (lo + v·(hi-lo)/255 - mean) / std  ==  v·gain + bias
        gain = (hi - lo) / 255.0 / std
        bias = (lo - mean) / std
        self.identity = bool(np.allclose(gain, 1.0) and np.allclose(bias, 0.0))
        self.gain = gain.astype(np.float32)[:, None, None]
        self.bias = bias.astype(np.float32)[:, None, None]

    def __call__(self, crop: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Convert one crop.

        Args:
            crop: ``[S, S, 3]`` uint8 BGR.
            out: Optional ``[3, S, S]`` float32 destination (e.g. one slot of a
                preallocated batch).

        Returns:
            ``[3, S, S]`` float32.
        """
        if out is None:
            out = np.empty((3,) + crop.shape[:2], dtype=np.float32)
        src = crop[:, :, ::-1] if self.rgb else crop
        np.copyto(out, src.transpose(2, 0, 1), casting="unsafe")
        if not self.identity:
            out *= self.gain
            out += self.bias
        return out
