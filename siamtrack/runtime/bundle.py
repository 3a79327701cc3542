"""The typed ``bundle.json`` contract (:class:`BundleMeta`): reading, validating and verifying a bundle.

A bundle is a folder written by ``siamtrack.export``::

    exported/<name>/
        bundle.json      metadata: graph names/shapes, input normalisation,
                         geometry, head type, tracker hyper-parameters, file hashes
        template.onnx    exemplar crop -> template outputs (e.g. "kernel")
        search.onnx      search crops + template outputs -> maps (e.g. "response")

:class:`BundleMeta` is ``bundle.json`` as typed dataclasses. It is built only
through :meth:`BundleMeta.from_dict`, which validates everything once: the
format version, the keys every bundle needs, strict value types
(:func:`get_int`, :func:`get_float`, :func:`get_bool`, :func:`get_str`:
``"false"`` is not a boolean, ``2.7`` not an integer, ``inf`` not a setting;
every error names the key), the geometry against the graphs' input shapes, the
input normalisation, and -- through the parser its head type registers
(:func:`register_head`) -- the tracker hyper-parameters, kept typed as
:attr:`BundleMeta.params`. :meth:`BundleMeta.to_dict` gives back exactly the
stored JSON (``BundleMeta.from_dict(d).to_dict() == d``): values keep their
JSON types, and keys this runtime does not know are carried along.

:func:`load_bundle_meta` reads a bundle folder: it trusts nothing but this
folder, so besides :meth:`BundleMeta.from_dict` it checks the SHA-256 of every
listed file before any session is built: a stale or hand-edited ONNX file
fails loudly instead of tracking with the wrong weights. The sessions' own
shapes are compared with the recorded ones by the onnxruntime backend
(:func:`check_session_shapes`).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from siamtrack.runtime.onnx_external import OnnxFormatError, external_tensors

__all__ = [
    "FORMAT_VERSION",
    "BUNDLE_FILE",
    "REQUIRED_KEYS",
    "HEAD_PARAMS",
    "BundleError",
    "BundleMeta",
    "FileEntry",
    "Geometry",
    "GraphIO",
    "Graphs",
    "HeadSpec",
    "InputSpec",
    "TensorSpec",
    "sha256_file",
    "load_bundle_meta",
    "register_head",
    "require",
    "require_mapping",
    "get_int",
    "get_float",
    "get_bool",
    "get_str",
    "geometry_values",
    "check_session_shapes",
    "check_output_shape",
    "INPUT_KEYS",
    "MAX_SIDE",
    "PREVIOUS_MARK",
]

#: Newest bundle format this runtime understands.
FORMAT_VERSION = 1

#: Name of the metadata file inside a bundle folder.
BUNDLE_FILE = "bundle.json"

#: ``.<name><PREVIOUS_MARK>*``: where an export moves the bundle ``<name>`` aside for a moment when the file
#: system cannot exchange two folders atomically (:mod:`siamtrack.export.staging`).
PREVIOUS_MARK = ".previous-"

#: Dotted keys every bundle must carry, whatever its head type. Head-specific
#: keys (e.g. ``head.response_output``) are checked by the parser of that head type.
REQUIRED_KEYS = (
    "format_version",
    "family",
    "files",
    "files.template",
    "files.template.path",
    "files.template.sha256",
    "files.search",
    "files.search.path",
    "files.search.sha256",
    "graphs",
    "graphs.template.inputs",
    "graphs.template.outputs",
    "graphs.search.inputs",
    "graphs.search.outputs",
    "input",
    "geometry",
    "head",
    "head.type",
    "tracker",
)

#: ``head.type`` -> ``parse(meta, where) -> typed tracker parameters`` (strict, naming the key), run by
#: :meth:`BundleMeta.from_dict`. Filled by :func:`siamtrack.runtime.registry.register_tracker`.
HEAD_PARAMS: dict[str, Callable[[Mapping[str, Any], str], Any]] = {}

_CHUNK = 1 << 20

#: Largest crop side, stride and response side a bundle may give (published crops: 127 to 287), so that
#: a bundle.json cannot make each frame's crops cost gigabytes.
MAX_SIDE = 1024


class BundleError(ValueError):
    """A bundle is missing, malformed, of an unknown version or fails its hash check."""


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 digest of a file, read in 1 MiB chunks.

    Args:
        path: File to hash.

    Returns:
        64 lowercase hex characters.
    """
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(_CHUNK), b""):
            digest.update(chunk)
    return digest.hexdigest()


