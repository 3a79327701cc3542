"""Evaluation of trackers and exported bundles: metrics, runner, readers, reports.

Nothing here imports torch: trackers are judged only through their
``init`` / ``update`` protocol (ONNX bundles via :mod:`siamtrack.runtime`).
"""

from siamtrack.eval.baselines import BASELINES, StaticTracker, TemplateMatchingTracker, make_baseline
from siamtrack.eval.metrics import (AggregateMetrics, SequenceMetrics, aggregate, center_error,
                                    evaluate_sequence, iou_xywh, precision_curve, success_auc,
                                    success_curve)
from siamtrack.eval.otb import load_otb
from siamtrack.eval.report import format_table, print_table, save_json, save_plots
from siamtrack.eval.runner import (BenchmarkResult, RunResult, Tracker, evaluate_trackers, run_benchmark,
                                   run_sequence)

__all__ = [
    "AggregateMetrics", "BASELINES", "BenchmarkResult", "RunResult", "SequenceMetrics", "StaticTracker",
    "TemplateMatchingTracker", "Tracker", "aggregate", "center_error", "evaluate_sequence",
    "evaluate_trackers", "format_table", "iou_xywh", "load_otb", "make_baseline", "precision_curve",
    "print_table", "run_benchmark", "run_sequence", "save_json", "save_plots", "success_auc",
    "success_curve",
]
