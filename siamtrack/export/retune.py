"""A bundle with new tracker settings, from the bundle alone (no checkpoint, no torch).

A bundle's tracker hyper-parameters (window influence, scale step, penalty,
learning rate, ...) live only in ``bundle.json``'s ``tracker`` block; the
graphs do not depend on them. Once a sweep (``siamtrack-eval -m
tracker.window_influence=...``) on a validation suite has chosen a setting,
:func:`retune_bundle` bakes it in: the graphs are copied byte for byte (their
SHA-256 checked before and after), the ``tracker`` block is updated and
validated as the runtime validates it, and ``source.retuned`` records the
settings before and the overrides, so the bundle says how it was made.
``siamtrack-export bundle=<folder> output=<folder> +tracker.<key>=<value>``
runs it.
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from siamtrack.eval.bundles import apply_tracker_overrides
from siamtrack.export.staging import staged_bundle
from siamtrack.runtime.bundle import BundleError, BundleMeta, load_bundle_meta

__all__ = ["retune_bundle"]


def _previous_retune(meta: BundleMeta, bundle: Path) -> Mapping[str, Any]:
    """``source.retuned`` of a bundle retuned before (empty if not), checked to be the record this module writes.

    Raises:
        BundleError: naming the key, when it or its ``tracker_before`` / ``overrides`` is not a JSON object.
    """
    previous = (meta.source or {}).get("retuned", {})
    where = bundle / "bundle.json"
    if not isinstance(previous, Mapping):
        raise BundleError(f"{where}: source.retuned must be an object (as siamtrack-export bundle= writes it), "
                          f"got a JSON {type(previous).__name__}; remove it or re-export the bundle")
    for key in ("tracker_before", "overrides"):
        if key in previous and not isinstance(previous[key], Mapping):
            raise BundleError(f"{where}: source.retuned.{key} must be an object, got {previous[key]!r}")
    return previous


def retune_bundle(bundle: str | Path, output: str | Path, overrides: Mapping[str, Any],
                  allow_new_keys: bool = False) -> BundleMeta:
    """Write ``bundle`` to ``output`` with its ``tracker`` block updated by ``overrides``.

    Args:
        bundle: A bundle folder (verified: ``bundle.json`` and every graph's SHA-256).
        output: Destination folder; may be ``bundle`` itself. It changes only
            once the new bundle verified (a failure leaves it as it was).
        overrides: Tracker key → value; every key must already be in the bundle's
            ``tracker`` block unless ``allow_new_keys``.
        allow_new_keys: Accept keys the block lacks, for optional keys the tracker
            reads with a default (e.g. ``template_rate`` on an older bundle); the
            runtime's parser still refuses a value it does not read correctly.

    Returns:
        The written bundle's metadata, read back and verified before it was published.

    Raises:
        ValueError: for no overrides or an unknown key (named, with the valid keys).
        siamtrack.runtime.BundleError: for a bundle that fails verification or a value
            the tracker refuses (the key is named).
    """
    if not overrides:
        raise ValueError("retuning a bundle needs tracker overrides, e.g. +tracker.window_influence=0.3")
    bundle = Path(bundle)
    meta = load_bundle_meta(bundle)  # refuses graphs with external data too: no hash would cover it in the copy
    previous = _previous_retune(meta, bundle)  # retuned before: keep the exported settings as "before"
    retuned = {"tracker_before": previous.get("tracker_before", dict(meta.tracker)),
               "overrides": {**previous.get("overrides", {}), **overrides}}
    tuned = apply_tracker_overrides(meta, overrides, allow_new_keys, where=str(bundle))
    tuned = tuned.replace(source={**(meta.source or {}), "retuned": retuned})
    with staged_bundle(output) as stage:
        for entry in meta.files.values():
            shutil.copyfile(bundle / entry.path, stage / entry.path)
        tuned.write(stage)
        written = load_bundle_meta(stage)  # the copies hash as bundle.json says, before anything is published
    return written