def require(meta: Mapping[str, Any], dotted: str, where: str = "bundle.json") -> Any:
    """Return ``meta[a][b]...`` for ``dotted = "a.b..."`` or raise a clear error.

    Args:
        meta: Parsed bundle metadata.
        dotted: Key path such as ``"head.response_output"``.
        where: What to name in the error (usually the bundle.json path).

    Raises:
        BundleError: naming the first missing key of the path.
    """
    node: Any = meta
    walked: list[str] = []
    for part in dotted.split("."):
        walked.append(part)
        if not isinstance(node, Mapping) or part not in node:
            raise BundleError(f"{where} is missing the required key '{'.'.join(walked)}'")
        node = node[part]
    return node


_MISSING = object()


def _lookup(meta: Mapping[str, Any], dotted: str, where: str, default: Any) -> tuple[Any, bool]:
    """``(value, present)``: the stored value, or ``default`` when the key is absent and a default is given."""
    if default is not _MISSING:
        node: Any = meta
        for part in dotted.split("."):
            if not isinstance(node, Mapping) or part not in node:
                return default, False
            node = node[part]
        return node, True
    return require(meta, dotted, where), True


def _bad(where: str, dotted: str, need: str, value: Any) -> BundleError:
    # Shown as JSON, so "false" (a string) and false (a boolean) look different.
    shown = json.dumps(value) if _jsonable(value) else repr(value)
    return BundleError(f"{where}: {dotted}={shown} must be {need} (it is a JSON {_json_type(value)})")


def _json_type(value: Any) -> str:
    names = {bool: "boolean", int: "integer", float: "number", str: "string", list: "array", dict: "object",
             type(None): "null"}
    return names.get(type(value), type(value).__name__)


def _jsonable(value: Any) -> bool:
    try:
        json.dumps(value, allow_nan=False)
    except (TypeError, ValueError):
        return False
    return True


def get_int(meta: Mapping[str, Any], dotted: str, where: str = "bundle.json", minimum: int | None = None,
            default: Any = _MISSING, maximum: int | None = None) -> int:
    """A JSON integer at ``dotted`` (``true``, ``2.7`` and ``"3"`` are refused) in ``[minimum, maximum]``.

    Args:
        meta: Parsed bundle metadata.
        dotted: Key path, e.g. ``"tracker.scale_num"``.
        where: What to name in errors.
        minimum: Smallest allowed value.
        default: Returned when the key is absent (omit to make the key required).
        maximum: Largest allowed value (a bound on what the value makes the runtime allocate).

    Raises:
        BundleError: naming the key, for a missing key, another type or a value out of range.
    """
    value, present = _lookup(meta, dotted, where, default)
    if not present:
        return value
    if type(value) is not int:
        raise _bad(where, dotted, "an integer", value)
    if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
        if maximum is None:
            need = f"an integer >= {minimum}"
        else:
            need = f"an integer <= {maximum}" if minimum is None else f"an integer in [{minimum}, {maximum}]"
        raise _bad(where, dotted, need, value)
    return value


def get_float(meta: Mapping[str, Any], dotted: str, where: str = "bundle.json", low: float | None = None,
              high: float | None = None, low_open: bool = False, high_open: bool = False,
              default: Any = _MISSING) -> float:
    """A finite JSON number at ``dotted`` (integers accepted, booleans and strings not) within the bounds.

    Args:
        low, high: Bounds (``None``: unbounded); ``low_open`` / ``high_open`` exclude them.

    Raises:
        BundleError: naming the key, for a missing key, a non-number, NaN/inf or a value out of range.
    """
    value, present = _lookup(meta, dotted, where, default)
    if not present:
        return value
    if type(value) not in (int, float) or not math.isfinite(value):
        raise _bad(where, dotted, "a finite number", value)
    too_low = low is not None and (value <= low if low_open else value < low)
    too_high = high is not None and (value >= high if high_open else value > high)
    if too_low or too_high:
        if low is not None and high is not None:
            need = f"a number in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        elif low is not None:
            need = f"a number {'>' if low_open else '>='} {low:g}"
        else:
            need = f"a number {'<' if high_open else '<='} {high:g}"
        raise _bad(where, dotted, need, value)
    return float(value)


def get_bool(meta: Mapping[str, Any], dotted: str, where: str = "bundle.json", default: Any = _MISSING) -> bool:
    """A JSON boolean at ``dotted``: ``true``/``false`` only (not ``"false"``, not ``0``).

    Raises:
        BundleError: naming the key.
    """
    value, present = _lookup(meta, dotted, where, default)
    if present and type(value) is not bool:
        raise _bad(where, dotted, "true or false (a JSON boolean)", value)
    return value


