"""The feature contract every backbone follows."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from siamtrack.models.registry import register_part


@dataclass(frozen=True)
class FeatureInfo:
    """One feature map a backbone can return.

    Attributes:
        name: Layer name accepted by :meth:`Backbone.forward_intermediates`.
        channels: Channels of that map.
        stride: Total stride in input pixels.
    """

    name: str
    channels: int
    stride: int


class Backbone(nn.Module):
    """Base class: a fully convolutional embedding with known geometry.

    Subclasses set ``feature_info`` (the last entry is the output of
    :meth:`forward`) and implement :meth:`forward_intermediates`; the default
    :meth:`feature_size` is the convolution arithmetic of a chain network
    (:func:`~siamtrack.models.backbones.layers.chain_sizes`: modules registered
    in the order they run, residual shortcuts named ``downsample``), which a
    network of another shape replaces.

    Every subclass defined at the top level of a module is a network part
    (:func:`~siamtrack.models.registry.register_part`): a checkpoint naming it is
    rebuilt through the registry, so a new backbone is its class and a YAML.
    """

    feature_info: list[FeatureInfo]
    #: What :func:`~siamtrack.models.pretrained.load_pretrained` loaded into it (a
    #: :class:`~siamtrack.models.pretrained.PretrainedWeights`), or ``None``: random weights.
    pretrained = None

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if "<locals>" not in cls.__qualname__:  # a class inside a function cannot be named by a config anyway
            register_part(cls)

    @property
    def out_channels(self) -> int:
        """Channels of the final feature map."""
        return self.feature_info[-1].channels

    @property
    def total_stride(self) -> int:
        """Stride of the final feature map in input pixels."""
        return self.feature_info[-1].stride

    def feature_size(self, input_size: int, layer: str | None = None) -> int:
        """Spatial side of feature map ``layer`` (default: the output) for a square input."""
        from siamtrack.models.backbones.layers import chain_sizes

        layer = layer or self.feature_info[-1].name
        self.info(layer)  # KeyError naming the published maps
        return chain_sizes(self, input_size, [layer])[layer]

    def info(self, layer: str) -> FeatureInfo:
        """The :class:`FeatureInfo` of ``layer``."""
        for f in self.feature_info:
            if f.name == layer:
                return f
        raise KeyError(f"unknown layer {layer!r}; {type(self).__name__} publishes {[f.name for f in self.feature_info]}")

    def forward_intermediates(self, x: torch.Tensor, layers: tuple[str, ...]) -> dict[str, torch.Tensor]:
        """Run the network and return the named feature maps.

        Args:
            x: ``[B, 3, H, W]`` images.
            layers: Names from ``feature_info``.

        Returns:
            ``{name: [B, C_name, H_name, W_name]}``.
        """
        raise NotImplementedError

    def run_stages(self, x: torch.Tensor, stages: list[str], layers: tuple[str, ...]) -> dict[str, torch.Tensor]:
        """Run the submodules ``stages`` in order on ``x``, stopping at the last map asked for.

        For chain networks whose published maps are stage outputs. Args: ``x``
        the stem's output; ``stages`` submodule paths in execution order (a
        superset of the published names); ``layers`` the published names wanted.

        Raises:
            KeyError: for a name ``feature_info`` does not publish.
        """
        known = [f.name for f in self.feature_info]
        unknown = set(layers) - set(known)
        if unknown:
            raise KeyError(f"unknown layer(s) {sorted(unknown)}; {type(self).__name__} publishes {known}")
        out: dict[str, torch.Tensor] = {}
        last = max(stages.index(name) for name in layers)
        for name in stages[:last + 1]:
            x = self.get_submodule(name)(x)
            if name in layers:
                out[name] = x
        return out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, 3, H, W]`` → ``[B, out_channels, h, w]``."""
        name = self.feature_info[-1].name
        return self.forward_intermediates(x, (name,))[name]


def pretrained_records(network: nn.Module) -> dict[str, dict]:
    """``{module path: what was loaded}`` for every backbone of ``network`` that started from pretrained weights.

    Plain data (source, file, sha256, layout, counts): the trainer stores it in
    each checkpoint, export copies it into ``bundle.json``'s ``source``.
    """
    return {name or "backbone": m.pretrained.to_dict() for name, m in network.named_modules()
            if isinstance(m, Backbone) and m.pretrained is not None}
