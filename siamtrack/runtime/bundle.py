"""Reading and verifying an exported tracker bundle (``bundle.json`` + ONNX files).

A bundle is a folder written by ``siamtrack.export``::

    exported/<name>/
        bundle.json      metadata: graph names/shapes, input normalisation,
                         geometry, head type, tracker hyper-parameters, file hashes
        template.onnx    exemplar crop -> template outputs (e.g. "kernel")
        search.onnx      search crops + template outputs -> maps (e.g. "response")

The runtime trusts nothing but this folder, so it checks the format version,
the keys it needs and the SHA-256 of every listed file before building
sessions: a stale or hand-edited ONNX file fails loudly instead of tracking
with the wrong weights.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

__all__ = [
    "FORMAT_VERSION",
    "BUNDLE_FILE",
    "REQUIRED_KEYS",
    "BundleError",
    "sha256_file",
    "load_bundle_meta",
    "require",
]

#: Newest bundle format this runtime understands.
FORMAT_VERSION = 1

#: Name of the metadata file inside a bundle folder.
BUNDLE_FILE = "bundle.json"

#: Dotted keys every bundle must carry, whatever its head type. Head-specific
#: keys (e.g. ``head.response_output``) are checked by the tracker that needs them.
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

_CHUNK = 1 << 20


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


def require(meta: dict, dotted: str, where: str = "bundle.json") -> Any:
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
        if not isinstance(node, dict) or part not in node:
            raise BundleError(f"{where} is missing the required key '{'.'.join(walked)}'")
        node = node[part]
    return node


def _check_version(meta: dict, where: str) -> None:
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


def _check_graph_inputs(meta: dict, where: str) -> None:
    # The runtime finds the exemplar/crop input by position 0, so it must be named.
    for graph in ("template", "search"):
        inputs = meta["graphs"][graph]["inputs"]
        if not isinstance(inputs, list) or not inputs or not isinstance(inputs[0], dict) \
                or "name" not in inputs[0]:
            raise BundleError(f"{where}: graphs.{graph}.inputs must be a non-empty list whose "
                              f"first entry has a 'name'")


def _check_files(meta: dict, bundle_dir: Path, where: str) -> None:
    files = meta["files"]
    if not isinstance(files, dict):
        raise BundleError(f"{where}: 'files' must be a mapping, got {type(files).__name__}")
    root = bundle_dir.resolve()
    for key, entry in files.items():
        if not isinstance(entry, dict) or "path" not in entry or "sha256" not in entry:
            raise BundleError(f"{where}: files.{key} must have 'path' and 'sha256'")
        path = (bundle_dir / entry["path"]).resolve()
        # Bundles are copied around as folders; a path escaping it is a broken bundle.
        if root not in path.parents:
            raise BundleError(f"{where}: files.{key} path {entry['path']!r} lies outside the bundle")
        if not path.is_file():
            raise BundleError(f"bundle file '{entry['path']}' (files.{key}) is missing from "
                              f"{bundle_dir}; re-export the bundle")
        actual = sha256_file(path)
        if actual != str(entry["sha256"]).lower():
            raise BundleError(f"bundle file '{entry['path']}' (files.{key}) in {bundle_dir} was "
                              f"modified: sha256 {actual} != {entry['sha256']} recorded in "
                              f"{BUNDLE_FILE}; re-export the bundle")


def load_bundle_meta(bundle_dir: str | Path, verify_files: bool = True) -> dict:
    """Read ``bundle.json`` and check version, required keys and file hashes.

    Args:
        bundle_dir: Bundle folder (a path to its ``bundle.json`` is accepted too).
        verify_files: Hash every file in ``files`` (leave on outside tests).

    Returns:
        The parsed metadata dict, exactly as stored.

    Raises:
        BundleError: if the folder or ``bundle.json`` is missing or not JSON, the
            format version is unknown or newer than :data:`FORMAT_VERSION`, a
            required key is missing (the key is named), or a listed file is
            missing or its SHA-256 differs (the file is named).
    """
    bundle_dir = Path(bundle_dir)
    if bundle_dir.name == BUNDLE_FILE and bundle_dir.is_file():
        bundle_dir = bundle_dir.parent
    meta_path = bundle_dir / BUNDLE_FILE
    if not bundle_dir.is_dir():
        raise BundleError(f"bundle folder {bundle_dir} does not exist")
    if not meta_path.is_file():
        raise BundleError(f"{bundle_dir} is not a bundle: {BUNDLE_FILE} not found")
    where = str(meta_path)
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise BundleError(f"{where} is not valid JSON: {err}") from err
    if not isinstance(meta, dict):
        raise BundleError(f"{where} must hold a JSON object, got {type(meta).__name__}")
    _check_version(meta, where)
    for key in REQUIRED_KEYS:
        require(meta, key, where)
    _check_graph_inputs(meta, where)
    if verify_files:
        _check_files(meta, bundle_dir, where)
    return meta