def get_str(meta: Mapping[str, Any], dotted: str, where: str = "bundle.json") -> str:
    """A non-empty JSON string at ``dotted``.

    Raises:
        BundleError: naming the key.
    """
    value = require(meta, dotted, where)
    if type(value) is not str or not value:
        raise _bad(where, dotted, "a non-empty string", value)
    return value


def require_mapping(meta: Mapping[str, Any], dotted: str, where: str = "bundle.json") -> Mapping[str, Any]:
    """The JSON object at ``dotted`` (see :func:`require`).

    Raises:
        BundleError: for a missing key or a value that is not an object, naming the key.
    """
    value = require(meta, dotted, where)
    if not isinstance(value, Mapping):
        raise BundleError(f"{where}: {dotted} must be a mapping, got {type(value).__name__}")
    return value


def register_head(head_type: str, parse: Callable[[Mapping[str, Any], str], Any]) -> None:
    """Make :meth:`BundleMeta.from_dict` validate bundles of ``head_type`` with ``parse``.

    Args:
        head_type: A ``head.type`` value, e.g. ``"score_map"``.
        parse: ``(bundle.json dict, where) -> parameters``; raises :class:`BundleError` naming the key.
    """
    HEAD_PARAMS[head_type] = parse


def geometry_values(meta: Mapping[str, Any], where: str = "bundle.json") -> dict[str, Any]:
    """The ``geometry`` block, strictly typed: sides, stride and response size integers in [1, 1024], context > 0.

    Returns:
        ``{"exemplar_size", "search_size", "total_stride", "response_size": int, "context": float}``.

    Raises:
        BundleError: naming the key, for a missing key, a wrong type, an out-of-range value or a
            search side smaller than the exemplar side.
    """
    values: dict[str, Any] = {key: get_int(meta, f"geometry.{key}", where, minimum=1, maximum=MAX_SIDE)
                              for key in ("exemplar_size", "search_size", "total_stride", "response_size")}
    values["context"] = get_float(meta, "geometry.context", where, low=0.0, low_open=True)
    if values["search_size"] < values["exemplar_size"]:
        raise BundleError(f"{where}: geometry.search_size={values['search_size']} is smaller than "
                          f"geometry.exemplar_size={values['exemplar_size']}")
    return values


def _frozen(block: Mapping[str, Any]) -> Mapping[str, Any]:
    """A read-only copy of a stored JSON object (nothing outside can change it after validation)."""
    return MappingProxyType(copy.deepcopy(dict(block)))


def _thawed(block: Mapping[str, Any]) -> dict[str, Any]:
    return copy.deepcopy(dict(block))


def _unknown(block: Mapping[str, Any], known: Sequence[str]) -> Mapping[str, Any]:
    """The keys of ``block`` this runtime does not read, kept so :meth:`BundleMeta.to_dict` writes them back."""
    return _frozen({k: v for k, v in block.items() if k not in known})


def _present(pairs: Sequence[tuple[str, Any]], extra: Mapping[str, Any]) -> dict[str, Any]:
    """``pairs`` without the absent (``None``) ones, then the carried unknown keys."""
    out = {k: (_thawed(v) if isinstance(v, Mapping) else copy.deepcopy(v)) for k, v in pairs if v is not None}
    out.update(_thawed(extra))
    return out


@dataclass(frozen=True)
class FileEntry:
    """One entry of ``files``: a graph file inside the bundle (relative path) and its hex SHA-256."""

    path: str
    sha256: str
    extra: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, entry: Any, key: str, where: str) -> "FileEntry":
        """Raises: BundleError naming ``files.<key>`` unless an object with string ``path`` and ``sha256``."""
        if not isinstance(entry, Mapping) or "path" not in entry or "sha256" not in entry:
            raise BundleError(f"{where}: files.{key} must have 'path' and 'sha256'")
        for name in ("path", "sha256"):
            if type(entry[name]) is not str or not entry[name]:
                raise BundleError(f"{where}: files.{key}.{name} must be a non-empty string, got {entry[name]!r}")
        return cls(entry["path"], entry["sha256"], _unknown(entry, ("path", "sha256")))

    def to_dict(self) -> dict[str, Any]:
        """The stored JSON object."""
        return _present([("path", self.path), ("sha256", self.sha256)], self.extra)


