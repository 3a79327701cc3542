"""The model-family contract, for every ``configs/model/*.yaml`` (timm's tests/test_models.py pattern).

A new family's YAML is picked up here with no edit. What a family must meet, and nothing else:

1. **It composes and builds.** ``configs/model/<file>.yaml`` composes with ``configs/train.yaml`` and
   ``experiment=tiny`` (batch 2, small synthetic frames, 4 steps). It sets ``family`` (any name: the file's
   name need not be it), a ``net`` tree of registered network parts (a ``Backbone`` subclass is one, any
   other part takes ``@register_part``) and a ``task`` (a :class:`~siamtrack.engine.tasks.Task` with a
   ``head_type`` the export knows: ``score_map`` or ``rpn``).
2. **It trains.** Four steps run, and every parameter belongs to an optimiser and gets a finite gradient
   that is non-zero somewhere from one step (a parameter the family's recipe freezes gets none).
3. **It exports.** The network has ``template_branch(z)``, ``search_branch(x, *kernels)``,
   ``response_size(Z, S)`` and ``total_stride``; its bundle matches PyTorch on every search output within
   1e-4 (relative to the largest magnitude).
4. **It tracks.** The onnxruntime tracker of the bundle follows a clip as the torch model does (half a pixel).
5. **It resumes.** A run resumed from its step-2 checkpoint ends at step 4 with the same weights and
   optimiser state as the uninterrupted run, every network having changed after step 2.

Only to make the run cheaper, and asked of no family: a backbone that takes ``width`` runs at
``experiment=tiny``'s 0.125 (one that does not runs as its YAML says), one with a ``pretrained`` source
starts from random weights, and :data:`CHEAPER` shrinks ALTO's discriminator. Family-specific numerics live
in the family's own test file; docs/extending.md repeats this list.
"""

import shutil
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from conftest import ROOT, compose_train
from siamtrack.configs import compose_config
from siamtrack.data.sequences import render_sequence
from siamtrack.engine.build import build_trainer
from siamtrack.engine.checkpoint import load_checkpoint
from siamtrack.engine.schema import accepted_keys
from siamtrack.export.bundle_from_checkpoint import export_checkpoint
from siamtrack.export.model_io import load_model
from siamtrack.export.torch_backend import torch_tracker
from siamtrack.runtime import load_tracker
from test_trust import tensors

FAMILIES = sorted(p.stem for p in (ROOT / "configs/model").glob("*.yaml"))
#: Optional per-family overrides that only make the run cheaper (none is needed for a new family).
CHEAPER = {"alto": ("model.task.discriminator.width=0.125", "model.task.patch_resolution=64")}
STEPS = ("trainer.max_steps=4", "trainer.ckpt_every=2")


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One intra-op thread: on the shared 2-core machine, two threads per process oversubscribe it."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def cheaper_backbone(family: str) -> tuple[str, ...]:
    """Overrides that only make the family's backbone cheaper to run, none of them required of it.

    ``experiment=tiny`` narrows every backbone to width 0.125: kept where the backbone takes a ``width``, taken
    back where it does not (or the net has no ``backbone``). ``pretrained=null`` where the backbone starts from
    pretrained weights: the narrow width has none (loading them is tested in test_pretrained.py).
    """
    from siamtrack.models.registry import NETWORK_PARTS

    backbone = compose_config("train", [f"model={family}"]).model.net.get("backbone")  # the YAML's own, no tiny
    if backbone is None:
        return ("~model.net.backbone",)
    part = NETWORK_PARTS.get(backbone.get("_target_"))
    keys = accepted_keys(part) if part is not None else None
    overrides = () if keys is None or "width" in keys else ("~model.net.backbone.width",)
    return overrides + (("model.net.backbone.pretrained=null",) if backbone.get("pretrained") else ())


@pytest.fixture(scope="module", params=FAMILIES)
def trained(request, tmp_path_factory):
    """The family trained 4 steps (checkpoints at steps 2 and 4)."""
    family = request.param
    root = tmp_path_factory.mktemp(family)
    overrides = (f"model={family}", *cheaper_backbone(family), *CHEAPER.get(family, ()), *STEPS)
    trainer = build_trainer(compose_train(*overrides), root / "full")
    result = trainer.fit()
    return SimpleNamespace(family=family, root=root, overrides=overrides, trainer=trainer, result=result)


@pytest.fixture(scope="module")
def exported(trained):
    meta, report = export_checkpoint(trained.result["checkpoint"], trained.root / "bundle")
    return SimpleNamespace(meta=meta, report=report, folder=trained.root / "bundle")


