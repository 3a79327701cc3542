"""The dataset registry: every reader by name, one kind each, a new one by one registration call."""

from __future__ import annotations

import re

import numpy as np
import pytest

from siamtrack.data.pairs import StillPairs, TrackingPairs
from siamtrack.data.readers import LoadReport
from siamtrack.data.registry import READERS, Reader, UnknownDatasetError, reader_of, register_reader
from siamtrack.data.sequence import Sequence
from tiny_datasets import write_got10k


#: siamtrack's own readers and their kinds (a reader added inside siamtrack or by a plugin adds to the registry).
BUILT_IN_KINDS = {"coco": "images", "got10k": "sequences", "lasot": "sequences", "otb": "sequences",
                  "photos": "sequences", "realvideo": "sequences", "synthetic": "sequences", "vid": "sequences",
                  "vot": "sequences"}


def test_the_built_in_readers_and_their_kinds():
    kinds = {name: reader.kind for name, reader in READERS.items()}
    assert {name: kinds.get(name) for name in BUILT_IN_KINDS} == BUILT_IN_KINDS
    assert set(kinds.values()) <= {"sequences", "images"}
    assert READERS["got10k"].eval_split == "val" and READERS["lasot"].eval_split == "test"
    assert READERS["got10k"].protocols == ("got10k",) and READERS["got10k"].options == ("min_cover",)
    assert READERS["synthetic"].root == "none" and READERS["photos"].root == "optional"
    assert all(isinstance(r, Reader) and r.summary for r in READERS.values())


@pytest.fixture
def registered():
    """Registers readers for one test and takes them out again (the registry is process-wide)."""
    names = []

    def register(name, **spec):
        names.append(name)
        return register_reader(name, **spec)

    yield register
    for name in names:
        READERS._readers.pop(name, None)  # noqa: SLF001 (test cleanup)


def test_a_new_reader_is_one_registration_and_trains_and_evaluates(registered, tmp_path):
    calls = []

    @registered("squares", root_help="any folder", splits=("train", "test"), eval_split="test",
                options=("min_cover",))
    def load_squares(root, split="train", min_cover=1, report=None) -> list[Sequence]:
        """Two tracks of a square that never moves (frames from a GOT-10k folder)."""
        calls.append((split, min_cover))
        seqs = [Sequence(f"sq{i}", np.tile([20.0, 20.0, 30.0, 30.0], (6, 1)), frame_paths=s.frame_paths)
                for i, s in enumerate(READERS["got10k"](root, split="train"))]
        report.sequences += len(seqs)
        return seqs

    write_got10k(tmp_path, n=2, length=6)
    assert load_squares.__name__ == "load_squares"  # the decorator hands the function back unchanged
    ds = TrackingPairs("squares", str(tmp_path), min_cover=3, verbose=False)
    assert calls == [("train", 3)] and [t.name for t in ds.tracks] == ["sq0", "sq1"]
    assert ds.name == f"squares:{tmp_path} (train)" and ds[0]["search"].shape == (3, 255, 255)
    report = LoadReport()
    assert len(READERS["squares"](tmp_path, split="test", report=report)) == 2 and report.sequences == 2
    with pytest.raises(ValueError, match="registered twice"):
        registered("squares")(lambda root, report=None: [])
    with pytest.raises(ValueError, match=r"no parameter\(s\) \['seed'\]"):
        registered("broken", options=("seed",))(lambda root, report=None: [])
    with pytest.raises(TypeError, match=r"takes no option\(s\) \['seed'\]; its options: \['min_cover'\]"):
        READERS["squares"](tmp_path, seed=1)


def test_readers_refuse_the_other_kind_and_unknown_names(tmp_path):
    with pytest.raises(ValueError, match="'coco' holds still images, not sequences: it trains through StillPairs"):
        TrackingPairs("coco", str(tmp_path))
    with pytest.raises(ValueError, match="'got10k' holds sequences, not still images: it trains through TrackingPairs"):
        StillPairs(str(tmp_path), "x.json", source="got10k")
    with pytest.raises(UnknownDatasetError, match=re.escape(f"unknown dataset 'trackingnet'; registered: "
                                                            f"{', '.join(sorted(READERS))} (")) as err:
        reader_of("trackingnet", "sequences")
    assert isinstance(err.value, KeyError) and "trackingnet" not in READERS
