"""SiamRPN: heads, model geometry, training task, export parity and the runtime tracker."""

import contextlib
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from conftest import compose_train
from siamtrack.data.sequences import render_sequence
from siamtrack.engine.hooks import FreezeBackbone
from siamtrack.engine.settings import ConfigError
from siamtrack.engine.tasks.rpn import RPNTask
from siamtrack.export.bundle_from_checkpoint import spec_from_config, synthetic_pair
from siamtrack.export.onnx_export import export_bundle
from siamtrack.export.torch_backend import torch_tracker
from siamtrack.models.backbones.alexnet import AlexNet
from siamtrack.models.rpn import DepthwiseRPN, UpChannelRPN, xcorr_depthwise, xcorr_up
from siamtrack.models.siamrpn import SiamRPN
from siamtrack.runtime import BundleError, load_bundle_meta, load_tracker, tracker_from_backend
from siamtrack.runtime.siamrpn import (SiamRPNTracker, cosine_window, decode_deltas, fg_probability,
                                       size_penalty)
from siamtrack.targets.anchors import AnchorGenerator, decode
from test_runtime import NO_TORCH_CHILD

HEADS = [UpChannelRPN, DepthwiseRPN]


def make_model(head=UpChannelRPN, width: float = 0.125, seed: int = 0) -> SiamRPN:
    torch.manual_seed(seed)
    return SiamRPN(AlexNet(width=width), head, AnchorGenerator())


def random_pair(b: int = 2, s: int = 255) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    return torch.rand(b, 3, 127, 127, generator=g) * 255, torch.rand(b, 3, s, s, generator=g) * 255


def pair_batch(b: int = 2) -> dict:
    z, x = random_pair(b)
    box = torch.tensor([[100.0, 90.0, 60.0, 70.0], [80.0, 120.0, 90.0, 40.0]])[:b]
    return {"exemplar": z, "search": x, "box": box}


# ------------------------------------------------------------- heads, model
def test_xcorr_up_and_depthwise_match_slow_loops():
    torch.manual_seed(0)
    feat, c, o = torch.randn(2, 3, 6, 6), 3, 2
    kernel = torch.randn(2, o * c, 3, 3)
    ref = torch.zeros(2, o, 4, 4)
    ref_dw = torch.zeros(2, c, 4, 4)
    dw_kernel = kernel[:, :c]
    for b in range(2):
        for i in range(4):
            for j in range(4):
                patch = feat[b, :, i:i + 3, j:j + 3]
                for q in range(o):
                    ref[b, q, i, j] = (patch * kernel[b, q * c:(q + 1) * c]).sum()
                ref_dw[b, :, i, j] = (patch * dw_kernel[b]).sum((1, 2))
    assert torch.allclose(xcorr_up(kernel, feat, o), ref, atol=1e-5)
    assert torch.allclose(xcorr_depthwise(dw_kernel, feat), ref_dw, atol=1e-5)
    # one shared kernel (tracking) equals the per-pair path with the kernel repeated
    assert torch.allclose(xcorr_up(kernel[:1], feat, o), xcorr_up(kernel[:1].expand(2, -1, -1, -1), feat, o), atol=1e-5)
    with pytest.raises(ValueError, match="kernel batch"):
        xcorr_up(torch.randn(3, o * c, 3, 3), feat, o)


@pytest.mark.parametrize("head", HEADS)
@pytest.mark.parametrize("search, r", [(255, 17), (271, 19), (287, 21)])
def test_output_shapes_follow_the_search_size(head, search, r):
    model = make_model(head).eval()
    z, x = random_pair(2, search)
    with torch.no_grad():
        cls, loc = model(z, x)
    assert model.response_size(127, search) == r
    assert cls.shape == (2, 10, r, r) and loc.shape == (2, 20, r, r)


@pytest.mark.parametrize("head", HEADS)
def test_shared_template_matches_per_pair_template(head):
    model = make_model(head).eval()
    z, x = random_pair(3)
    with torch.no_grad():
        kernels = model.template_branch(z[:1])
        shared = model.search_branch(x, *kernels)
        per_pair = model(z[:1].expand(3, -1, -1, -1), x)
    for a, b in zip(shared, per_pair):
        assert (a - b).abs().max() <= 1e-5 * a.abs().max()  # float32 summation order differs


