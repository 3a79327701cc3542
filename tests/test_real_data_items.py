"""Real-data pair items stay bit for bit what they were before the dataset registry existed.

The digests below were computed with the code of commit 47828eb
(``TrackingPairs`` calling ``readers.load_dataset``'s if-chain, one YAML per
layout) on the tiny folders of :mod:`tiny_datasets`: the pair sources built
directly (every layout, the real-data extras, negatives), and ``data=mix``
built from its config with every root set (every reader, in the mix's source
order; train and val). ``test_data_configs.py`` pins the resolved node of every
data config, which with the direct sources pins their items. A digest that
changes means seeded runs on real data no longer reproduce: fix the code, do
not update the digest (unless numpy or OpenCV themselves changed their output,
which the message then has to say).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from siamtrack.cli._hydra import CONFIG_DIR
from siamtrack.data.pairs import StillPairs, TrackingPairs
from test_procedural_streams import digest
from tiny_datasets import write_coco, write_got10k, write_lasot, write_otb, write_vid, write_vot

EXPECTED = {
    "got10k": "98d4c0220a2cb1a87a71ae936e0f6f4350a745b1",
    "got10k_extras": "7b5a880c6480d0fd23d6925c938aa16a7c65ca5b",
    "got10k_val": "3e1dd2edeaf5ccf983869ab7e54b63f7aa313824",
    "otb": "8fd1019a8696edb9f5be7277556de6fc60a5dbdb",
    "vot": "cc340589cef9a3c34c4cc5ccadc0b87f9fe27737",
    "vid": "8b41d01466adff3c68c3ac02bd68268044862afa",
    "lasot": "634fc1d07c7eea7e062f6b865912e7067bd12ef1",
    "lasot_test": "2139d2e6bde425c953ae469302637f5d9b423e9f",
    "coco": "9b31c6a6fcefa8352a6417277f599526c0350a79",
    "coco_negatives": "b81a1ee611315870f41069f9e8157d1e34eb250f",
    "config_mix": "0bb9eee4202368a83d62f938c9ce324e3b147453",
}


@pytest.fixture(scope="module")
def roots(tmp_path_factory) -> dict[str, Path]:
    """One tiny folder per layout (GOT-10k and VID with a train and a val split)."""
    base = tmp_path_factory.mktemp("datasets")
    out = {name: base / name for name in ("got10k", "otb", "vot", "vid", "lasot", "coco")}
    write_got10k(out["got10k"], "train", n=3, length=12)
    write_got10k(out["got10k"], "val", n=2, length=8)
    write_otb(out["otb"])
    write_vot(out["vot"])
    write_vid(out["vid"])
    write_vid(out["vid"], split="val")
    write_lasot(out["lasot"])
    out["coco_json"] = write_coco(out["coco"])
    return out


def pair_digest(ds, count: int) -> str:
    """Items ``0..count-1`` of ``ds`` as the uint8 crops, box and flag they are made of."""
    out = []
    for i in range(count):
        item = ds[i]
        out += [item[k].numpy() if isinstance(item[k], torch.Tensor) else np.asarray(item[k])
                for k in ("exemplar", "search", "box", "negative")]
    return digest(out)


def direct(name: str, roots: dict[str, Path]):
    """The pair source of case ``name``, built without a config."""
    r = {k: str(v) for k, v in roots.items()}
    if name == "got10k":
        return TrackingPairs("got10k", r["got10k"], verbose=False)
    if name == "got10k_extras":
        return TrackingPairs("got10k", r["got10k"], seed=3, min_cover=0, frame_range=3, negative_prob=0.5,
                             aspect_jitter=0.2, flip_prob=0.5, verbose=False)
    if name == "got10k_val":
        return TrackingPairs("got10k", r["got10k"], split="val", seed=5, shift=32.0, verbose=False)
    if name in ("otb", "vot", "vid", "lasot"):
        return TrackingPairs(name, r[name], min_size=4.0, verbose=False)
    if name == "lasot_test":
        return TrackingPairs("lasot", r["lasot"], split="test", negative_prob=0.3, min_size=4.0, verbose=False)
    if name == "coco":
        return StillPairs(str(roots["coco"] / "images"), r["coco_json"], min_size=8.0, verbose=False)
    if name == "coco_negatives":
        return StillPairs(str(roots["coco"] / "images"), r["coco_json"], seed=2, min_size=8.0, negative_prob=0.5,
                          verbose=False)
    raise KeyError(name)


def from_config(layout: str, roots: dict[str, Path]):
    """``(train, val)`` of ``data=<layout>`` with the tiny roots (and small enough size filters)."""
    assert layout == "mix"
    overrides = [f"data.{k}_root={roots[k]}" for k in ("got10k", "vid", "otb", "vot", "lasot")]
    overrides += [f"data.coco_root={roots['coco'] / 'images'}", f"data.coco_annotations={roots['coco_json']}",
                  "+data.train.sources.coco.dataset.min_size=8", "+data.train.sources.lasot.dataset.min_size=4"]
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("train", overrides=[f"data={layout}", *overrides])
    data = cfg.data
    return instantiate(data.train, verbose=False), instantiate(data.val)


CASES = [n for n in EXPECTED if not n.startswith("config_")]


@pytest.mark.parametrize("name", CASES)
def test_pair_sources_are_bit_identical(name, roots):
    assert pair_digest(direct(name, roots), 6) == EXPECTED[name], name


@pytest.mark.parametrize("layout", [n.removeprefix("config_") for n in EXPECTED if n.startswith("config_")])
def test_data_configs_give_bit_identical_items(layout, roots):
    train, val = from_config(layout, roots)
    assert {train.source_of(i)[0] for i in range(16)} == set(range(len(train.names))) == set(range(7))
    parts = (pair_digest(train, 16), pair_digest(val, 2))
    got = digest([np.frombuffer(p.encode(), np.uint8) for p in parts])
    assert got == EXPECTED[f"config_{layout}"], layout
