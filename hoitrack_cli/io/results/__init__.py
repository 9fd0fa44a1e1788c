"""The HDF5 schema of results and ground-truth files: names, writers, and readers.

The dataset names below are the contract that scripts and other tools rely on (DESIGN.md,
"Results file"); more datasets may be added beside them::

    /frames                 (F,)        frame indices into the capture
    /object/pose            (F, 6)      stick centre (mm) + rotation (rad); attrs: names
    /object/matrix          (F, 4, 4)   object-to-world transform (mm)
    /object/ess             (F,)        object filter's effective sample size        (results)
    /object/error           (F,)        mean over object views of 1 - IoU            (results)
    /human/pose             (F, D)      body parameters; attrs: names
    /human/joints           (F, J, 3)   world joint positions, mm; attrs: names
    /human/contact          (F, 2)      lambda, rho along the stick axis (mm), NaN = no contact;
                                        attrs: names = [left, right], units = mm
    /human/contact_prob     (F, 2)      left, right; attrs: names                   (results)
    /human/status           (F,)        int32; 0 = ok, else Status flags; attrs: flag_masks,
                                        flag_meanings (CF style)                     (results)
    /human/ess              (F,)        human filter's effective sample size         (results)
    /human/rejections       (F,)        int64; samples rejected by Eq. 5-6 / interpenetration
    /human/confidence       (F,)        the loss detector's confidence in [0, 1], 0 = judged lost
                                        (hoitrack_cli.tracking.confidence)            (results)
    /human/confidence_terms (F, 4)      its indicators: fit (mean 1 - IoU on the tracking views),
                                        view_spread, ess_fraction, joint_speed_mm_s; attrs: names
    /eval/error             (F,)        Eq. 7: mean 1 - IoU over the held-out views; attrs: views
    /eval/error_per_view    (F, V)      1 - IoU per view, all V views; attrs: views
    /baseline/human/..., /baseline/eval/...   the same, for the run without object context
    /subject/lengths        (J,)        the body's segment lengths the run tracked with, mm; the
    /subject/radii          (J, 2)      cone radii (NaN: not rendered); attrs of /subject:
                                        segment_names, source (capture.yaml or the init.shape
                                        fit), subject (YAML that rebuilds the model); body40 runs
    /checkpoint/slot0, slot1   the filters' particle sets after the last frames, for --resume
                               (attrs: frame); internal, not part of the results

A ground truth (``groundtruth.h5``) has ``/frames``, ``/human/pose``, ``/human/joints``,
``/human/contact`` and, with an object, ``/object/pose`` and ``/object/matrix``.

Root attributes of both: ``schema_version``, ``units`` (``"mm"``), ``conventions`` (the text of
:data:`CONVENTIONS`). A ground truth adds what its writer is given (scenario, seed, package
version, subject dimensions as YAML text, ...). A results file adds ``seed``, ``config`` (the
resolved run config, YAML text), ``version`` (the package's), ``views``, ``heldout_views``,
``param_names``, ``joint_names``, ``object_param_names`` (absent without object), ``runs``
(``[""]`` or ``["", "baseline"]``: the dataset paths), ``run_labels`` (parallel to ``runs``:
``object_context``, ``human`` for a run without an object, ``hand``, ``baseline``; a file
without it is read as ``["object_context", "baseline"]``), ``init_views`` (the views the first
pose was searched on by ``init.bootstrap``; empty when it was read), ``complete`` (false until
the run finishes) and ``frames_written`` (the rows a reader may trust).

Decisions
---------
- Files are **byte-for-byte reproducible**: the same inputs give identical bytes. No object
  stores a timestamp (``obj_track_times`` off for the file, every group and every dataset), the
  file format is pinned (:data:`LIBVER`: HDF5 1.10 objects, readable by HDF5 >= 1.10; results:
  :data:`RESULTS_LIBVER`), attributes are written in sorted key order, and chunk shapes are a
  function of the data's shape only. (The bytes may still differ between HDF5 / h5py versions.)
- Ground truths are written atomically: to a hidden temporary name beside the target, then
  renamed over it, so a reader never sees a half-written file and an existing file is replaced
  whole. Refusing to replace an existing file is the command line's decision (``--overwrite``).
- Results are written in place, frame by frame (:class:`ResultsWriter`): a run is long and
  what it has done is worth keeping after Ctrl-C or a crash, and worth continuing (``--resume``).
  Each row is flushed before ``frames_written`` counts it; readers read that many rows only.
  Refusing to replace an existing results file is the writer's own rule (``overwrite=True``).
- Frame-major datasets (every dataset with at least one dimension) are chunked along frames and
  resizable along them (``maxshape = (None, ...)``), so the tracker can append frame by frame.
  Float datasets fill with NaN: frames never written read as NaN.
- A ground-truth or results file may have no object (a scenario without the stick, a run with
  an empty ``views.object``): then there is no ``/object`` group and the readers return None for
  the object arrays.
- Reading errors name the file and the dataset or attribute at fault: a ground truth's are
  :class:`~hoitrack_cli.core.errors.CaptureError` (it is part of a capture), a results file's are
  :class:`ResultsFileError` (an :class:`~hoitrack_cli.core.errors.InputError`).
"""