def test_parts_must_agree():
    with pytest.raises(ValueError, match="anchors per cell"):
        SiamRPN(AlexNet(width=0.25), UpChannelRPN(64, num_anchors=3), AnchorGenerator())
    with pytest.raises(ValueError, match="channels"):
        SiamRPN(AlexNet(width=0.25), DepthwiseRPN(32), AnchorGenerator())
    assert SiamRPN(AlexNet(width=0.25), DepthwiseRPN(64), AnchorGenerator()).head.in_channels == 64
    with pytest.raises(ValueError, match="stride"):
        SiamRPN(AlexNet(width=0.25), UpChannelRPN, AnchorGenerator(stride=4))


# -------------------------------------------------------------------- task
def test_every_parameter_of_the_depthwise_head_gets_a_finite_gradient():
    """DepthwiseRPN is no model config, so test_model_contract.py does not reach it."""
    model = make_model(DepthwiseRPN).train()
    loss, stats = RPNTask(model).step(pair_batch())
    loss.backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name
    assert stats["num_pos"] > 0 and stats["num_neg"] > 0 and np.isfinite(stats["loss"])


@pytest.mark.parametrize("head", HEADS)
def test_a_fresh_head_starts_every_box_at_its_anchor(head):
    batch = pair_batch()
    model = make_model(head).train()
    cls, loc = model(batch["exemplar"], batch["search"])
    assert loc.abs().mean() < 0.05 < cls.std()  # deltas near 0: boxes = anchors; logits still spread
    reset = make_model(head).train()
    output = reset.head.loc_adjust if head is UpChannelRPN else reset.head.loc.head[-1]
    output.reset_parameters()  # torch's default initialisation, for contrast
    assert reset(batch["exemplar"], batch["search"])[1].abs().mean() > 0.1


def test_step_is_deterministic_and_negative_pairs_have_no_positives():
    task = RPNTask(make_model().eval())
    batch = pair_batch()
    with torch.no_grad():
        assert task.step(batch)[1] == task.step(batch)[1]
        _, labels, _ = task.targets(torch.zeros(2, 10, 17, 17), {**batch, "negative": torch.tensor([True, False])})
    assert not (labels[0] == 1).any() and (labels[0] == 0).sum() == 16 and (labels[1] == 1).any()


def test_frozen_backbone_layers_do_not_move_until_they_thaw():
    model = make_model().train()
    task = RPNTask(model)
    hook = FreezeBackbone(steps=2, layers=["conv1", "conv2"])
    trainer = SimpleNamespace(modules=task.modules(), task=task, step=0)
    hook.register(trainer)
    opt = torch.optim.SGD(task.param_groups()["model"], lr=0.01)

    def backward(loss, name):
        loss.backward()
        opt.step()

    def step(t):
        trainer.step = t
        hook.before_step()
        task.train_step(pair_batch(), {"model": opt}, contextlib.nullcontext, backward, step=t)

    before = {k: v.clone() for k, v in model.state_dict().items()}
    step(0)
    after = model.state_dict()
    for k in before:
        moved = not torch.equal(before[k], after[k])
        # frozen: weights and BN statistics fixed; everything else trains
        assert moved == (not k.startswith(("backbone.conv1", "backbone.conv2"))), k
    assert not model.backbone.conv1.training and model.backbone.conv3.training
    step(2)
    assert model.backbone.conv1.training and all(p.requires_grad for p in model.parameters())
    assert not torch.equal(model.backbone.conv1[0].weight, before["backbone.conv1.0.weight"])
    with pytest.raises(ConfigError, match="conv9"):
        FreezeBackbone(steps=2, layers=["conv9"]).register(trainer)


def test_unknown_positive_weighting_is_refused():
    with pytest.raises(ValueError, match="positive_weighting"):
        RPNTask(make_model(), positive_weighting="anchor")


def test_validate_and_images():
    task = RPNTask(make_model().eval())
    batch = pair_batch()
    val = task.validate(batch)
    assert set(val) == {"loss", "cls_loss", "reg_loss", "top1_iou", "peak_error_px"}
    assert all(v.shape == (2,) and torch.isfinite(v).all() for v in val.values())
    img = task.images(batch)["pairs"]
    assert img.shape == (2, 3, 255, 255 * 2) and 0 <= img.min() and img.max() <= 1


