"""Small parts the pretrained backbones share: eval-mode BatchNorm, the folded ImageNet input, size arithmetic."""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

__all__ = ["EvalBatchNorm2d", "ImageNetInput", "IMAGENET_MEAN", "IMAGENET_STD", "chain_sizes"]

#: torchvision's ImageNet normalisation (RGB, values in [0, 1]).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class EvalBatchNorm2d(nn.BatchNorm2d):
    """BatchNorm that always normalises with its stored statistics and never updates them.

    What pysot does to a pretrained backbone (``BatchNorm2d.eval()`` on every
    backbone BN): batches of 8 tracking pairs are too small and too alike for
    new statistics, and ImageNet's are what the weights expect. ``train()``
    keeps this module in eval mode whatever a parent asks, so a hook that
    thaws a layer (``model.train()``) cannot switch it back; the affine
    ``weight`` and ``bias`` still train when their layer does. Same state-dict
    keys and ONNX graph as ``nn.BatchNorm2d``.
    """

    def train(self, mode: bool = True) -> "EvalBatchNorm2d":
        return super().train(False)


class ImageNetInput(nn.Module):
    """siamtrack's raw BGR 0–255 crops → ImageNet-normalised RGB, inside the network.

    Every siamtrack graph takes BGR pixels 0–255 (the runtime's one input
    convention), so a backbone with ImageNet weights folds torchvision's
    ``(rgb / 255 − mean) / std`` into its first op: one channel flip and a
    multiply-add, exported with the graph. Buffers are not persistent: they are
    constants of the definition, not weights.
    """

    def __init__(self) -> None:
        super().__init__()
        mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
        std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
        self.register_buffer("scale", 1.0 / (255.0 * std), persistent=False)
        self.register_buffer("shift", -mean / std, persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, 3, H, W]`` BGR 0–255 → ``[B, 3, H, W]`` normalised RGB."""
        return x.flip(1) * self.scale + self.shift


def chain_sizes(module: nn.Module, input_size: int, layers: Sequence[str]) -> dict[str, int]:
    """Spatial sides of the named submodules' outputs for a square input, by the convolution arithmetic.

    For networks that are a chain: modules registered in the order they run
    (torchvision's and pysot's MobileNetV2 and ResNets), residual shortcuts
    named ``downsample`` (they run beside the main path and end at its size).
    Every ``Conv2d`` and ``MaxPool2d`` on the path applies
    ``(n + 2p − d (k − 1) − 1) // s + 1``; nothing is computed on tensors.

    Args:
        module: The network.
        input_size: Side of the input.
        layers: Names of submodules (``features.6``, ``layer3``).

    Returns:
        ``{layer: side of its output}``.
    """
    path = [(name, m) for name, m in module.named_modules() if isinstance(m, (nn.Conv2d, nn.MaxPool2d))
            and "downsample" not in name.split(".")]
    sizes, out = [], input_size
    for _, m in path:
        k, s, p, d = (m.kernel_size, m.stride, m.padding, m.dilation)
        k, s, p, d = (v[0] if isinstance(v, tuple) else v for v in (k, s, p, d))
        out = (out + 2 * p - d * (k - 1) - 1) // s + 1
        sizes.append(out)
    result = {}
    for layer in layers:
        inside = [i for i, (name, _) in enumerate(path) if name == layer or name.startswith(layer + ".")]
        if not inside:
            raise KeyError(f"{type(module).__name__} has no convolution in {layer!r}")
        result[layer] = sizes[inside[-1]]
    return result
