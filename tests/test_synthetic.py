"""The synthetic pair generator: determinism, worker independence, crop geometry."""

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from siamtrack.data.sequences import ATTRIBUTES, render_sequence, synthetic_benchmark
from siamtrack.data.synthetic import PairConfig, SyntheticPairs, render_pair

SMALL = dict(frame_size=(160, 160), target_size=(16.0, 40.0), clutter=(1, 3))


def test_item_is_a_pure_function_of_seed_and_index():
    ds = SyntheticPairs(seed=3, length=10, **SMALL)
    a, b = ds[4], SyntheticPairs(seed=3, length=10, **SMALL)[4]
    for k in a:
        assert torch.equal(a[k], b[k])
    assert not torch.equal(ds[4]["search"], ds[5]["search"])
    assert not torch.equal(ds[4]["search"], SyntheticPairs(seed=4, length=10, **SMALL)[4]["search"])


def test_shapes_ranges_and_box_near_the_centre():
    cfg = PairConfig(search_size=239, shift=4.0, **SMALL)
    for i in range(6):
        pair = render_pair(0, i, cfg)
        assert pair["exemplar"].shape == (127, 127, 3) and pair["exemplar"].dtype == np.uint8
        assert pair["search"].shape == (239, 239, 3)
        x, y, w, h = pair["box"]
        assert w > 0 and h > 0
        # the crop is centred on the target up to the ±4 px shift
        assert abs(x + w / 2 - 239 / 2) <= 4 + 1e-6 and abs(y + h / 2 - 239 / 2) <= 4 + 1e-6


def test_dataloader_workers_give_the_same_batches_as_the_main_process():
    ds = SyntheticPairs(seed=1, length=8, **SMALL)
    serial = list(DataLoader(ds, batch_size=4, num_workers=0))
    parallel = list(DataLoader(ds, batch_size=4, num_workers=2, multiprocessing_context="spawn"))
    for s, p in zip(serial, parallel):
        assert torch.equal(s["search"], p["search"]) and torch.equal(s["box"], p["box"])


def test_unknown_option_is_rejected_with_the_valid_names():
    with pytest.raises(TypeError, match="shfit"):
        SyntheticPairs(shfit=3)


def test_sequences_are_deterministic_and_tagged():
    a, b = render_sequence(0, 2, length=8), render_sequence(0, 2, length=8)
    assert all(np.array_equal(x, y) for x, y in zip(a.frames, b.frames))
    assert np.array_equal(a.boxes, b.boxes)
    assert set(a.attributes) <= set(ATTRIBUTES)
    bench = synthetic_benchmark(seed=0, num_sequences=3, length=5)
    assert [len(s) for s in bench] == [5, 5, 5] and len({s.name for s in bench}) == 3
    assert np.all(bench[0].boxes[:, 2:] > 0)


def test_sequence_motion_is_smooth():
    seq = render_sequence(1, 0, length=30)
    centres = seq.boxes[:, :2] + seq.boxes[:, 2:] / 2
    step = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    size = np.sqrt(seq.boxes[:, 2] * seq.boxes[:, 3]).mean()
    assert step.max() < 0.9 * size  # no teleporting, even with fast motion