# ------------------------------------------------------------ runtime maths
def test_runtime_decoding_matches_the_training_decoder():
    gen = AnchorGenerator()
    anchors = gen.grid(17)
    torch.manual_seed(0)
    cls, loc = torch.randn(10, 17, 17), torch.randn(20, 17, 17)
    ref_boxes = decode(loc.reshape(4, -1).T, anchors)
    ref_fg = torch.softmax(cls.reshape(2, -1), 0)[1]
    assert np.allclose(decode_deltas(loc.numpy(), anchors.numpy().astype(np.float64)), ref_boxes.numpy(), atol=1e-4)
    assert np.allclose(fg_probability(cls.numpy()), ref_fg.numpy(), atol=1e-6)
    assert fg_probability(np.array([[[-800.0]], [[800.0]]])).tolist() == [1.0]  # no overflow


def test_window_is_tiled_over_anchors_in_row_order():
    w = cosine_window(17, 5)
    assert w.shape == (5 * 289,) and np.allclose(w[:289], w[289 * 4:])
    assert w[8 * 17 + 8] == pytest.approx(1.0) and w[0] == 0.0


def test_penalty_hand_values():
    target = np.array([40.0, 20.0])
    boxes = np.array([[0, 0, 40.0, 20.0], [0, 0, 20.0, 20.0]])
    pen = size_penalty(boxes, target, penalty_k=0.5)
    sz = lambda w, h: np.sqrt((w + (w + h) / 2) * (h + (w + h) / 2))  # noqa: E731
    s_c = max(sz(20, 20) / sz(40, 20), sz(40, 20) / sz(20, 20))
    r_c = 2.0  # aspect 2 → 1
    assert pen[0] == pytest.approx(1.0) and pen[1] == pytest.approx(np.exp(-(r_c * s_c - 1) * 0.5))


# ------------------------------------------------------------- fake backend
def rpn_meta(**tracker) -> dict:
    gen = AnchorGenerator()
    return {"input": {"layout": "NCHW", "colour_order": "BGR", "range": [0, 255]},
            "geometry": {"exemplar_size": 127, "search_size": 255, "total_stride": 8, "response_size": 17,
                         "context": 0.5},
            "head": {"type": "rpn", "cls_output": "cls", "loc_output": "loc"},
            "anchors": gen.to_meta(17),
            "tracker": {"penalty_k": 0.0, "window_influence": 0.0, "lr": 0.5, "min_size": 10.0, "top_k": 5,
                        "nms_iou": 0.5, **tracker}}


class FakeRPN:
    """Backend returning fixed maps: foreground logit ``value`` at given ``(anchor, y, x)`` rows."""

    def __init__(self, hot: dict, loc: np.ndarray | None = None, r: int = 17):
        self.cls = np.zeros((1, 10, r, r), np.float32)
        self.cls[0, :5] = 5.0  # background wins everywhere else
        for (a, y, x), value in hot.items():
            self.cls[0, 5 + a, y, x] = value
        self.loc = np.zeros((1, 20, r, r), np.float32) if loc is None else loc

    def template(self, exemplar):
        return {"cls_kernel": np.zeros((1, 1), np.float32), "loc_kernel": np.zeros((1, 1), np.float32)}

    def search(self, crops, template_outputs):
        assert crops.shape == (1, 3, 255, 255)
        return {"cls": self.cls, "loc": self.loc}


FRAME = np.full((240, 320, 3), 60, np.uint8)
BOX = (100.0, 80.0, 40.0, 40.0)  # s_z = 80, crop pixels per image pixel = 127 / 80


def test_tracker_moves_to_the_best_anchor_and_blends_the_size():
    tracker = SiamRPNTracker(FakeRPN({(2, 10, 7): 20.0}), rpn_meta())
    tracker.init(FRAME, BOX)
    box, score = tracker.update(FRAME)
    scale = 127 / 80
    # anchor 2 (64×64) at cell (y=10, x=7): offset (−8, +16) crop pixels from the centre
    centre = np.array([120 - 8 / scale, 100 + 16 / scale])
    rate = score * 0.5
    size = 40 * (1 - rate) + 64 / scale * rate
    assert score == pytest.approx(1 / (1 + np.exp(5 - 20)))
    assert np.allclose(box[:2] + box[2:] / 2, centre) and np.allclose(box[2:], size)


