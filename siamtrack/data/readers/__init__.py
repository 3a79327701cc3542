"""Readers for the tracking datasets people already have on disk (numpy + cv2 + stdlib, no torch).

One module per layout, each registering its reader by name in
:data:`siamtrack.data.registry.READERS` (training and evaluation both look
readers up there; a new layout is a new module here). Every reader returns
:class:`~siamtrack.data.sequence.Sequence` objects (one per target *track*)
whose frames stay on disk; a row of NaN in ``boxes`` marks
a frame where the target is absent, unannotated or has a zero-size box.

Layouts:

* **GOT-10k** (:func:`load_got10k`): ``root/{train,val}/<seq>/00000001.jpg ...`` with
  ``groundtruth.txt`` (``x,y,w,h`` per line), ``absence.label`` (1 = absent) and
  ``cover.label`` (visible fraction 0-8); an optional ``list.txt`` orders the split.
* **OTB-style / generic** (:func:`load_otb`):
  ``root/<seq>/img/*.jpg`` or frames directly in ``root/<seq>/``, with
  ``groundtruth_rect.txt`` or ``groundtruth.txt``; comma, tab or space separated;
  an optional ``attributes.txt`` tags the sequence.
* **VOT-style** (:func:`load_vot`): ``root/<seq>/color/*.jpg`` or ``root/<seq>/*.jpg``
  with ``groundtruth.txt``; a line is a rectangle (4 numbers) or a polygon
  (6 or more, converted to its axis-aligned box).
* **ILSVRC VID** (:func:`load_vid`): ``Annotations/VID/<split>/**/<frame>.xml`` and
  ``Data/VID/<split>/**/<frame>.JPEG``; several tracks (``trackid``) per video.
* **LaSOT** (:func:`load_lasot`): ``root/<class>/<seq>/img/00000001.jpg ...`` with
  ``groundtruth.txt`` (``x,y,w,h`` per line), ``full_occlusion.txt`` and
  ``out_of_view.txt`` (one line of comma-separated 0/1 flags, one per frame):
  flagged frames are absent. ``root/training_set.txt`` / ``testing_set.txt``
  (one sequence name per line), when present, select ``split=train`` / ``test``.
* **COCO instances** (:func:`load_coco`): still images with object boxes, read
  from an ``instances_*.json`` with the stdlib ``json`` module into
  :class:`AnnotatedImages` (one row per box; crowd boxes left out).
* **Generated benchmarks** (:mod:`~siamtrack.data.readers.benchmarks`): ``synthetic``
  and ``photos`` clips, registered so ``siamtrack-eval benchmark=<name>`` finds them too.

Frames are listed by :func:`siamtrack.image_files.list_image_files` (one
suffix list, natural order) in every layout.

Coordinates are taken as written (0-based continuous for GOT-10k, VID and COCO;
OTB, VOT and LaSOT files are 1-based, a one-pixel offset that training ignores).

Errors: a malformed annotation (wrong number of fields, non-numeric values,
negative size, fewer or more boxes than frames, a flag other than 0/1) raises
:class:`AnnotationError` naming the file and the 1-based line (for COCO JSON:
the entry, e.g. ``annotations[12] (id 907)``); a missing frame file names its
path; a frame that does not decode, or a truncated JPEG, raises
:class:`~siamtrack.data.sequence.FrameReadError` naming it when it is read.
"""

from siamtrack.data.readers.coco import COCO_BOUNDS_TOLERANCE, AnnotatedImages, load_coco
from siamtrack.data.readers.common import (AnnotationError, LoadReport, parse_boxes, read_flag_file,
                                           read_label_file)
from siamtrack.data.readers.folders import apply_attributes, load_attributes, load_folders, load_otb, load_vot
from siamtrack.data.readers.got10k import load_got10k
from siamtrack.data.readers.lasot import LASOT_FLAG_FILES, LASOT_SPLIT_FILES, load_lasot
from siamtrack.data.readers.vid import load_vid
from siamtrack.data.sequence import FrameReadError, read_frame

__all__ = ["AnnotationError", "AnnotatedImages", "COCO_BOUNDS_TOLERANCE", "FrameReadError", "LASOT_FLAG_FILES",
           "LASOT_SPLIT_FILES", "LoadReport", "apply_attributes", "load_attributes", "load_coco", "load_folders",
           "load_got10k", "load_lasot", "load_otb", "load_vid", "load_vot", "parse_boxes", "read_flag_file",
           "read_frame", "read_label_file"]
