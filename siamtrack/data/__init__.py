"""Training and evaluation data.

Torch-free (numpy + cv2, importable by the evaluation code): ``render`` (the
first renderer), ``scene`` (the full renderer), ``augment`` (the crop and
degradation path shared by every pair source), ``readers`` (one module per
dataset layout: GOT-10k, OTB-style, VOT-style, ILSVRC VID, LaSOT, COCO, and the
generated benchmarks) and ``registry`` (``READERS[name]``: every reader by name,
for the pair samplers and for ``siamtrack-eval benchmark=<name>``), ``sequence``
and ``sequences`` (synthetic and photo benchmark clips), ``appearance`` (the
procedural looks the pair and clip programs draw), ``photos`` (photo folders
and the packaged photo splits) and ``photo_appearance`` (looks cut from photos). Torch datasets:
``synthetic`` (``data=synthetic``), ``synthetic_v1`` (``data=synthetic_v1``),
``image_pairs`` (``data=images``: any folder of photos) and ``pairs``
(real-data pairs and mixtures: ``data=got10k|otb|vot|vid|lasot|coco|mix``).
"""
