"""ALTO (thesis §3.4): a SiamFC-family tracker trained as the generator of a GAN.

G is any SiamFC-family network. Its response picks a location in the search
crop; the patch cut there is the *fake* sample, the patch around the true
target the *real* one, and a patch discriminator D tells them apart. Only G is
exported for tracking.

The crop has to carry gradients back into G, or the adversarial term trains
nothing: a hard argmax and an integer slice have zero gradient. So the
location is a soft-argmax over the response (:func:`soft_argmax`) and the
crop is bilinear resampling on an affine grid (:func:`crop_patches`); the
MSE term uses the same soft location.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Callable

import torch
import torch.nn.functional as F
from torch import nn

from siamtrack.engine.tasks.base import Batch, Task, bgr_to_rgb01, check_finite
from siamtrack.engine.tasks.scoremap import ScoreMapTask
from siamtrack.losses import balanced_logistic_loss
from siamtrack.losses.gan import discriminator_loss, generator_adversarial_loss, soft_location_mse, weighted_mean
from siamtrack.targets.score_maps import balanced_weights, cell_positions, score_map_labels

REAL_SOURCES = ("search", "exemplar")


def soft_argmax(logits: torch.Tensor, search_size: int, stride: int, temperature: float = 1.0) -> torch.Tensor:
    """Differentiable peak location: the softmax-weighted mean of the cell positions.

    Cell ``i`` sits at ``S/2 + (i − (R − 1)/2) · stride``
    (:func:`~siamtrack.targets.score_maps.cell_positions`), the same geometry
    as the labels and the tracker, so for a sharp response this equals the
    hard argmax location.

    Args:
        logits: ``[B, 1, R, R]`` responses.
        search_size: Side ``S`` of the search crop.
        stride: Total stride of the response in search-crop pixels.
        temperature: Softmax temperature on the logits; smaller is closer to
            the hard argmax, larger spreads the gradient over more cells.

    Returns:
        ``[B, 2]`` float32 ``(x, y)`` in search-crop pixels.
    """
    b, _, rows, cols = logits.shape
    prob = torch.softmax(logits.float().reshape(b, -1) / temperature, dim=1).reshape(b, rows, cols)
    px = cell_positions(cols, search_size, stride, logits.device)
    py = cell_positions(rows, search_size, stride, logits.device)
    # Marginals over rows / columns, then the expected coordinate along each axis.
    return torch.stack([(prob.sum(1) * px).sum(1), (prob.sum(2) * py).sum(1)], dim=1)


def crop_patches(images: torch.Tensor, centres: torch.Tensor, size: float,
                 resolution: int | None = None) -> torch.Tensor:
    """Differentiable square crops: bilinear resampling on an affine grid.

    Pixel ``i`` covers ``[i, i + 1)`` (its centre is ``i + 0.5``), as for the
    boxes; a crop of side ``size`` centred on ``c`` covers
    ``[c − size/2, c + size/2)``. With ``align_corners=False`` this is the
    affine map ``u = (size / W) · v + (2 c / W − 1)`` in normalised
    coordinates, so when ``c − size/2`` is an integer and ``resolution ==
    size`` the samples land on pixel centres and the crop equals
    ``images[..., y0:y0 + size, x0:x0 + size]``. Gradients flow into both
    ``images`` and ``centres``. Outside the image the border pixel is repeated.
    Runs in fp32 (outside autocast) so sub-pixel locations are not rounded.

    Args:
        images: ``[B, C, H, W]``.
        centres: ``[B, 2]`` crop centres ``(x, y)`` in pixels.
        size: Crop side in input pixels.
        resolution: Output side in pixels (default ``size``; fewer resamples
            the same region more coarsely).

    Returns:
        ``[B, C, resolution, resolution]`` float32 crops.
    """
    b, c, h, w = images.shape
    res = int(round(size)) if resolution is None else int(resolution)
    centres = centres.float()
    zero = torch.zeros_like(centres[:, 0])
    theta = torch.stack([
        torch.stack([zero + size / w, zero, 2.0 * centres[:, 0] / w - 1.0], 1),
        torch.stack([zero, zero + size / h, 2.0 * centres[:, 1] / h - 1.0], 1),
    ], 1)
    with torch.autocast(images.device.type, enabled=False):
        grid = F.affine_grid(theta, [b, c, res, res], align_corners=False)
        return F.grid_sample(images.float(), grid, mode="bilinear", padding_mode="border", align_corners=False)


@dataclass
class Generated:
    """One forward pass of G and the patches D judges.

    Attributes:
        logits: ``[B, 1, R, R]`` G's responses.
        location: ``[B, 2]`` soft-argmax ``(x, y)`` in search-crop pixels.
        fake: ``[B, 3, P, P]`` crop of the search image at ``location``.
        real: ``[B, 3, P, P]`` the real target patch (no gradient).
        centre: ``[B, 2]`` true target centre in search-crop pixels.
        weight: ``[B]`` 1 for pairs with a target in the search crop, 0 for negatives.
    """

    logits: torch.Tensor
    location: torch.Tensor
    fake: torch.Tensor
    real: torch.Tensor
    centre: torch.Tensor
    weight: torch.Tensor


class AltoTask(Task):
    """Adversarial training of a SiamFC-family generator with a patch discriminator.

    ``L_G = w_adv · (−log D(fake)) + λ · MSE(soft location, true centre) +
    w_log · balanced logistic loss`` (eq. 3.11–3.12; the logistic term keeps
    G a tracker and can be switched off with ``logistic_weight=0``);
    ``L_D = −log D(real) − log(1 − D(fake))`` with ``fake`` detached
    (eq. 3.14–3.15). Each batch runs ``d_steps`` D updates and then
    ``g_steps`` G updates, each with its own optimiser; the G step sees the
    freshly updated D, as in DCGAN. Negative pairs (``batch["negative"]``,
    no target in the search crop) have no real patch and no true centre, so
    they are left out of the adversarial and MSE terms; they still count in
    the logistic term, exactly as for SiamFC.

    D always sees one batch of real patches followed by fake ones, in both
    steps: its BatchNorm statistics are then those it was trained with when
    it judges G, and a single forward per step is what DDP's buffer
    broadcast expects.

    Attributes are named like the keys of :meth:`modules`, because a
    distributed trainer replaces ``task.<name>`` with its wrapper; the stride
    is read once here, since a wrapper hides the network's attributes.

    Args:
        model: G, a network ``forward(z, x) -> [B, 1, R, R]`` with ``total_stride``.
        discriminator: D, ``forward(patches [B, 3, P, P]) -> [B]`` logits.
        radius: Positive radius of the logistic labels, search-crop pixels.
        family: Family name recorded in checkpoints and bundles.
        temperature: Soft-argmax temperature on the response logits.
        adv_weight: Weight of G's adversarial term.
        mse_weight: λ, weight of the soft-location MSE (in response cells, i.e. pixels / stride).
        logistic_weight: Weight of SiamFC's balanced logistic loss (0: off).
        real: Real sample: ``search`` (the search image cropped at the true
            centre) or ``exemplar`` (the exemplar's central patch).
        patch_size: Side of the patches in search-crop pixels (the exemplar side).
        patch_resolution: Side D sees (default ``patch_size``).
        d_steps: D updates per batch (0: D frozen).
        g_steps: G updates per batch (0: only D trains, e.g. to warm it up).

    Attributes:
        adversarial: Whether ``L_G`` has its adversarial term this step (the
            :class:`~siamtrack.engine.hooks.AdversarialStart` hook switches it
            on from ``model.hooks.adv_start.step``).
    """

    family = "alto"
    head_type = "score_map"  # only the generator is exported

    def __init__(self, model: nn.Module, discriminator: nn.Module, radius: float = 16.0, family: str = "alto",
                 temperature: float = 1.0, adv_weight: float = 1.0, mse_weight: float = 1.0,
                 logistic_weight: float = 1.0, real: str = "search", patch_size: float = 127,
                 patch_resolution: int | None = None, d_steps: int = 1, g_steps: int = 1):
        if real not in REAL_SOURCES:
            raise ValueError(f"real={real!r}; expected one of {REAL_SOURCES}")
        if d_steps < 0 or g_steps < 0 or d_steps + g_steps == 0:
            raise ValueError(f"d_steps={d_steps}, g_steps={g_steps}: both >= 0 and at least one > 0")
        if temperature <= 0:
            raise ValueError(f"temperature={temperature} must be > 0")
        self.generator = model
        self.discriminator = discriminator
        self.family = family
        self.stride = int(model.total_stride)
        self.radius = float(radius)
        self.temperature = float(temperature)
        self.adv_weight = float(adv_weight)
        self.mse_weight = float(mse_weight)
        self.logistic_weight = float(logistic_weight)
        self.real = real
        self.patch_size = float(patch_size)
        self.patch_resolution = int(patch_resolution or round(patch_size))
        self.d_steps, self.g_steps = int(d_steps), int(g_steps)
        self.adversarial = True
        # Validation and the response images are SiamFC's (same figures for both families); they
        # run without gradients, so the unwrapped G serves even when the trainer wraps it in DDP.
        self._tracking = ScoreMapTask(model, radius=radius, family=family)

    def modules(self) -> dict[str, nn.Module]:
        return {"generator": self.generator, "discriminator": self.discriminator}

    def param_groups(self) -> dict[str, list[nn.Parameter]]:
        return {name: [p for p in m.parameters() if p.requires_grad] for name, m in self.modules().items()}

    # ---------------------------------------------------------------- pieces
    def generate(self, batch: Batch) -> Generated:
        """Run G and cut the fake and real patches.

        Args:
            batch: ``exemplar [B, 3, Z, Z]``, ``search [B, 3, S, S]``,
                ``box [B, 4]`` in search-crop pixels, optional ``negative [B]`` bool.
        """
        z, x, box = batch["exemplar"], batch["search"], batch["box"]
        logits = self.generator(z, x)
        location = soft_argmax(logits, x.shape[-1], self.stride, self.temperature)
        fake = crop_patches(x, location, self.patch_size, self.patch_resolution)
        centre = box[:, :2].float() + box[:, 2:].float() / 2
        with torch.no_grad():
            if self.real == "search":
                real = crop_patches(x, centre, self.patch_size, self.patch_resolution)
            else:
                # The exemplar is cut at the search crop's pixel scale, so its central patch of the
                # same side shows the target at the same size as a real search patch.
                mid = torch.full_like(centre, z.shape[-1] / 2.0)
                real = crop_patches(z, mid, self.patch_size, self.patch_resolution)
        negative = batch.get("negative")
        weight = (~negative.bool()).float() if negative is not None else torch.ones_like(centre[:, 0])
        return Generated(logits, location, fake, real, centre, weight)

    def judge(self, real: torch.Tensor, fake: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """D's logits on ``[B, 3, P, P]`` real and fake patches, in one ``[2B]`` batch → two ``[B]``."""
        logits = self.discriminator(torch.cat([real, fake]))
        return logits[: real.shape[0]], logits[real.shape[0]:]

    def generator_objective(self, gen: Generated, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        """``L_G`` and its parts for one :meth:`generate` output (nothing is stepped here).

        Returns:
            ``(scalar L_G, stats)``; the adversarial term is left out (and D not
            run) while its weight is 0 or :attr:`adversarial` is off.
        """
        labels = score_map_labels(batch["box"], gen.logits.shape[-1], batch["search"].shape[-1], self.stride,
                                  self.radius)
        logistic = balanced_logistic_loss(gen.logits, labels, balanced_weights(labels))
        mse = soft_location_mse(gen.location, gen.centre, self.stride, gen.weight)
        loss = self.logistic_weight * logistic + self.mse_weight * mse
        stats = {"loss_g_logistic": logistic.item(), "loss_g_mse": mse.item()}
        adv_weight = self.adv_weight if self.adversarial else 0.0
        if adv_weight > 0:
            _, fake_logits = self.judge(gen.real, gen.fake)
            adv = generator_adversarial_loss(fake_logits, gen.weight)
            loss = loss + adv_weight * adv
            stats["loss_g_adv"] = adv.item()
        stats["loss_g"] = loss.item()
        return loss, stats

    def discriminator_objective(self, gen: Generated) -> tuple[torch.Tensor, dict[str, float]]:
        """``L_D`` on detached fakes, its parts, and D's mean outputs on real and fake patches."""
        real_logits, fake_logits = self.judge(gen.real, gen.fake.detach())
        loss, parts = discriminator_loss(real_logits, fake_logits, gen.weight)
        return loss, {"loss_d": loss.item(), "loss_d_real": parts["real"].item(),
                      "loss_d_fake": parts["fake"].item(),
                      "d_real": weighted_mean(torch.sigmoid(real_logits.detach()), gen.weight).item(),
                      "d_fake": weighted_mean(torch.sigmoid(fake_logits.detach()), gen.weight).item()}

    # ------------------------------------------------------------------ steps
    def train_step(self, batch: Batch, optimizers: dict[str, torch.optim.Optimizer],
                   autocast: Callable[[], AbstractContextManager], backward: Callable[[torch.Tensor, str], None],
                   step: int) -> dict[str, float]:
        """``d_steps`` D updates, then ``g_steps`` G updates, on one batch.

        The first G update reuses the forward pass that made D's fakes (G has
        not changed since); later ones run G again.
        """
        stats: dict[str, float] = {}
        # Without a G update, G's forward must not build a graph (nothing would consume it, and a
        # distributed wrapper would wait for that backward).
        with torch.set_grad_enabled(self.g_steps > 0), autocast():
            gen = self.generate(batch)
        for _ in range(self.d_steps):
            with autocast():
                loss_d, d_stats = self.discriminator_objective(gen)
            check_finite(loss_d, step)
            optimizers["discriminator"].zero_grad(set_to_none=True)
            backward(loss_d, "discriminator")
            stats.update(d_stats)
        for i in range(self.g_steps):
            with autocast():
                if i > 0:
                    gen = self.generate(batch)
                loss_g, g_stats = self.generator_objective(gen, batch)
            check_finite(loss_g, step)
            optimizers["generator"].zero_grad(set_to_none=True)
            backward(loss_g, "generator")
            stats.update(g_stats)
        with torch.no_grad():
            stats["loc_error_px"] = weighted_mean((gen.location - gen.centre).norm(dim=1), gen.weight).item()
        stats["loss"] = stats.get("loss_g", stats.get("loss_d", float("nan")))
        return stats

    @torch.no_grad()
    def validate(self, batch: Batch) -> dict[str, torch.Tensor]:
        """SiamFC's validation values, plus the soft location's error and D's outputs per pair."""
        out = self._tracking.validate(batch)
        gen = self.generate(batch)
        real_logits, fake_logits = self.judge(gen.real, gen.fake)
        out["soft_error_px"] = (gen.location - gen.centre).norm(dim=1)
        out["d_real"] = torch.sigmoid(real_logits.float())
        out["d_fake"] = torch.sigmoid(fake_logits.float())
        return out

    @torch.no_grad()
    def images(self, batch: Batch) -> dict[str, torch.Tensor]:
        """SiamFC's exemplar | search | response grid, and real | fake patch pairs side by side."""
        n = min(4, batch["search"].shape[0])
        small = {k: v[:n] for k, v in batch.items()}
        gen = self.generate(small)
        return {**self._tracking.images(small),
                "real_fake": torch.cat([bgr_to_rgb01(gen.real), bgr_to_rgb01(gen.fake)], 3)}

