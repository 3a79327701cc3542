"""The generated benchmarks as readers: ``synthetic`` (rendered clips) and ``photos`` (clips cut from photos).

Registered beside the dataset readers so ``siamtrack-eval benchmark=synthetic``
or ``benchmark=photos`` is looked up like a folder on disk. The clips are made
in memory from their options (``seed``, ``num_sequences``, ``length``; for
``photos`` also ``photo_split``, or a root folder of photos instead); the
renderers are imported only when a benchmark is read.
"""

from __future__ import annotations

from siamtrack.data.readers.common import LoadReport
from siamtrack.data.registry import register_reader
from siamtrack.data.sequence import Sequence

__all__ = ["read_synthetic", "read_photos"]


def _count(sequences: list[Sequence], report: LoadReport | None) -> list[Sequence]:
    if report is not None:
        report.sequences += len(sequences)
        report.frames += sum(len(s) for s in sequences)
    return sequences


@register_reader("synthetic", root="none", options=("seed", "num_sequences", "length"))
def read_synthetic(seed: int = 0, num_sequences: int = 20, length: int = 100,
                   report: LoadReport | None = None) -> list[Sequence]:
    """The synthetic one-pass benchmark (:func:`~siamtrack.data.sequences.synthetic_benchmark`, renderer 1)."""
    from siamtrack.data.sequences import synthetic_benchmark

    return _count(synthetic_benchmark(seed=int(seed), num_sequences=int(num_sequences), length=int(length)), report)


def _describe_photos(sequences: list[Sequence], root: str | None = None, photo_split: str = "eval",
                     **_: object) -> dict:
    from siamtrack.data.photos import benchmark_record

    return benchmark_record(sequences, None if root else photo_split, root)


@register_reader("photos", root="optional", root_help="a folder of photos to cut the clips from, instead of "
                 "photo_split", options=("photo_split", "seed", "num_sequences", "length"), describe=_describe_photos)
def read_photos(root: str | None = None, photo_split: str = "eval", seed: int = 0, num_sequences: int = 24,
                length: int = 100, report: LoadReport | None = None) -> list[Sequence]:
    """The photo benchmark (:func:`~siamtrack.data.sequences.photo_benchmark`): clips cut from real photos.

    The report's notes say which photos the clips were cut from and list the
    packaged photo splits (``eval`` is never trained on).
    """
    from siamtrack.data.photos import describe_splits
    from siamtrack.data.sequences import photo_benchmark

    sequences = photo_benchmark(split=str(photo_split), seed=int(seed), num_sequences=int(num_sequences),
                                length=int(length), root=root)
    if report is not None:
        used = sorted({n for s in sequences for n in s.meta.get("photos", ())})
        report.notes.append(f"photo benchmark: {len(sequences)} clips cut from "
                            f"{f'folder {root}' if root else f'split {photo_split}'}; photos used: {', '.join(used)}")
        report.notes.append(f"packaged photo splits:\n{describe_splits()}")
    return _count(sequences, report)