@dataclass(frozen=True)
class TensorSpec:
    """A graph input or output: name, shape (integers; axis names such as ``"N"`` for dynamic axes), dtype."""

    name: str
    shape: tuple[int | str, ...]
    dtype: str | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, entry: Any, dotted: str, where: str) -> "TensorSpec":
        """Raises: BundleError naming ``dotted`` (e.g. ``graphs.search.outputs[1]``) for a malformed entry."""
        if not isinstance(entry, Mapping) or type(entry.get("name")) is not str:
            raise BundleError(f"{where}: {dotted} must be an object with a string 'name', got {entry!r}")
        shape = entry.get("shape")
        if not isinstance(shape, list) or not all(type(d) is int or type(d) is str for d in shape):
            raise BundleError(f"{where}: {dotted}.shape must be a list of integers and axis names, got {shape!r}")
        dtype = entry.get("dtype")
        if "dtype" in entry and type(dtype) is not str:
            raise BundleError(f"{where}: {dotted}.dtype must be a string, got {dtype!r}")
        return cls(entry["name"], tuple(shape), dtype, _unknown(entry, ("name", "shape", "dtype")))

    def to_dict(self) -> dict[str, Any]:
        """The stored JSON object."""
        return _present([("name", self.name), ("shape", list(self.shape)), ("dtype", self.dtype)], self.extra)


@dataclass(frozen=True)
class GraphIO:
    """``graphs.<graph>``: the recorded inputs (the crop or exemplar first) and outputs of one ONNX graph."""

    inputs: tuple[TensorSpec, ...]
    outputs: tuple[TensorSpec, ...]
    extra: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, block: Mapping[str, Any], graph: str, where: str) -> "GraphIO":
        """Raises: BundleError naming the entry, for inputs that are empty or unnamed or any malformed entry."""
        inputs, outputs = block["inputs"], block["outputs"]
        # The runtime finds the exemplar/crop input by position 0, so it must be named.
        if not isinstance(inputs, list) or not inputs or not isinstance(inputs[0], Mapping) \
                or "name" not in inputs[0]:
            raise BundleError(f"{where}: graphs.{graph}.inputs must be a non-empty list whose "
                              f"first entry has a 'name'")
        if not isinstance(outputs, list):
            raise BundleError(f"{where}: graphs.{graph}.outputs must be a list, got {type(outputs).__name__}")
        return cls(tuple(TensorSpec.from_dict(e, f"graphs.{graph}.inputs[{i}]", where) for i, e in enumerate(inputs)),
                   tuple(TensorSpec.from_dict(e, f"graphs.{graph}.outputs[{i}]", where)
                         for i, e in enumerate(outputs)),
                   _unknown(block, ("inputs", "outputs")))

    def to_dict(self) -> dict[str, Any]:
        """The stored JSON object."""
        return _present([("inputs", [t.to_dict() for t in self.inputs]),
                         ("outputs", [t.to_dict() for t in self.outputs])], self.extra)

    def output_names(self) -> list[str]:
        """Names of the outputs, in graph order."""
        return [t.name for t in self.outputs]


@dataclass(frozen=True)
class Graphs:
    """``graphs``: what ``template.onnx`` and ``search.onnx`` take and return."""

    template: GraphIO
    search: GraphIO
    extra: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The stored JSON object."""
        return _present([("template", self.template.to_dict()), ("search", self.search.to_dict())], self.extra)


@dataclass(frozen=True)
class InputSpec:
    """``input``: how a ``[S, S, 3]`` uint8 BGR crop becomes a network input (see
    :class:`~siamtrack.runtime.preprocess.InputTransform`).

    Attributes hold the values as stored, ``None`` where ``bundle.json`` omits
    the key; the properties apply the defaults (NCHW, BGR, range ``[0, 255]``,
    mean 0, std 1: raw SiamFC pixels).
    """

    layout: str | None = None
    colour_order: str | None = None
    range: list | None = None
    mean: list | None = None
    std: list | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    _KEYS = ("layout", "colour_order", "range", "mean", "std")

    @classmethod
    def from_dict(cls, spec: Mapping[str, Any], where: str = "bundle.json") -> "InputSpec":
        """Validate the ``input`` block.

        Raises:
            BundleError: for another layout or colour order, or malformed mean/std/range.
        """
        if not isinstance(spec, Mapping):
            raise BundleError(f"{where}: input must be a mapping, got {type(spec).__name__}")
        self = cls(*(copy.deepcopy(spec.get(k)) for k in cls._KEYS), _unknown(spec, cls._KEYS))
        layout = spec.get("layout", "NCHW")
        if layout != "NCHW":
            raise BundleError(f"input.layout {layout!r} is not supported (only 'NCHW')")
        order = str(spec.get("colour_order", "BGR")).upper()
        if order not in ("BGR", "RGB"):
            raise BundleError(f"input.colour_order must be 'BGR' or 'RGB', got {order!r}")
        lo, hi = self.value_range
        mean, std = self.normalisation
        if mean.shape != (3,) or std.shape != (3,) or np.any(std <= 0) or not hi > lo:
            raise BundleError(f"input block needs 3 means, 3 positive stds and range lo < hi; "
                              f"got mean={mean.tolist()} std={std.tolist()} range={[lo, hi]}")
        return self

    @property
    def rgb(self) -> bool:
        """Whether the model takes RGB (else BGR) channels."""
        return str(self.colour_order or "BGR").upper() == "RGB"

    @property
    def value_range(self) -> tuple[float, float]:
        """``(lo, hi)`` that pixel values 0 and 255 map to."""
        lo, hi = (float(v) for v in (self.range if self.range is not None else (0.0, 255.0)))
        return lo, hi

    @property
    def normalisation(self) -> tuple[np.ndarray, np.ndarray]:
        """``(mean, std)`` as flat float64 arrays, in the model's colour order."""
        mean = np.asarray(self.mean if self.mean is not None else (0.0, 0.0, 0.0), dtype=np.float64).reshape(-1)
        std = np.asarray(self.std if self.std is not None else (1.0, 1.0, 1.0), dtype=np.float64).reshape(-1)
        return mean, std

    def to_dict(self) -> dict[str, Any]:
        """The stored JSON object."""
        return _present([(k, getattr(self, k)) for k in self._KEYS], self.extra)