def test_builds_from_its_config_and_trains(trained):
    result, trainer = trained.result, trained.trainer
    assert result["step"] == 4 and result["final"] and all(np.isfinite(v) for v in result["final"].values())
    stored = load_checkpoint(result["checkpoint"])
    assert stored["family"] == trainer.task.family == compose_train(*trained.overrides).model.family
    assert set(stored["modules"]) == set(trainer.modules) and set(stored["optimizers"]) == set(trainer.optimizers)


def test_every_parameter_gets_a_finite_nonzero_gradient_from_one_training_step(trained):
    trainer = trained.trainer
    names = {id(p): f"{m}.{n}" for m, module in trainer.modules.items() for n, p in module.named_parameters()}
    grads: dict[int, torch.Tensor | None] = {}

    def backward(loss, optimizer):  # what each optimiser would step on; nothing is stepped
        loss.backward()
        grads.update({id(p): p.grad for g in trainer.optimizers[optimizer].param_groups for p in g["params"]})

    for module in trainer.modules.values():
        module.train()
    trainer.task.train_step(trainer.val_batches[0], trainer.optimizers, trainer.autocast, backward, step=0)
    assert set(grads) == set(names), "every parameter belongs to an optimiser that steps"
    frozen = {id(p) for module in trainer.modules.values() for p in module.parameters() if not p.requires_grad}
    assert len(frozen) < len(names), "something trains"
    for key, grad in grads.items():
        if key in frozen:  # frozen by the family's recipe (FreezeBackbone): no gradient may reach it
            assert grad is None, names[key]
            continue
        assert grad is not None, names[key]
        assert torch.isfinite(grad).all(), names[key]
        assert grad.abs().sum() > 0, names[key]


def test_export_matches_pytorch_on_every_output(exported):
    names = {c.name for c in exported.report.cases}
    for output in (o["name"] for o in exported.meta.to_dict()["graphs"]["search"]["outputs"]):
        assert f"synthetic pair search {output} N=3" in names and f"random#1 search {output} N=1" in names
    assert exported.report.worst_rel <= 1e-4


def test_runtime_tracks_a_clip_like_the_torch_model(trained, exported):
    seq = render_sequence(seed=5, index=2, length=6)
    onnx_t = load_tracker(exported.folder, threads=1)
    torch_t = torch_tracker(load_model(trained.result["checkpoint"])[0], exported.meta)
    # An untrained RPN head changes the box size by tens of percent a frame, and each frame's crop scale
    # multiplies the previous frames' fp32 differences: a relative term beside the half pixel.
    rtol = 2e-3 if exported.meta.head.type == "rpn" else 0.0
    onnx_t.init(seq.frame(0), seq.boxes[0])
    torch_t.init(seq.frame(0), seq.boxes[0])
    for i in range(1, len(seq)):
        box_o, score_o = onnx_t.update(seq.frame(i))
        box_t, score_t = torch_t.update(seq.frame(i))
        assert np.isfinite(box_o).all() and box_o[2] > 0 and box_o[3] > 0
        np.testing.assert_allclose(box_o, box_t, rtol=rtol, atol=0.5, err_msg=f"frame {i}")
        assert score_o == pytest.approx(score_t, rel=1e-3, abs=1e-5)


def test_a_resumed_run_ends_where_an_uninterrupted_one_does(trained):
    full = trained.root / "full/checkpoints"
    resumed_dir = trained.root / "resumed"
    (resumed_dir / "checkpoints").mkdir(parents=True)
    shutil.copy(full / "step_00000002.pt", resumed_dir / "checkpoints")
    resumed = build_trainer(compose_train(*trained.overrides, "trainer.resume=auto"), resumed_dir)
    assert resumed.fit()["step"] == 4
    a, b = load_checkpoint(full / "step_00000004.pt"), load_checkpoint(resumed_dir / "checkpoints/step_00000004.pt")
    for part in ("modules", "optimizers"):
        mine, theirs = dict(tensors(b[part])), dict(tensors(a[part]))
        assert mine.keys() == theirs.keys(), part
        for k in mine:
            assert torch.allclose(mine[k].float(), theirs[k].float(), atol=1e-6, rtol=1e-5), f"{part}{k}"
    # ...and every network trained during the last two steps
    half = load_checkpoint(full / "step_00000002.pt")["modules"]
    for name, weights in a["modules"].items():
        assert any(not torch.allclose(half[name][k].float(), v.float()) for k, v in weights.items()
                   if v.is_floating_point()), f"{name} did not change after step 2"