from .groundtruth import (
    GroundTruth,
    read_groundtruth,
    write_groundtruth,
)
from .runs import (
    CONFIDENCE_TERM_NAMES,
    HUMAN_CONFIDENCE,
    HUMAN_CONFIDENCE_TERMS,
    HUMAN_ESS,
    HUMAN_REJECTIONS,
    OBJECT_ERROR,
    OBJECT_ESS,
    RESULTS_LIBVER,
    RUN_MAIN,
    FrameRecord,
    Results,
    ResultsFileError,
    ResultsWriter,
    RunRecord,
    RunResults,
    Status,
    read_results,
)
from .schema import (
    ATTR_NAMES,
    ATTR_UNITS,
    ATTR_VIEWS,
    BASELINE,
    CONTACT_NAMES,
    CONVENTIONS,
    EVAL_ERROR,
    EVAL_ERROR_PER_VIEW,
    FRAMES,
    HUMAN_CONTACT,
    HUMAN_CONTACT_PROB,
    HUMAN_JOINTS,
    HUMAN_POSE,
    HUMAN_STATUS,
    LIBVER,
    OBJECT_MATRIX,
    OBJECT_POSE,
    SCHEMA_VERSION,
    UNITS,
)

__all__ = [
    "SCHEMA_VERSION",
    "LIBVER",
    "UNITS",
    "CONVENTIONS",
    "FRAMES",
    "HUMAN_POSE",
    "HUMAN_JOINTS",
    "HUMAN_CONTACT",
    "HUMAN_CONTACT_PROB",
    "HUMAN_STATUS",
    "OBJECT_POSE",
    "OBJECT_MATRIX",
    "EVAL_ERROR",
    "EVAL_ERROR_PER_VIEW",
    "BASELINE",
    "ATTR_NAMES",
    "ATTR_UNITS",
    "ATTR_VIEWS",
    "CONTACT_NAMES",
    "GroundTruth",
    "write_groundtruth",
    "read_groundtruth",
    "RESULTS_LIBVER",
    "HUMAN_ESS",
    "HUMAN_CONFIDENCE",
    "HUMAN_CONFIDENCE_TERMS",
    "CONFIDENCE_TERM_NAMES",
    "HUMAN_REJECTIONS",
    "OBJECT_ESS",
    "OBJECT_ERROR",
    "RUN_MAIN",
    "ResultsFileError",
    "Status",
    "RunRecord",
    "FrameRecord",
    "ResultsWriter",
    "RunResults",
    "Results",
    "read_results",
]