#: The keys of ``bundle.json``'s ``input`` block (and of a training config's ``model.input``).
INPUT_KEYS = InputSpec._KEYS


@dataclass(frozen=True)
class Geometry:
    """``geometry``: crop sides, network stride, response side and crop context (values as stored)."""

    exemplar_size: int
    search_size: int
    total_stride: int
    response_size: int
    context: float
    extra: Mapping[str, Any] = field(default_factory=dict)

    _KEYS = ("exemplar_size", "search_size", "total_stride", "response_size", "context")

    def to_dict(self) -> dict[str, Any]:
        """The stored JSON object."""
        return _present([(k, getattr(self, k)) for k in self._KEYS], self.extra)


@dataclass(frozen=True)
class HeadSpec:
    """``head``: its ``type`` picks the runtime tracker; ``options`` is the rest of the block as stored
    (output names such as ``response_output``, family extras), read by that head type's parameters."""

    type: str
    options: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The stored JSON object."""
        return {"type": self.type, **_thawed(self.options)}


def _check_version(meta: Mapping[str, Any], where: str) -> int:
    version = require(meta, "format_version", where)
    # bool is an int subclass; `true` is not a version.
    if not isinstance(version, int) or isinstance(version, bool):
        raise BundleError(f"{where}: format_version must be an integer, got {version!r}")
    if version > FORMAT_VERSION:
        raise BundleError(
            f"{where}: bundle format_version {version} is newer than this runtime supports "
            f"(<= {FORMAT_VERSION}); upgrade siamtrack or re-export with this version")
    if version < 1:
        raise BundleError(f"{where}: unknown bundle format_version {version} "
                          f"(this runtime reads 1..{FORMAT_VERSION})")
    return version


def _check_graph_geometry(graphs: Graphs, geometry: Mapping[str, Any], where: str) -> None:
    """``graphs.template.inputs[0]`` must be ``[1, 3, Z, Z]`` and ``graphs.search.inputs[0]`` ``[N, 3, S, S]``
    for ``Z = geometry.exemplar_size`` and ``S = geometry.search_size`` (axis names match any size)."""
    for graph, side, key in (("template", geometry["exemplar_size"], "exemplar_size"),
                             ("search", geometry["search_size"], "search_size")):
        shape = list(getattr(graphs, graph).inputs[0].shape)
        expected = [1 if graph == "template" else None, 3, side, side]
        if len(shape) != 4 or any(type(d) is int and e is not None and d != e for d, e in zip(shape, expected)):
            raise BundleError(f"{where}: graphs.{graph}.inputs[0].shape {shape} does not match geometry.{key}="
                              f"{side} (expected [{'1' if graph == 'template' else 'N'}, 3, {side}, {side}])")


def _optional(meta: Mapping[str, Any], key: str, kind: type, where: str) -> Any:
    """Top-level ``key`` if present (``None`` if not), which must be of JSON type ``kind``."""
    if key not in meta:
        return None
    value = meta[key]
    if not isinstance(value, kind) or isinstance(value, bool) or (kind is str and not value):
        need = {str: "a non-empty string", int: "an integer", Mapping: "an object"}[kind]
        raise BundleError(f"{where}: {key} must be {need}, got {value!r}")
    return _frozen(value) if kind is Mapping else value


@dataclass(frozen=True)
class BundleMeta:
    """``bundle.json``, typed and validated (module docstring); build it with :meth:`from_dict`.

    Attributes:
        format_version: Bundle format (``<=`` :data:`FORMAT_VERSION`).
        family: Model family, e.g. ``"siamfc"``, ``"siamrpn"``.
        files: ``"template"`` / ``"search"`` (and any other listed file) -> :class:`FileEntry`.
        graphs: The recorded graph inputs and outputs.
        input: Crop normalisation.
        geometry: Crop sides, stride, response side, context.
        head: Head type and its options.
        tracker: The ``tracker`` block as stored (read-only), e.g. for overrides; read
            it through :attr:`params`.
        anchors: The ``anchors`` block of anchor-based heads (read-only), else ``None``.
        precision: ``"fp32"`` / ``"int8"`` as stored, ``None`` if absent (see :attr:`precision_label`).
        siamtrack_version, opset: Provenance of the export, ``None`` if absent.
        source: Where the weights came from (checkpoint or imported file and hash), ``None`` if absent.
        quantization: Settings and int8-vs-fp32 agreement of an int8 bundle, ``None`` if absent.
        extra: Top-level keys this runtime does not read, written back unchanged.
        params: The tracker parameters of the head type (e.g.
            :class:`~siamtrack.runtime.siamfc.ScoreMapParams`), validated by
            :meth:`from_dict`; ``None`` for a head type with no registered parser.
    """

    format_version: int
    family: str
    files: Mapping[str, FileEntry]
    graphs: Graphs
    input: InputSpec
    geometry: Geometry
    head: HeadSpec
    tracker: Mapping[str, Any]
    anchors: Mapping[str, Any] | None = None
    precision: str | None = None
    siamtrack_version: str | None = None
    opset: int | None = None
    source: Mapping[str, Any] | None = None
    quantization: Mapping[str, Any] | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)
    params: Any = field(default=None, compare=False, repr=False)

    _KEYS = ("format_version", "family", "siamtrack_version", "opset", "precision", "files", "graphs", "input",
             "geometry", "head", "tracker", "anchors", "source", "quantization")

    @classmethod
    def from_dict(cls, meta: Mapping[str, Any], where: str = "bundle.json", *,
                  require_files: bool = True) -> "BundleMeta":
        """Validate ``bundle.json`` content and type it.

        Args:
            meta: The parsed JSON object.
            where: What errors name (usually the bundle.json path).
            require_files: Demand the ``files`` entries; only the exporter turns
                this off, to check its metadata before the graphs (and so their
                hashes) exist.

        Returns:
            The :class:`BundleMeta`; its :meth:`to_dict` equals ``meta``.

        Raises:
            BundleError: if the format version is unknown or newer than
                :data:`FORMAT_VERSION`, a required key is missing (the key is
                named), a value has the wrong type or range or the geometry
                disagrees with the graph input shapes (named), or the head
                type's tracker parameters are invalid (named).
        """
        if not isinstance(meta, Mapping):
            raise BundleError(f"{where} must hold a JSON object, got {type(meta).__name__}")
        version = _check_version(meta, where)
        for key in REQUIRED_KEYS:
            if require_files or not key.startswith("files"):
                require(meta, key, where)
        graphs_block = require_mapping(meta, "graphs", where)
        graphs = Graphs(*(GraphIO.from_dict(require_mapping(meta, f"graphs.{g}", where), g, where)
                          for g in ("template", "search")), _unknown(graphs_block, ("template", "search")))
        geometry = geometry_values(meta, where)
        _check_graph_geometry(graphs, geometry, where)
        files = meta.get("files", {})
        if not isinstance(files, Mapping):
            raise BundleError(f"{where}: 'files' must be a mapping, got {type(files).__name__}")
        head = require_mapping(meta, "head", where)
        parse = HEAD_PARAMS.get(get_str(meta, "head.type", where))
        return cls(
            format_version=version,
            family=get_str(meta, "family", where),
            files=MappingProxyType({key: FileEntry.from_dict(entry, key, where) for key, entry in files.items()}),
            graphs=graphs,
            input=InputSpec.from_dict(meta["input"], where),
            geometry=Geometry(*(meta["geometry"][k] for k in Geometry._KEYS),
                              _unknown(meta["geometry"], Geometry._KEYS)),
            head=HeadSpec(head["type"], _unknown(head, ("type",))),
            tracker=_frozen(require_mapping(meta, "tracker", where)),
            anchors=_optional(meta, "anchors", Mapping, where),
            precision=_optional(meta, "precision", str, where),
            siamtrack_version=_optional(meta, "siamtrack_version", str, where),
            opset=_optional(meta, "opset", int, where),
            source=_optional(meta, "source", Mapping, where),
            quantization=_optional(meta, "quantization", Mapping, where),
            extra=_unknown(meta, cls._KEYS),
            params=parse(meta, where) if parse is not None else None,
        )

    def to_dict(self) -> dict[str, Any]:
        """The ``bundle.json`` content (a new, plain JSON-ready dict)."""
        blocks: dict[str, Any] = {"files": {k: e.to_dict() for k, e in self.files.items()},
                                  "graphs": self.graphs.to_dict(), "input": self.input.to_dict(),
                                  "geometry": self.geometry.to_dict(), "head": self.head.to_dict()}
        return _present([(k, blocks.get(k, getattr(self, k))) for k in self._KEYS], self.extra)

    #: Fields :meth:`replace` may change: what an export records, not what tracking reads.
    _RECORDS = ("files", "precision", "source", "quantization")

    def replace(self, **changes: Any) -> "BundleMeta":
        """A copy with new ``files``, ``precision``, ``source`` or ``quantization`` (the exporter's records).

        Everything tracking reads (geometry, head, tracker ...) changes only
        through :meth:`from_dict`, which validates it.

        Raises:
            TypeError: for another field.
        """
        other = sorted(set(changes) - set(self._RECORDS))
        if other:
            raise TypeError(f"BundleMeta.replace changes only {list(self._RECORDS)}, not {other}; build a changed "
                            "bundle.json with BundleMeta.from_dict(...) so it is validated")
        if "files" in changes:
            changes["files"] = MappingProxyType(dict(changes["files"]))
        for key in ("source", "quantization"):
            if changes.get(key) is not None:
                changes[key] = _frozen(changes[key])
        return dataclasses.replace(self, **changes)

    @property
    def precision_label(self) -> str:
        """``precision``, or ``"fp32"`` for bundles that do not record it."""
        return self.precision or "fp32"

    def write(self, bundle_dir: str | Path) -> Path:
        """Write :meth:`to_dict` as ``bundle_dir/bundle.json`` (indented, as the exporter always has)."""
        path = Path(bundle_dir) / BUNDLE_FILE
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path


def check_session_shapes(meta: BundleMeta, graph: str, inputs: Sequence[tuple[str, Sequence]],
                         outputs: Sequence[tuple[str, Sequence]], where: str = "bundle.json") -> None:
    """Compare a loaded graph's own input/output shapes with those ``bundle.json`` records.

    Args:
        meta: Verified bundle metadata.
        graph: ``"template"`` or ``"search"``.
        inputs, outputs: ``(name, shape)`` of the session's inputs and outputs
            (onnxruntime reports a dynamic axis as a string or ``None``).

    Raises:
        BundleError: for a name the bundle records whose fixed size differs from the graph's.
    """
    io = getattr(meta.graphs, graph)
    for kind, actual in (("inputs", inputs), ("outputs", outputs)):
        recorded = {t.name: list(t.shape) for t in getattr(io, kind)}
        for name, shape in actual:
            stored = recorded.get(name)
            if stored is None:
                continue
            fixed = [(a, b) for a, b in zip(shape, stored) if type(a) is int and type(b) is int]
            if len(shape) != len(stored) or any(a != b for a, b in fixed):
                raise BundleError(f"{where}: {graph}.onnx {kind[:-1]} {name!r} has shape {list(shape)}, but "
                                  f"graphs.{graph}.{kind} records {stored}; the bundle.json does not describe "
                                  "these graphs: re-export the bundle")


def check_output_shape(meta: Mapping[str, Any], name: str, trailing: list[int], key: str, where: str) -> None:
    """If ``meta`` records the search graph's outputs, output ``name`` must be ``[N, *trailing]``.

    Args:
        meta: Bundle metadata (without ``graphs``, e.g. for a test backend, nothing is checked).
        name: Output name from the ``head`` block.
        trailing: Expected sizes after the batch axis (axis names match anything).
        key: The setting the sizes come from, named in the error.

    Raises:
        BundleError: when the output is missing or its recorded shape differs.
    """
    graphs = meta.get("graphs")
    search = graphs.get("search") if isinstance(graphs, Mapping) else None
    outputs = search.get("outputs") if isinstance(search, Mapping) else None
    if not isinstance(outputs, list):
        return  # a backend without recorded graphs (tests, adapters): the shape is checked per frame
    shapes = {o.get("name"): o.get("shape") for o in outputs if isinstance(o, Mapping)}
    if name not in shapes:
        raise BundleError(f"{where}: the search graph outputs {sorted(map(str, shapes))} lack {name!r} named in "
                          "the bundle's head")
    shape = shapes[name]
    if not isinstance(shape, list) or len(shape) != len(trailing) + 1 or any(
            type(d) is int and d != t for d, t in zip(shape[1:], trailing)):
        raise BundleError(f"{where}: graphs.search.outputs {name!r} has shape {shape}, which does not match "
                          f"{key} (expected [N, {', '.join(map(str, trailing))}])")


def _check_files(meta: BundleMeta, bundle_dir: Path, where: str) -> None:
    root = bundle_dir.resolve()
    for key, entry in meta.files.items():
        path = (bundle_dir / entry.path).resolve()
        # Bundles are copied around as folders; a path escaping it is a broken bundle.
        if root not in path.parents:
            raise BundleError(f"{where}: files.{key} path {entry.path!r} lies outside the bundle")
        if not path.is_file():
            raise BundleError(f"bundle file '{entry.path}' (files.{key}) is missing from "
                              f"{bundle_dir}; re-export the bundle")
        actual = sha256_file(path)
        if actual != entry.sha256.lower():
            raise BundleError(f"bundle file '{entry.path}' (files.{key}) in {bundle_dir} was "
                              f"modified: sha256 {actual} != {entry.sha256} recorded in "
                              f"{BUNDLE_FILE}; re-export the bundle")
        if path.suffix == ".onnx":
            _refuse_external_data(path, entry.path, key, bundle_dir)


def _refuse_external_data(path: Path, name: str, key: str, bundle_dir: Path) -> None:
    """A listed ONNX graph must hold all its tensors: data in other files is covered by no hash."""
    try:
        external = external_tensors(path)
    except OnnxFormatError as err:
        raise BundleError(f"bundle file '{name}' (files.{key}) in {bundle_dir} is not a valid ONNX model "
                          f"({err}); re-export the bundle") from err
    if external:
        tensor, location = external[0]
        raise BundleError(
            f"bundle file '{name}' (files.{key}) in {bundle_dir} keeps {len(external)} tensor(s) in external "
            f"data files (e.g. {tensor!r} in {location or '?'!r}), which the hashes in {BUNDLE_FILE} do not "
            "cover; siamtrack loads only self-contained graphs: save the model with its tensors inside "
            "(onnx.save_model(model, path, save_as_external_data=False)) and re-export the bundle")


def load_bundle_meta(bundle_dir: str | Path, verify_files: bool = True) -> BundleMeta:
    """Read ``bundle.json``, validate it (:meth:`BundleMeta.from_dict`) and check the file hashes.

    Args:
        bundle_dir: Bundle folder (a path to its ``bundle.json`` is accepted too).
        verify_files: Hash every file in ``files`` (leave on outside tests).

    Returns:
        The :class:`BundleMeta`; ``.to_dict()`` is the stored JSON.

    Raises:
        BundleError: if the folder or ``bundle.json`` is missing or not JSON (or
            nested too deeply to read), :meth:`BundleMeta.from_dict` refuses it, or a
            listed file lies outside the folder, is missing, its SHA-256 differs
            or, for an ONNX graph, it keeps tensors in external data files that
            no hash covers (the file is named).
    """
    bundle_dir = Path(bundle_dir)
    if bundle_dir.name == BUNDLE_FILE and bundle_dir.is_file():
        bundle_dir = bundle_dir.parent
    meta_path = bundle_dir / BUNDLE_FILE
    if not bundle_dir.is_dir():
        aside = sorted(bundle_dir.parent.glob(f".{bundle_dir.name}{PREVIOUS_MARK}*"))
        hint = (f"; an interrupted export left the previous bundle in {aside[0]}: export again (that moves it "
                f"back first) or rename it to {bundle_dir.name}") if aside else ""
        raise BundleError(f"bundle folder {bundle_dir} does not exist{hint}")
    if not meta_path.is_file():
        raise BundleError(f"{bundle_dir} is not a bundle: {BUNDLE_FILE} not found")
    where = str(meta_path)
    try:
        raw = json.loads(meta_path.read_text(encoding="utf-8"))
        meta = BundleMeta.from_dict(raw, where)  # copies every block: as deep as the JSON
    except json.JSONDecodeError as err:
        raise BundleError(f"{where} is not valid JSON: {err}") from err
    except UnicodeDecodeError as err:
        raise BundleError(f"{where} is not UTF-8 text (byte {err.start}: {err.reason})") from err
    except RecursionError as err:  # e.g. [[[[...]]]] 100000 deep: no bundle.json looks like that
        raise BundleError(f"{where} is nested too deeply to be a bundle.json") from err
    if verify_files:
        _check_files(meta, bundle_dir, where)
    return meta
