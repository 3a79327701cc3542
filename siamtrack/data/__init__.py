"""Training and evaluation data.

Torch-free (numpy + cv2, importable by the evaluation code): ``render`` (the
first renderer), ``scene`` (the full renderer), ``augment`` (the crop and
degradation path shared by every pair source), ``readers`` (GOT-10k,
OTB-style, VOT-style, ILSVRC VID), ``sequence`` and ``sequences`` (synthetic
benchmark clips). Torch datasets: ``synthetic`` (``data=synthetic``),
``synthetic_v1`` (``data=synthetic_v1``) and ``pairs`` (real-data pairs and
mixtures: ``data=got10k|otb|vot|vid|mix``).
"""
