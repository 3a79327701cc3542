"""The data configs compose to the same resolved ``data`` node as before they shared a base.

``data_config_nodes.json`` holds ``OmegaConf.to_container(cfg.data, resolve=True)``
of every case below, composed at commit 47828eb, when each of got10k, otb,
vot, vid, lasot and mix spelled every key out. Hydra's defaults list (the
files under ``configs/data/_base/``) must give the same nodes: the same keys,
values and interpolation results (key order is not compared: nothing reads it).
One change since, on purpose: mix gained ``sources: {}`` and its train node
``readers``/``reader_pairs`` (issue 37: any registered reader joins a mix by name,
so a new reader never edits mix.yaml, nor this file, again).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from siamtrack.cli._hydra import CONFIG_DIR

NODES = Path(__file__).with_name("data_config_nodes.json")

ROOTS = ["data.root=/data/set"]
#: case name -> overrides of configs/train.yaml
CASES: dict[str, list[str]] = {  # one per config (roots set: they flow into the train and val nodes)
    "got10k_keys": ["data=got10k", *ROOTS, "data.frame_range=50", "data.min_size=4", "data.seed=3",
                    "data.exemplar_size=111"],
    "otb": ["data=otb"],
    "vot": ["data=vot", *ROOTS],
    "vid_root": ["data=vid", *ROOTS],
    "lasot_test": ["data=lasot", *ROOTS, "data.split=test", "data.max_aspect=4"],
    "coco_root": ["data=coco", *ROOTS, "data.annotations=/data/instances.json"],
    "mix_roots": ["data=mix", *[f"data.{k}_root=/data/{k}" for k in ("got10k", "vid", "otb", "vot", "images", "lasot",
                                                                     "coco")],
                  "data.coco_annotations=/data/instances.json", "data.frame_range=30",
                  "data.train.sources.synthetic.weight=0.5"],
}


def resolved_data(cases: dict[str, list[str]]) -> dict[str, dict]:
    """Case name -> resolved ``data`` node (one Hydra initialisation for all: it costs most of the time)."""
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return {case: OmegaConf.to_container(compose("train", overrides=overrides).data, resolve=True)
                for case, overrides in cases.items()}


@pytest.fixture(scope="module")
def nodes() -> dict[str, dict]:
    return resolved_data(CASES)


@pytest.mark.parametrize("case", sorted(CASES))
def test_data_config_resolves_as_before(case, nodes):
    assert nodes[case] == json.loads(NODES.read_text())[case]
