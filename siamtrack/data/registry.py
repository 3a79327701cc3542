"""The dataset registry: every reader by name, for training and for evaluation (numpy + cv2 + stdlib, no torch).

``READERS[name]`` is a :class:`Reader`. Called as
``READERS[name](root, split=..., report=..., **options)`` it returns a list of
:class:`~siamtrack.data.sequence.Sequence` (kind ``"sequences"``: ``got10k``,
``otb``, ``vot``, ``vid``, ``lasot``, and the generated benchmarks
``synthetic`` and ``photos``) or an
:class:`~siamtrack.data.readers.coco.AnnotatedImages` (kind ``"images"``: still
images with boxes, ``coco``). The same entry serves

* training: :class:`~siamtrack.data.pairs.TrackingPairs` ``(layout=<name>)``
  samples pairs from a sequence reader's tracks, :class:`~siamtrack.data.pairs.StillPairs`
  ``(source=<name>)`` from an image reader's boxes (``configs/data/<name>.yaml``);
* evaluation: ``siamtrack-eval benchmark=<name> root=<folder>`` runs on a sequence reader's sequences.

A new reader is one module in ``siamtrack/data/readers/`` (pytracking's
pattern: the package's modules are imported on first lookup, so nothing else
lists it)::

    from siamtrack.data.registry import register_reader

    @register_reader("trackingnet", root_help="folder holding TRAIN_0/ ... and TEST/", splits=("train", "test"),
                     eval_split="test")
    def load_trackingnet(root, split="train", report=None) -> list[Sequence]:
        ...  # one Sequence per track; fill report (a LoadReport) with what was read and skipped

plus, to train on it, a ``configs/data/trackingnet.yaml`` whose defaults are
``_base/tracking`` with ``train.layout: trackingnet`` (see ``configs/data/otb.yaml``),
or, in a mixture, ``data=mix +data.sources.trackingnet.root=DIR`` with no file at all.
A reader registered from a module elsewhere works as well once that module is
imported: every app's ``plugins=[mypkg]`` (:mod:`siamtrack.plugins`) does that.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

__all__ = ["READERS", "Reader", "UnknownDatasetError", "register_reader", "reader_of"]

READERS_PACKAGE = "siamtrack.data.readers"


class UnknownDatasetError(KeyError, ValueError):
    """A name no reader is registered under (a ``KeyError`` for mapping use, a ``ValueError`` for config errors)."""

    def __str__(self) -> str:  # KeyError would print the repr of the message
        return str(self.args[0])


@dataclass(frozen=True)
class Reader:
    """A registered dataset reader and how to call it.

    Attributes:
        name: Registry name (``data.train.layout``, ``benchmark=``).
        load: The reader function: ``load(root, split=..., report=..., **options)``
            (``root`` left out for ``root="none"``, ``split`` for a reader without ``splits``).
        kind: ``"sequences"`` (returns ``list[Sequence]``) or ``"images"`` (returns ``AnnotatedImages``).
        root: ``"required"``, ``"optional"`` or ``"none"`` (generated data).
        root_help: What the root folder holds, for messages.
        splits: The splits the reader tells apart, the training default first; ``()``: none.
        eval_split: The split ``siamtrack-eval`` reads when ``split`` is not given.
        options: Further keyword arguments of ``load`` that a caller fills from settings of the
            same name (GOT-10k: ``min_cover``, a pair-config field; ``synthetic``: ``seed``,
            ``num_sequences``, ``length``, keys of ``configs/eval.yaml``).
        protocols: Evaluation protocols a benchmark of this reader implies (``got10k``: ``got10k``).
        describe: ``describe(sequences, root, **options) -> dict``, what the data was made from,
            recorded in ``results.json`` under the reader's name (``photos``: the photos' digests).
        evaluation_only: Never trained on (``realvideo``): the training samplers refuse it by name,
            so the footage that judges the recipes cannot leak into them.
    """

    name: str
    load: Callable[..., Any]
    kind: Literal["sequences", "images"] = "sequences"
    root: Literal["required", "optional", "none"] = "required"
    root_help: str = "a dataset folder"
    splits: tuple[str, ...] = ()
    eval_split: str | None = None
    options: tuple[str, ...] = ()
    protocols: tuple[str, ...] = ()
    describe: Callable[..., dict] | None = field(default=None, compare=False)
    evaluation_only: bool = False

    @property
    def summary(self) -> str:
        """The first line of the reader function's docstring."""
        return (inspect.getdoc(self.load) or self.name).splitlines()[0]

    def __call__(self, root: Any = None, split: str | None = None, report: Any = None, **options: Any):
        """Read the dataset.

        Args:
            root: Dataset folder (ignored for ``root="none"``).
            split: One of :attr:`splits` (``None``: the first; ignored by a reader without splits).
            report: A :class:`~siamtrack.data.readers.common.LoadReport` to fill (a fresh one when ``None``).
            **options: Keyword arguments among :attr:`options`.

        Raises:
            ValueError: if a required root is missing.
            TypeError: on an option the reader does not take, naming the ones it does.
        """
        from siamtrack.data.readers.common import LoadReport

        unknown = sorted(set(options) - set(self.options))
        if unknown:
            raise TypeError(f"dataset {self.name!r} takes no option(s) {unknown}; its options: {list(self.options)}")
        if self.root == "required" and not root:
            evaluate = ", root=<folder> to evaluate on it" if self.kind == "sequences" else ""
            raise ValueError(f"dataset {self.name!r} needs a root folder (data.root=<folder> to train on it"
                             f"{evaluate}): {self.root_help}")
        kwargs: dict[str, Any] = dict(options, report=report if report is not None else LoadReport())
        if self.root != "none":
            kwargs["root"] = root
        if self.splits:
            kwargs["split"] = split or self.splits[0]
        return self.load(**kwargs)


