"""Tracking speed of bundles and baselines on the same real frames, side by side in one process.

Runs every tracker over the same sequences of a benchmark (default: the
real-video ``val`` split) and interleaves them frame by frame: each frame is
decoded once, then every tracker's ``update`` is timed on it in turn (``init``
on the first frame likewise). Load from other processes drifts over minutes
(DESIGN.md: ±30 %); interleaving shares that drift between the trackers, so
their ratio holds even when the absolute fps do not. Prints fps per tracker
(frames / seconds inside ``init`` and ``update``) and each tracker's speed
relative to the first.

Usage::

    python scripts/realvideo_fps.py --bundle exported/siamfc_mobilenetv2 --baseline nanotrack \\
        --nanotrack-dir ../shared/peers/nanotrack_v2 [--split val] [--threads 2]
"""

from __future__ import annotations

import argparse
import functools
import sys
import time

from siamtrack.data.registry import READERS
from siamtrack.eval.baselines import make_baseline


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bundle", action="append", default=[], help="an exported bundle folder (repeatable)")
    parser.add_argument("--baseline", action="append", default=[], help="a baseline name (repeatable)")
    parser.add_argument("--nanotrack-dir", help="NanoTrack v2's model folder, for --baseline nanotrack")
    parser.add_argument("--benchmark", default="realvideo")
    parser.add_argument("--split", default="val")
    parser.add_argument("--threads", type=int, default=None, help="onnxruntime threads of the bundles")
    args = parser.parse_args(argv)
    from siamtrack.runtime import load_tracker

    makers = {}
    for bundle in args.bundle:
        makers[bundle.rstrip("/").split("/")[-1]] = functools.partial(load_tracker, bundle, threads=args.threads)
    for name in args.baseline:
        options = {"model_dir": args.nanotrack_dir} if name == "nanotrack" else {}
        makers[name] = functools.partial(make_baseline, name, **options)
    if not makers:
        raise SystemExit("give at least one --bundle or --baseline")
    seconds = dict.fromkeys(makers, 0.0)
    frames = 0
    for seq in READERS[args.benchmark](split=args.split):
        trackers = {name: make() for name, make in makers.items()}
        for i in range(len(seq)):
            frame = seq.frame(i)  # decoded once, outside every clock
            for name, tracker in trackers.items():
                start = time.perf_counter()
                if i == 0:
                    tracker.init(frame, seq.boxes[0])
                else:
                    tracker.update(frame)
                seconds[name] += time.perf_counter() - start
            frames += 1
    first = next(iter(makers))
    print(f"{args.benchmark} {args.split}: {frames} frames, trackers interleaved frame by frame")
    for name, spent in seconds.items():
        print(f"  {name:24s} {frames / spent:7.1f} fps   ({seconds[first] / spent:.2f}x {first})")


if __name__ == "__main__":
    sys.exit(main())