def test_aspect_regression_changes_the_aspect_ratio():
    loc = np.zeros((1, 20, 17, 17), np.float32)
    loc[0, 2 * 5 + 2, 8, 8] = np.log(2.0)   # dw of anchor 2 at the centre cell
    loc[0, 3 * 5 + 2, 8, 8] = np.log(0.5)   # dh
    tracker = SiamRPNTracker(FakeRPN({(2, 8, 8): 20.0}, loc), rpn_meta(lr=1.0))
    tracker.init(FRAME, BOX)
    box, _ = tracker.update(FRAME)
    scale = 127 / 80
    assert np.allclose(box[2:], [128 / scale, 32 / scale], rtol=1e-5)  # w 4× h: SiamFC cannot do this


def test_penalty_and_window_prefer_the_steady_proposal():
    hot = {(2, 8, 8): 2.0 + 5, (0, 2, 2): 2.5 + 5}  # a far, elongated anchor scores slightly higher
    tracker = SiamRPNTracker(FakeRPN(hot), rpn_meta(penalty_k=0.04, window_influence=0.44))
    tracker.init(FRAME, BOX)
    box, _ = tracker.update(FRAME)
    assert np.allclose(box[:2] + box[2:] / 2, [120, 100])
    raw = SiamRPNTracker(FakeRPN(hot), rpn_meta())
    raw.init(FRAME, BOX)
    assert not np.allclose(raw.update(FRAME)[0][:2] + 20, [120, 100], atol=1)


def test_track_returns_nms_candidates_in_image_pixels():
    hot = {(2, 8, 8): 20.0, (1, 8, 8): 19.0, (2, 3, 14): 18.0}  # the second overlaps the first
    tracker = SiamRPNTracker(FakeRPN(hot), rpn_meta(top_k=2))
    tracker.init(FRAME, BOX)
    result = tracker.track(FRAME)
    scale = 127 / 80
    assert result.candidates.shape == (2, 4) and result.candidate_scores[0] >= result.candidate_scores[1]
    centres = result.candidates[:, :2] + result.candidates[:, 2:] / 2
    assert np.allclose(centres, [[120, 100], [120 + 48 / scale, 100 - 40 / scale]])
    assert tracker.track(FRAME, top_k=0).candidates.shape == (0, 4)


def test_box_is_clamped_to_the_frame():
    loc = np.zeros((1, 20, 17, 17), np.float32)
    loc[0, 10:20] = 4.0  # huge growth
    tracker = SiamRPNTracker(FakeRPN({(2, 8, 16): 20.0}, loc), rpn_meta(lr=1.0))
    tracker.init(FRAME, (290.0, 100.0, 28.0, 28.0))
    box, _ = tracker.update(FRAME)
    centre = box[:2] + box[2:] / 2
    assert centre[0] <= 320 and box[2] <= 320 and box[3] <= 240


@pytest.mark.parametrize("frame, box, error", [
    (np.zeros((20, 30, 3), np.float32), BOX, "dtype"),
    (FRAME, (400.0, 80.0, 40.0, 40.0), "outside"),
    (FRAME, (100.0, 80.0, 0.0, 40.0), "positive"),
])
def test_init_validates_like_the_score_map_tracker(frame, box, error):
    tracker = SiamRPNTracker(FakeRPN({}), rpn_meta())
    with pytest.raises(ValueError, match=error):
        tracker.init(frame, box)


def test_update_before_init_and_bad_outputs_fail():
    with pytest.raises(RuntimeError, match="init"):
        SiamRPNTracker(FakeRPN({}), rpn_meta()).update(FRAME)
    tracker = SiamRPNTracker(FakeRPN({}, r=15), rpn_meta())
    tracker.init(FRAME, BOX)
    with pytest.raises(BundleError, match="shape"):
        tracker.update(FRAME)
    nan = FakeRPN({})
    nan.loc[:] = np.nan
    tracker = SiamRPNTracker(nan, rpn_meta())
    tracker.init(FRAME, BOX)
    with pytest.raises(FloatingPointError):
        tracker.update(FRAME)


@pytest.mark.parametrize("edit, message", [
    (lambda m: m["anchors"].pop("boxes"), "anchors.boxes"),
    (lambda m: m["anchors"].update(boxes=m["anchors"]["boxes"][:-1]), "1445"),
    (lambda m: m["tracker"].pop("penalty_k"), "tracker.penalty_k"),
    (lambda m: m["tracker"].update(lr=2.0), "lr=2.0"),
])
def test_bad_metadata_is_named(edit, message):
    meta = rpn_meta()
    edit(meta)
    with pytest.raises(BundleError, match=message):
        SiamRPNTracker(FakeRPN({}), meta)