class _Registry(Mapping):
    """Name -> :class:`Reader`; the first lookup imports every module of :data:`READERS_PACKAGE`."""

    def __init__(self) -> None:
        self._readers: dict[str, Reader] = {}
        self._discovered = False

    def _all(self) -> dict[str, Reader]:
        if not self._discovered:
            self._discovered = True  # before importing: a module may look a reader up while it loads
            package = importlib.import_module(READERS_PACKAGE)
            for module in pkgutil.iter_modules(package.__path__):
                importlib.import_module(f"{READERS_PACKAGE}.{module.name}")
        return self._readers

    def add(self, reader: Reader) -> None:
        other = self._readers.get(reader.name)
        if other is not None and other.load is not reader.load:
            raise ValueError(f"dataset reader {reader.name!r} registered twice: {other.load.__module__}."
                             f"{other.load.__qualname__} and {reader.load.__module__}.{reader.load.__qualname__}")
        self._readers[reader.name] = reader

    def __getitem__(self, name: str) -> Reader:
        readers = self._all()
        if name not in readers:
            raise UnknownDatasetError(f"unknown dataset {name!r}; registered: {', '.join(sorted(readers))} (a new "
                                      f"one is a module with @register_reader in siamtrack/data/readers/ or in a "
                                      f"plugin named by plugins=[...], see siamtrack.data.registry)")
        return readers[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._all())

    def __len__(self) -> int:
        return len(self._all())


#: Every registered reader by name.
READERS: Mapping[str, Reader] = _Registry()


def register_reader(name: str, **spec: Any) -> Callable[[Callable], Callable]:
    """Decorator: register the function as reader ``name`` (``spec``: the other :class:`Reader` fields).

    The function is returned unchanged, so it stays callable directly. Declared
    ``options`` must be keyword parameters of the function.

    Raises:
        ValueError: if ``name`` is taken by another function, or an option is not a parameter.
    """
    def decorate(load: Callable) -> Callable:
        reader = Reader(name=name, load=load, **spec)
        params = inspect.signature(load).parameters
        missing = [o for o in (*reader.options, "report") if o not in params]
        if missing:
            raise ValueError(f"dataset reader {name!r} ({load.__qualname__}): no parameter(s) {missing}")
        READERS.add(reader)  # type: ignore[attr-defined]
        return load

    return decorate


def reader_of(name: str, kind: Literal["sequences", "images"], training: bool = False) -> Reader:
    """``READERS[name]``, checked to be of ``kind``: tracks for TrackingPairs and evaluation, boxes for StillPairs.

    Args:
        name: Registry name.
        kind: What the caller reads.
        training: The caller samples training pairs: an :attr:`Reader.evaluation_only` reader is refused.

    Raises:
        ValueError: for an unknown name, a reader of the other kind (saying what it is for), or an
            evaluation-only reader asked for by a training sampler.
    """
    reader = READERS[name]
    if training and reader.evaluation_only:
        raise ValueError(f"dataset {name!r} is for evaluation only and is never trained on (it chooses and "
                         f"judges recipes: `siamtrack-eval benchmark={name}`); train on another dataset "
                         f"(data=got10k, data=images, ...)")
    if reader.kind != kind:
        if reader.kind == "images":
            raise ValueError(f"dataset {name!r} holds still images, not sequences: it trains through StillPairs "
                             f"(data={name}) and cannot be tracked or evaluated on")
        raise ValueError(f"dataset {name!r} holds sequences, not still images: it trains through TrackingPairs "
                         f"(layout={name}, data={name})")
    return reader
