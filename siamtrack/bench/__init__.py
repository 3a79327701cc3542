"""Throughput measurements behind ``siamtrack-bench`` (data, train, runtime).

Speed goals live here, never in timed tests: every function prints figures and
returns them as JSON-ready dicts. On a shared machine absolute times drift, so
each command interleaves the variants it compares in rounds and reports ratios
measured in one run.
"""