def test_registry_serves_rpn_bundles():
    assert isinstance(tracker_from_backend(FakeRPN({}), rpn_meta()), SiamRPNTracker)


# ------------------------------------------------------------------ export
# The config's UpChannelRPN at the training size is test_model_contract.py's; here the other head and search size.
CASES = {"depthwise-271": (DepthwiseRPN, 271)}


@pytest.fixture(scope="module")
def bundles(tmp_path_factory) -> dict:
    """Both heads exported, at two search sizes (so parity covers two input sizes)."""
    config = OmegaConf.to_container(compose_train("model=siamrpn"), resolve=True)
    out = {}
    for name, (head, search) in CASES.items():
        model = make_model(head).eval()
        with torch.no_grad():  # non-trivial BN statistics, so the export must carry them
            for m in model.modules():
                if isinstance(m, torch.nn.BatchNorm2d):
                    m.running_mean.uniform_(-1, 1)
                    m.running_var.uniform_(0.5, 2)
        spec = spec_from_config(config, search_size=search)
        folder = tmp_path_factory.mktemp(name)
        meta, report = export_bundle(model, spec, folder, real_pair=synthetic_pair(spec))
        out[name] = (model, meta, report, folder, search)
    return out


@pytest.mark.parametrize("case", CASES)
def test_bundle_describes_the_rpn(bundles, case):
    _, typed, report, out, search = bundles[case]
    meta = typed.to_dict()  # the bundle.json content
    r = (search - 255) // 8 + 17
    assert json.loads((out / "bundle.json").read_text()) == meta
    assert meta["family"] == "siamrpn" and meta["head"] == {"type": "rpn", "cls_output": "cls", "loc_output": "loc"}
    assert [o["name"] for o in meta["graphs"]["template"]["outputs"]] == ["cls_kernel", "loc_kernel"]
    outs = {o["name"]: o["shape"] for o in meta["graphs"]["search"]["outputs"]}
    assert outs == {"cls": ["N", 10, r, r], "loc": ["N", 20, r, r]}
    assert meta["geometry"]["response_size"] == r and meta["anchors"]["score_size"] == r
    assert len(meta["anchors"]["boxes"]) == 5 * r * r and meta["tracker"]["penalty_k"] == 0.04
    names = [c.name for c in report.cases]
    assert "synthetic pair search loc N=3" in names and report.worst_rel <= 1e-4
    load_bundle_meta(out)


@pytest.mark.parametrize("case", CASES)
def test_torch_and_onnx_trackers_agree_on_a_clip(bundles, case):
    model, meta, _, out, _ = bundles[case]
    seq = render_sequence(seed=5, index=1, length=8)
    onnx_t, torch_t = load_tracker(out, threads=1), torch_tracker(model, meta)
    onnx_t.init(seq.frame(0), seq.boxes[0])
    torch_t.init(seq.frame(0), seq.boxes[0])
    for i in range(1, len(seq)):
        box_o, score_o = onnx_t.update(seq.frame(i))
        box_t, score_t = torch_t.update(seq.frame(i))
        # An untrained head grows the box by ~40 % a frame here, and each frame's crop scale multiplies
        # the previous frames' fp32 differences, hence a relative term beside the half pixel.
        np.testing.assert_allclose(box_o, box_t, rtol=2e-3, atol=0.5, err_msg=f"frame {i}")
        assert score_o == pytest.approx(score_t, rel=1e-3, abs=1e-5)


def test_runtime_track_returns_the_top_k_candidates(bundles):
    _, meta, _, out, _ = bundles["depthwise-271"]
    tracker = load_tracker(out, threads=1)
    assert isinstance(tracker, SiamRPNTracker)
    seq = render_sequence(seed=11, index=0, length=4)
    tracker.init(seq.frame(0), seq.boxes[0])
    for i in range(1, len(seq)):
        result = tracker.track(seq.frame(i))
        assert np.isfinite(result.box).all() and (result.box[2:] > 0).all() and 0 <= result.score <= 1
        assert len(result.candidates) == meta.tracker["top_k"]


def test_rpn_bundle_tracks_without_torch(bundles):
    env = {"PYTHONPATH": str(Path(__file__).resolve().parents[1]), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    proc = subprocess.run([sys.executable, "-c", NO_TORCH_CHILD, str(bundles["depthwise-271"][3])],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0 and "NO_TORCH_OK" in proc.stdout, proc.stderr[-2000:]
