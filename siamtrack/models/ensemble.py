"""Similarity / dissimilarity ensemble (ALTO thesis §3.2.1, eq. 3.7).

Two Siamese networks of any (usually the same) architecture: the similarity
net SN is trained with SiamFC's labels, the dissimilarity net DN with the
inverted labels (it fires where the target is *not*). Each net's logit ``v``
becomes a score ``tanh(v / 2) = 2σ(v) − 1`` in ``[−1, 1]`` — the expected
label under the ``y ∈ {−1, +1}`` convention of SiamFC's loss — and the
combined response is their difference

    r = tanh(SN / 2) − tanh(DN / 2)  ∈ [−2, 2],

near +2 where both nets agree on the target (SN score ≈ +1, DN ≈ −1), near
−2 where both agree on background, near 0 where they are unsure or disagree
(e.g. patches that only partly overlap the target). Bounded scores rather
than a raw logit difference keep one over-confident net from dominating.

DN's head has the opposite sign of SN's (see :meth:`SiamEnsemble.twins`).
With that, DN on inverted labels is, up to its bias, the same learning
problem as SN on SiamFC's labels, since ``BCE(−c + b, 1 − y) = BCE(c − b, y)``
for a correlation ``c``: with correlation heads the ensemble is two
independently initialised similarity nets, and its gain is an ensemble's.
"""

from __future__ import annotations

from typing import Callable

import torch
from torch import nn

from siamtrack.models.backbones.base import Backbone
from siamtrack.models.registry import register_part
from siamtrack.models.siamfc import SiamFC


def ensemble_response(similarity: torch.Tensor, dissimilarity: torch.Tensor) -> torch.Tensor:
    """Eq. 3.7 on logits: ``tanh(SN / 2) − tanh(DN / 2)``.

    Args:
        similarity: ``[B, 1, R, R]`` SN logits.
        dissimilarity: ``[B, 1, R, R]`` DN logits.

    Returns:
        ``[B, 1, R, R]`` combined response in ``[−2, 2]``.
    """
    return torch.tanh(0.5 * similarity) - torch.tanh(0.5 * dissimilarity)


@register_part
class SiamEnsemble(nn.Module):
    """Two Siamese nets whose responses are combined as in eq. 3.7.

    The nets share nothing (not even the backbone), so they train as two
    independent models; the ensemble only fixes how they are exported and
    combined. No tracking state is stored: the template branch returns both
    kernels and the caller passes them back.

    Args:
        similarity: SN, a SiamFC-style net (``template_branch``, ``search_branch``,
            ``total_stride``, ``response_size``).
        dissimilarity: DN, the same interface and geometry as SN.

    Raises:
        ValueError: if the two nets have different strides.
    """

    def __init__(self, similarity: SiamFC, dissimilarity: SiamFC):
        super().__init__()
        if similarity.total_stride != dissimilarity.total_stride:
            raise ValueError(f"SN stride {similarity.total_stride} != DN stride {dissimilarity.total_stride}: "
                             "their responses would not share a grid")
        self.similarity = similarity
        self.dissimilarity = dissimilarity

    @classmethod
    def twins(cls, backbone: Callable[[], Backbone], head: Callable[[], nn.Module],
              dissimilarity_head: Callable[[], nn.Module] | None = None) -> "SiamEnsemble":
        """Build SN and DN as two independently initialised nets of one architecture.

        Hydra passes the arguments as ``_partial_`` factories, so each call makes
        fresh modules with their own random initialisation.

        DN usually needs a head of the opposite sign (``XCorr(out_scale=-0.001)``):
        with shared Siamese weights the correlation at the target is close to
        the autocorrelation ``‖θ(z)‖² ≥ 0``, the largest value of the map, and
        a positive fixed scale plus a bias cannot turn that into the minimum
        that the inverted labels ask for (measured: such a DN stays at chance).

        Args:
            backbone: ``() -> Backbone``, called once per net.
            head: ``() -> head module`` of SN (and of DN when ``dissimilarity_head`` is ``None``).
            dissimilarity_head: ``() -> head module`` of DN.
        """
        dn_head = dissimilarity_head if dissimilarity_head is not None else head
        return cls(SiamFC(backbone(), head()), SiamFC(backbone(), dn_head()))

    @property
    def total_stride(self) -> int:
        """Stride of the response map in search-crop pixels."""
        return self.similarity.total_stride

    def response_size(self, exemplar_size: int, search_size: int) -> int:
        """Side of the (combined) response map.

        Raises:
            ValueError: if SN and DN give different sizes for these crops.
        """
        r_sn = self.similarity.response_size(exemplar_size, search_size)
        r_dn = self.dissimilarity.response_size(exemplar_size, search_size)
        if r_sn != r_dn:
            raise ValueError(f"SN response {r_sn} != DN response {r_dn} for {exemplar_size}/{search_size} crops")
        return r_sn

    def template_branch(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[B, 3, Z, Z]`` exemplars → ``(SN kernel [B, C, h, h], DN kernel [B, C', h, h])``."""
        return self.similarity.template_branch(z), self.dissimilarity.template_branch(z)

    def search_branch(self, x: torch.Tensor, kernel_sn: torch.Tensor,
                      kernel_dn: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Responses of both nets and their combination.

        Args:
            x: ``[N, 3, S, S]`` search crops.
            kernel_sn: ``[1 or N, C, h, h]`` SN kernels.
            kernel_dn: ``[1 or N, C', h, h]`` DN kernels.

        Returns:
            ``(combined [N, 1, R, R] in [−2, 2], SN logits [N, 1, R, R], DN logits [N, 1, R, R])``.
        """
        sn = self.similarity.search_branch(x, kernel_sn)
        dn = self.dissimilarity.search_branch(x, kernel_dn)
        return ensemble_response(sn, dn), sn, dn

    def forward(self, z: torch.Tensor, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``[B, 3, Z, Z]``, ``[B, 3, S, S]`` → ``(combined, SN logits, DN logits)``, each ``[B, 1, R, R]``."""
        return self.search_branch(x, *self.template_branch(z))


# configs/model/ensemble.yaml builds SN and DN through the factory, so a stored tree names it too.
register_part(SiamEnsemble.twins)
