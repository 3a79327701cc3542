"""Small parts the pretrained backbones share: eval-mode BatchNorm, the folded ImageNet input, size probing."""

from __future__ import annotations

import itertools
from typing import Callable

import torch
from torch import nn

__all__ = ["EvalBatchNorm2d", "ImageNetInput", "IMAGENET_MEAN", "IMAGENET_STD", "probe_sizes"]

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


def probe_sizes(module: nn.Module, run: Callable[[torch.Tensor], dict[str, torch.Tensor]],
                input_size: int) -> dict[str, int]:
    """Spatial sides of the maps ``run(x)`` returns for a square input, computed without any arithmetic.

    ``run`` is evaluated on PyTorch's ``meta`` device with the module's
    parameters and buffers replaced by meta tensors: shapes propagate through
    every padding, dilation and stride exactly as in a real forward pass, no
    memory is allocated and nothing is computed.

    Args:
        module: The network whose tensors ``run`` uses.
        run: ``run(x) -> {name: [B, C, h, w]}``, called inside :func:`torch.func.functional_call`.
        input_size: Side of the input.

    Returns:
        ``{name: h}``.
    """
    probe = _Probe(module, run)
    tensors = itertools.chain(probe.named_parameters(), probe.named_buffers())
    meta = {name: torch.empty_like(t, device="meta") for name, t in tensors}
    x = torch.empty(1, 3, input_size, input_size, device="meta")
    with torch.no_grad():
        out = torch.func.functional_call(probe, meta, (x,))
    return {name: int(t.shape[-1]) for name, t in out.items()}


class _Probe(nn.Module):
    """``run`` as a module's forward, so :func:`torch.func.functional_call` swaps ``net``'s tensors under it."""

    def __init__(self, net: nn.Module, run: Callable[[torch.Tensor], dict[str, torch.Tensor]]) -> None:
        super().__init__()
        self.net = net
        self._run = run

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        return self._run(x)
