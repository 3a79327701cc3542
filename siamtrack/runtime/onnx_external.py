"""Find the tensors of an ONNX file whose data lives in other files (ONNX "external data"), without ``onnx``.

A bundle's hashes cover the files ``bundle.json`` lists. An ONNX graph may
keep initializers outside itself (``data_location: EXTERNAL``, a path in
``external_data``), which onnxruntime reads from beside the graph: bytes no
hash covers, so zeroing part of a ``w.bin`` would change the scores with no
error. :func:`external_tensors` lists such tensors by reading the protobuf
wire format directly (the runtime does not depend on the ``onnx`` package),
so :func:`siamtrack.runtime.bundle.load_bundle_meta` can refuse the bundle.

Only the message paths that can hold a ``TensorProto`` are followed
(field numbers from ``onnx.proto``): ``ModelProto.graph`` (7) and
``.functions`` (25); ``GraphProto.node`` (1), ``.initializer`` (5) and
``.sparse_initializer`` (15); ``NodeProto.attribute`` (5);
``FunctionProto.node`` (7); ``AttributeProto.t`` (5), ``.g`` (6),
``.tensors`` (10), ``.graphs`` (11), ``.sparse_tensor`` (22) and
``.sparse_tensors`` (23); ``SparseTensorProto.values`` (1) and ``.indices`` (2).
A ``TensorProto`` is external when its ``data_location`` (14) is 1 or it has
``external_data`` entries (13); its ``name`` is field 8 and an entry's
``key``/``value`` are fields 1 and 2.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["OnnxFormatError", "external_tensors"]

# Protobuf wire types.
_VARINT, _FIXED64, _BYTES, _FIXED32 = 0, 1, 2, 5

# message kind -> {field number: kind of the sub-message found there}
_MODEL, _GRAPH, _NODE, _FUNCTION, _ATTRIBUTE, _TENSOR, _SPARSE = range(7)
_CHILDREN: dict[int, dict[int, int]] = {
    _MODEL: {7: _GRAPH, 25: _FUNCTION},
    _GRAPH: {1: _NODE, 5: _TENSOR, 15: _SPARSE},
    _NODE: {5: _ATTRIBUTE},
    _FUNCTION: {7: _NODE},
    _ATTRIBUTE: {5: _TENSOR, 6: _GRAPH, 10: _TENSOR, 11: _GRAPH, 22: _SPARSE, 23: _SPARSE},
    _SPARSE: {1: _TENSOR, 2: _TENSOR},
}
_TENSOR_NAME, _TENSOR_EXTERNAL, _TENSOR_LOCATION = 8, 13, 14
_ENTRY_KEY, _ENTRY_VALUE = 1, 2

#: Graphs nest (a Loop body inside an If branch ...); deeper than this is not a graph siamtrack exports.
_MAX_DEPTH = 64


class OnnxFormatError(ValueError):
    """The file is not a well-formed ONNX protobuf (truncated, or not ONNX at all)."""


def _varint(data: memoryview, pos: int) -> tuple[int, int]:
    value, shift = 0, 0
    while True:
        if pos >= len(data):
            raise OnnxFormatError("truncated varint")
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, pos
        shift += 7
        if shift > 63:
            raise OnnxFormatError("varint longer than 10 bytes")


def _fields(data: memoryview):
    """``(field number, wire type, value)`` of one message: an int for varints, a memoryview for bytes."""
    pos = 0
    while pos < len(data):
        key, pos = _varint(data, pos)
        number, wire = key >> 3, key & 7
        if wire == _VARINT:
            value, pos = _varint(data, pos)
        elif wire == _BYTES:
            length, pos = _varint(data, pos)
            if pos + length > len(data):
                raise OnnxFormatError(f"field {number} runs past the end of its message")
            value, pos = data[pos:pos + length], pos + length
        elif wire in (_FIXED64, _FIXED32):
            pos += 8 if wire == _FIXED64 else 4
            value = None
        else:  # groups (3, 4) are not used by onnx.proto
            raise OnnxFormatError(f"unexpected protobuf wire type {wire} (field {number})")
        if pos > len(data):
            raise OnnxFormatError(f"field {number} runs past the end of its message")
        yield number, wire, value


def _tensor(data: memoryview) -> tuple[str, str] | None:
    """``(name, location)`` of an external ``TensorProto``, ``None`` for one stored inline."""
    name, location, external = "", "", False
    for number, wire, value in _fields(data):
        if number == _TENSOR_NAME and wire == _BYTES:
            name = bytes(value).decode("utf-8", "replace")
        elif number == _TENSOR_LOCATION and wire == _VARINT:
            external = external or value == 1
        elif number == _TENSOR_EXTERNAL and wire == _BYTES:
            external = True
            entry = {k: bytes(v).decode("utf-8", "replace") for k, w, v in _fields(value) if w == _BYTES}
            if entry.get(_ENTRY_KEY) == "location":
                location = entry.get(_ENTRY_VALUE, "")
    return (name, location) if external else None


def _walk(data: memoryview, kind: int, depth: int, found: list[tuple[str, str]]) -> None:
    if depth > _MAX_DEPTH:
        raise OnnxFormatError(f"sub-graphs nested more than {_MAX_DEPTH} deep")
    if kind == _TENSOR:
        tensor = _tensor(data)
        if tensor is not None:
            found.append(tensor)
        return
    children = _CHILDREN[kind]
    for number, wire, value in _fields(data):
        if wire == _BYTES and number in children:
            _walk(value, children[number], depth + 1, found)


def external_tensors(path: str | Path) -> list[tuple[str, str]]:
    """The tensors of an ONNX model file stored outside it.

    Args:
        path: An ``.onnx`` file.

    Returns:
        ``(tensor name, external file location)`` for each such tensor, in file
        order (the location is ``""`` when the entry names none); empty for a
        self-contained model.

    Raises:
        OnnxFormatError: if the file is not a well-formed ONNX protobuf.
        OSError: if it cannot be read.
    """
    found: list[tuple[str, str]] = []
    _walk(memoryview(Path(path).read_bytes()), _MODEL, 0, found)
    return found
