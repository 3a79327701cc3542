"""Evaluation of trackers and exported bundles: metrics, protocols, runner, reports, sweeps.

Nothing here imports torch: trackers are judged only through their
``init`` / ``update`` protocol (ONNX bundles via :mod:`siamtrack.runtime`,
imported lazily by :mod:`siamtrack.eval.bundles`). The GOT-10k toolkit
wrapper lives in :mod:`siamtrack.eval.got10k_interop` and imports the optional
``got10k`` package only when used. Benchmarks are read by the dataset readers
of :mod:`siamtrack.data.registry` (numpy + cv2), the same ones training uses.
"""

from siamtrack.eval.baselines import (BASELINES, OpenCVTracker, StaticTracker, TemplateMatchingTracker,
                                      available_baselines, available_opencv_trackers, make_baseline)
from siamtrack.eval.detection import DetectionMetrics, DetectionSettings, detection_metrics
from siamtrack.eval.metrics import (AggregateMetrics, SequenceMetrics, aggregate, aggregate_by_attribute,
                                    center_error, evaluate_sequence, iou_xywh, normalized_center_error,
                                    precision_curve, success_auc, success_curve, target_present)
from siamtrack.eval.report import format_table, print_table, save_csv, save_json, save_plots
from siamtrack.eval.runner import (BenchmarkResult, RunResult, Tracker, evaluate_trackers, run_benchmark,
                                   run_sequence)
from siamtrack.eval.vot import (VotAggregate, VotBenchmark, VotRun, VotSettings, aggregate_vot,
                                expected_average_overlap, expected_overlap_curve, run_vot_sequence, score_vot)

__all__ = [
    "AggregateMetrics", "BASELINES", "BenchmarkResult", "DetectionMetrics", "DetectionSettings", "OpenCVTracker",
    "RunResult", "SequenceMetrics", "StaticTracker", "TemplateMatchingTracker", "Tracker", "VotAggregate",
    "VotBenchmark", "VotRun", "VotSettings", "aggregate", "aggregate_by_attribute", "aggregate_vot",
    "available_baselines", "available_opencv_trackers", "center_error", "detection_metrics", "evaluate_sequence",
    "evaluate_trackers", "expected_average_overlap", "expected_overlap_curve", "format_table", "iou_xywh",
    "make_baseline", "normalized_center_error", "precision_curve", "print_table",
    "run_benchmark", "run_sequence", "run_vot_sequence", "save_csv", "save_json", "save_plots", "score_vot",
    "success_auc", "success_curve", "target_present",
]
