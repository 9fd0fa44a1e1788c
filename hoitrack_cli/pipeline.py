"""A tracking run over a capture folder: what ``hoitrack track config.yaml`` does.

Two steps, so that every problem with the input is found before the long work starts:

1. :func:`plan_run` checks the config against the capture (views by name, the calibration's
   plausibility for the views used (``checks.calibration``), frame range, object masks, every
   mask file's header and end, ground truth for ``init.pose: groundtruth``, the motion model,
   the output path) and resolves everything a run needs into a :class:`RunPlan`. Every
   failure here is an :class:`~hoitrack_cli.core.errors.InputError` (exit code 2). A mask
   damaged inside (not at its ends) passes; if it fails to decode while the run works, the
   run stops with :class:`~hoitrack_cli.core.errors.CaptureReadError` (exit code 1) naming
   the file and frame, the frames done kept for ``--resume``.
2. :func:`run_plan` tracks frame by frame: the object filter on the object views, then the
   human filter on the human view, with the stick as context (and, with ``compare: true``,
   the baseline filter without it); the Eq. 7 error of each run's estimate on every view;
   one row of the results file per frame (:class:`~hoitrack_cli.io.results.ResultsWriter`).

Reproducibility and resuming
----------------------------
Every frame draws its randomness from its own streams, ``default_rng([seed, frame, stream])``
(stream 0 the object, 1 the human, 2 the baseline; ``[seed, frame, 4, run stream]`` the
re-initialisation of a lost body, ``human.recovery``), and the filters' particle sets are saved
with each row (``/checkpoint``). A resumed run restores them and continues with the next
frame's streams, so it writes exactly the rows an uninterrupted run writes. The same config
and seed give bit-identical datasets.

Initialisation (``init:``)
--------------------------
- ``pose: groundtruth``: the capture's ``groundtruth.h5`` at the first frame: body pose,
  contact points and the stick pose (the paper initialises the true pose and contact state).
- ``pose: FILE`` or ``joints: FILE.csv``: the body from the file (fitted to the joints). The
  stick is placed from its masks (:mod:`hoitrack_cli.init.object`) and the contact
  state is Eq. 4's capture test on that first pose: a hand within T_E of the stick holds it.
- ``bootstrap``: no pose given: a search of the first frame from a standing pose at the
  silhouettes' visual-hull centre (:mod:`hoitrack_cli.init.bootstrap`) on
  ``init.bootstrap.views``: the human's tracking views by default, so that Eq. 7 on the
  held-out views is held out from frame 0 too (``all``: every view, as before issue 19); the
  views searched are the results' root attribute ``init_views``. The stick and the contact
  state as for a pose file.

The next frame's object filter, ahead (``run_plan(lookahead=True)``, the default)
-------------------------------------------------------------------------------------
The object filter of frame t+1 needs nothing of frame t's human filter (its particles, its own
random stream ``[seed, t+1, 0]``, its masks), so while the main thread runs frame t's human
filter, Eq. 7 and the results row, one worker thread reads frame t+1's masks and runs its object
filter, and with them the human views' chamfer maps when ``human.refine`` or the chamfer term
needs them (:class:`_FramesAhead`). The compiled kernels and the mask decoding release the GIL,
so on two free cores the two overlap. On a machine busy with other work they queue for the same
core instead, so :class:`_OverlapChooser` times frames with and without the worker (4 each)
every 40 frames and keeps the faster way. The rows are the same, bit for bit, either way
(tested): the worker only ever computes what the main thread would have computed next, and hands
over the object state of the frame the row belongs to. The worker runs only where it can pay and
is safe: more than one numba thread (``--threads 1`` means one core: no worker) and a thread-safe
numba threading layer (``omp`` or ``tbb``; ``workqueue`` aborts on concurrent parallel calls). An
error of frame t+1 (a mask that fails to decode) is raised when frame t+1 is reached, after frame
t's row is written, as without the worker; an interrupt stops the worker before the file closes.

Files are read and written through :mod:`hoitrack_cli.io.capture` and :mod:`hoitrack_cli.io.results`;
progress goes out through a callback (the CLI's tqdm bar).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import statistics
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numba
import numpy as np

from . import __version__
from .core.errors import CalibrationError, CaptureError, ConfigError, InputError
from .evaluation.evaluate import heldout_error, view_errors
from .init.object import refine_stick_pose, stick_pose_from_masks
from .init.poses import fit_pose_to_joints, read_joints_file, read_pose_file
from .io.capture import CALIBRATION_FILE, META_FILE, Capture, calibration_problems
from .io.config import ALL_VIEWS, RunConfig, config_to_yaml
from .io.motion_file import read_motion_model
from .io.output import output_problem
from .io.results import (
    RUN_MAIN,
    FrameRecord,
    ResultsFileError,
    ResultsWriter,
    RunRecord,
    Status,
    read_groundtruth,
    read_results,
)
from .io.results.runs import LABEL_HAND, LABEL_HUMAN, LABEL_OBJECT_CONTEXT, check_replaceable
from .models.body import body_model
from .models.kinematic import KinematicModel, forward_kinematics, joint_positions
from .models.stick import STICK_PARAM_NAMES, stick_model, stick_pose_to_matrix
from .render.pyramid import MaskPyramid, full_resolution
from .render.spans import ObservedMask
from .tracking.chamfer import ChamferView, chamfer_views
from .tracking.confidence import LossDetector, ratios_names
from .tracking.contact import hand_stick_distances
from .tracking.tracker import (
    HumanFilter,
    HumanFrame,
    HumanSettings,
    ObjectFilter,
    ObjectSettings,
    object_error_function,
)

log = logging.getLogger(__name__)

RUN_BASELINE = "baseline"
SUBJECT_FROM_CAPTURE = "capture.yaml"
STREAM_OBJECT, STREAM_HUMAN, STREAM_BASELINE, STREAM_INIT, STREAM_RECOVERY = 0, 1, 2, 3, 4
DEFAULT_FPS = 30.0


@dataclass(frozen=True)
class InitialState:
    """The first frame's state.

    Attributes
    ----------
    pose : ndarray of shape (D,) or None
        None = search the first frame (``init.bootstrap``).
    contact : ndarray of shape (2,) or None
        lambda, rho (NaN = no contact); None = decide by Eq. 4's capture test on the first pose.
    object_pose : ndarray of shape (6,) or None
        None = place the stick from its masks (or there is no object).
    source : str
        Where it came from, for the log and the summary.
    views : tuple of str
        The views whose silhouettes the first pose was searched on (``init.bootstrap``; the
        hand's ellipse fit); () when it was read, not searched.
    """

    pose: np.ndarray | None
    contact: np.ndarray | None
    object_pose: np.ndarray | None
    source: str
    views: tuple[str, ...] = ()


@dataclass(frozen=True)
class RunPlan:
    """Everything a run needs, resolved and checked (:func:`plan_run`).

    Attributes
    ----------
    config : RunConfig
    capture : Capture
    output : Path
    frames : tuple of int
        Capture frame indices to track, in order.
    views : tuple of str
        Every view of the capture (the columns of ``/eval/error_per_view``).
    object_views : tuple of str
        () = no object.
    human_views : tuple of str
        ``views.human: all`` resolved to every view of the capture.
    heldout_views : tuple of str
        () with ``views.heldout: none``: then :attr:`eq7_views` are the tracking views.
    model : KinematicModel
        The tracker's body (the capture's subject dimensions).
    stick_length, stick_radius : float or None
        mm; None without an object.
    motion_std : ndarray of shape (D,)
        Eq. 2's std per frame at the capture's frame rate.
    fps : float
    runs : tuple of str
        ``("",)`` or ``("", "baseline")``.
    init : InitialState
    shape_views : tuple of str
        ``init.shape.views`` resolved; () without ``init.shape`` (the model is then the capture's
        subject throughout).
    """

    config: RunConfig
    capture: Capture
    output: Path
    frames: tuple[int, ...]
    views: tuple[str, ...]
    object_views: tuple[str, ...]
    human_views: tuple[str, ...]
    heldout_views: tuple[str, ...]
    model: KinematicModel
    stick_length: float | None
    stick_radius: float | None
    motion_std: np.ndarray
    fps: float
    runs: tuple[str, ...]
    init: InitialState
    shape_views: tuple[str, ...] = ()

    @property
    def has_object(self) -> bool:
        return bool(self.object_views)

    @property
    def object_context(self) -> bool:
        return self.has_object and self.config.human.object_context

    @property
    def run_labels(self) -> tuple[str, ...]:
        """What each of :attr:`runs` is, for the results' ``run_labels`` and the summary:
        the main run ``object_context`` only when it tracks with the stick as context, else
        ``human`` (``hand`` for ``model: hand``); then ``baseline``."""
        main = LABEL_HAND if self.config.model == "hand" else LABEL_OBJECT_CONTEXT if self.object_context else LABEL_HUMAN
        return tuple(main if run == RUN_MAIN else run for run in self.runs)

    @property
    def eq7_heldout(self) -> bool:
        """False with ``views.heldout: none``: Eq. 7 is then not held out (the tracking views)."""
        return self.config.views.heldout != "none"

    @property
    def eq7_views(self) -> tuple[str, ...]:
        """The views ``/eval/error`` averages: the held-out views, or with ``heldout: none``
        the tracking views (reported as "not held out")."""
        return self.heldout_views if self.eq7_heldout else self.human_views


def default_motion_model_path() -> Path:
    """The learned motion model shipped with the package (a copy of ``configs/motion_body40.yaml``)."""
    return Path(str(resources.files("hoitrack_cli") / "data" / "motion_body40.yaml"))


# --------------------------------------------------------------------------------------------
# Planning: every check before any work


def plan_run(config: RunConfig, output: Path | None = None) -> RunPlan:
    """Check a run config against its capture and resolve what the run needs.

    Parameters
    ----------
    config : RunConfig
    output : Path, optional
        Overrides ``config.output``; with neither, ``runs/<capture name>.h5`` in the current
        directory.

    Raises
    ------
    InputError
        (ConfigError, CaptureError, ...) naming the key, file, view or frame at fault.
    """
    if config.masks is not None:
        _make_missing_masks(config)
    capture = Capture.open(config.capture)
    if config.model == "hand":
        return _plan_hand(config, capture, output)
    views = capture.views
    human_views, heldout = _human_and_heldout_views(config, capture)
    object_views = _known_views(views if config.views.object is None else config.views.object, views,
                                "views.object", capture)
    _check_calibration(config, capture, object_views + human_views + heldout)
    missing = [v for v in object_views if v not in capture.object_files]
    if missing:
        raise CaptureError(f"{capture.root}: no object masks (<view>/object/) for the object view(s) "
                           f"{', '.join(missing)}; give views.object: [] to track the human alone")
    frames = _frame_range(config, capture)
    if object_views:
        spec = capture.meta.object
        if spec is None:
            raise CaptureError(f"{capture.root / 'capture.yaml'}: no 'object' (length_mm, radius_mm) for the stick; "
                               "describe it there or give views.object: []")
        stick_length, stick_radius = spec.length_mm, spec.radius_mm
    else:
        stick_length = stick_radius = None
    if config.compare and not object_views:
        raise ConfigError("compare: true needs an object to compare against (views.object is empty)")
    fps = capture.meta.fps
    if fps is None:
        log.warning("%s: no fps in capture.yaml; taking %g", capture.root, DEFAULT_FPS)
        fps = DEFAULT_FPS
    model = body_model(capture.meta.subject)
    motion_path = config.human.motion_model or default_motion_model_path()
    motion = read_motion_model(motion_path)
    if tuple(motion.names) != tuple(model.param_names):
        raise ConfigError(f"{motion_path}: the motion model's parameters are not the body model's")
    init = _initial_state(config, capture, model, frames[0], bool(object_views), human_views)
    shape = config.init.shape
    shape_views = () if shape is None else _init_views(shape.views, capture, human_views, "init.shape.views")
    return RunPlan(
        config=config, capture=capture, output=_output_path(config, capture, output),
        frames=frames, views=views, object_views=object_views, human_views=human_views, heldout_views=heldout,
        model=model, stick_length=stick_length, stick_radius=stick_radius, motion_std=motion.std_at(fps), fps=fps,
        runs=(RUN_MAIN, RUN_BASELINE) if config.compare else (RUN_MAIN,), init=init, shape_views=shape_views,
    )


def _check_calibration(config: RunConfig, capture: Capture, views: tuple[str, ...], *,
                       volume_warnings: bool = True) -> None:
    """The calibration's plausibility (``hoitrack calib check``) for the run's views.

    Findings about the rig as a whole (the units) and about ``views`` refuse the run unless
    ``checks.calibration: warn``, which logs them instead; a camera the run does not use is not
    held against it. Findings that need not be wrong (the default volume out of view) are
    logged when ``volume_warnings``.

    Raises
    ------
    CalibrationError
        Naming each camera and the reason, and the override.
    """
    errors, warnings = calibration_problems(capture.rig, capture.root / CALIBRATION_FILE)
    errors = [p for p in errors if p.view is None or p.view in views]
    if errors and config.checks.calibration == "error":
        override = ("if the rig is meant to be so, give checks: {calibration: warn} in the run config "
                    "(or --set checks.calibration=warn)")
        if len(errors) == 1:
            raise CalibrationError(f"{errors[0]}; {override}")
        lines = "\n".join(f"  {p.message}" for p in errors)
        raise CalibrationError(f"{errors[0].path}: {len(errors)} implausible findings for the views of this run:\n"
                               f"{lines}\n{override}")
    for problem in errors:
        log.warning("%s (run anyway: checks.calibration is warn)", problem)
    for problem in warnings if volume_warnings else ():
        if problem.view in views:
            log.warning("%s", problem)


def _make_missing_masks(config: RunConfig) -> None:
    """``masks:`` given: make the masks from the capture's frames or videos if any view lacks them."""
    from .io.calib.native import read_calibration
    from .io.masks import extract_masks, settings_from_dict

    settings = settings_from_dict(config.masks, source="masks")
    root = Path(config.capture)
    calibration = root / "calibration.yaml"
    if not calibration.is_file():
        return  # Capture.open reports it, with everything else
    missing = [name for name in read_calibration(calibration).names if not (root / name / "silhouette").is_dir()]
    if missing:
        log.info("%s: making masks for %s (masks: in the config)", root, ", ".join(missing))
        extract_masks(root, settings, views=missing)


def _plan_hand(config: RunConfig, capture: Capture, output: Path | None) -> RunPlan:
    """The plan of a hand run (``model: hand``): one view, no object, no contact."""
    from .models.hand import hand_model

    views = capture.views
    # one-view hand captures have nothing to hold out: auto stays an empty, NaN Eq. 7 there
    human_views, heldout = _human_and_heldout_views(config, capture, empty_auto=True)
    if len(human_views) != 1:
        raise ConfigError(f"views.human: model: hand tracks on one view, got {', '.join(human_views)}")
    if config.views.object:
        raise ConfigError("views.object: model: hand tracks no object; give views.object: []")
    # the default capture volume is a body's (a metre around the origin), not a hand's: no warnings
    _check_calibration(config, capture, human_views + heldout, volume_warnings=False)
    frames = _frame_range(config, capture)
    scale = capture.meta.subject.get("scale", 1.0)
    model = hand_model(float(scale))
    init = config.init
    if init.shape is not None:
        raise ConfigError("init.shape: the subject's shape is estimated for the body model, not model: hand")
    if init.joints is not None:
        raise ConfigError("init.joints: fitting 3D joints is for the body model; for model: hand give init.pose "
                          "(groundtruth or a pose file) or init.bootstrap (the ellipse initialisation)")
    if init.bootstrap is not None:
        state = InitialState(None, None, None, f"ellipse fit of the first silhouette on {human_views[0]} "
                             "(ICPR 2004, Section 3.1)", human_views)
    elif init.pose == "groundtruth":
        from .synth.hand import read_hand_groundtruth

        if capture.groundtruth is None:
            raise CaptureError(f"{capture.root}: init.pose: groundtruth, but the capture has no groundtruth.h5; "
                               "give init.bootstrap: {} to start from the first silhouette")
        truth = read_hand_groundtruth(capture.groundtruth)
        rows = np.flatnonzero(truth.frames == frames[0])
        if rows.size == 0 or tuple(truth.param_names) != tuple(model.param_names):
            raise CaptureError(f"{capture.groundtruth}: no hand pose for frame {frames[0]}")
        state = InitialState(truth.pose[int(rows[0])], None, None, f"groundtruth frame {frames[0]}")
    else:
        state = InitialState(read_pose_file(init.pose, model), None, None, f"pose file {init.pose}")
    return RunPlan(
        config=config, capture=capture, output=_output_path(config, capture, output),
        frames=frames, views=views, object_views=(), human_views=human_views, heldout_views=heldout, model=model,
        stick_length=None, stick_radius=None, motion_std=np.zeros(model.n_params), fps=capture.meta.fps or DEFAULT_FPS,
        runs=(RUN_MAIN,), init=state,
    )


def _human_and_heldout_views(config: RunConfig, capture: Capture, *,
                             empty_auto: bool = False) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``views.human`` and ``views.heldout`` checked against the capture.

    ``human: all`` is every view of the capture; ``heldout: auto`` every view not tracked,
    ``none`` no view (Eq. 7 then averages the tracking views, :attr:`RunPlan.eq7_views`).

    Raises
    ------
    CaptureError
        A view the capture does not have.
    ConfigError
        ``heldout: auto`` leaves no view (unless ``empty_auto``): an Eq. 7 over no view would
        be NaN, and one over the tracking views must be asked for (``heldout: none``).
    """
    views = capture.views
    names = views if config.views.human == ALL_VIEWS else config.views.human_views
    human = _known_views(names, views, "views.human", capture)
    if config.views.heldout == "none":
        return human, ()
    if config.views.heldout != "auto":
        return human, _known_views(config.views.heldout, views, "views.heldout", capture)
    heldout = tuple(v for v in views if v not in human)
    if not heldout and not empty_auto:
        raise ConfigError(f"{capture.root}: views.heldout: auto leaves no view to hold out (views.human tracks all "
                          f"{len(views)} of the capture's views); write views.heldout: none to report Eq. 7 on the "
                          "tracking views (labelled not held out), or leave views out of views.human")
    return human, heldout


def _output_path(config: RunConfig, capture: Capture, output: Path | None) -> Path:
    """``output`` (the command line's), else the config's, else ``runs/<capture name>.h5``."""
    return Path(output or config.output or Path("runs") / f"{capture.root.name}.h5")


def _known_views(names, views: tuple[str, ...], key: str, capture: Capture) -> tuple[str, ...]:
    unknown = [v for v in names if v not in views]
    if unknown:
        raise CaptureError(f"{capture.root}: {key}: no view named {', '.join(map(repr, unknown))} "
                           f"(the capture's views: {', '.join(views)})")
    return tuple(names)


def _frame_range(config: RunConfig, capture: Capture) -> tuple[int, ...]:
    count = capture.frame_count
    start, stop = config.frames.start, config.frames.stop
    stop = count if stop is None else stop
    if start >= count or stop > count:
        raise CaptureError(f"{capture.root}: frames [{start}, {stop}) out of range: the capture has frames 0 to "
                           f"{count - 1} (frames.start / frames.stop)")
    return tuple(range(start, stop))


def _initial_state(config: RunConfig, capture: Capture, model: KinematicModel, first: int,
                   has_object: bool, human_views: tuple[str, ...]) -> InitialState:
    init = config.init
    if init.bootstrap is not None:
        views = _init_views(init.bootstrap.views, capture, human_views)
        which = {human_views: "the tracking view" + "s" * (len(views) > 1), capture.views: "all views"}.get(views)
        return InitialState(None, None, None, f"bootstrap search of frame {first} on "
                            f"{which or 'views'} {', '.join(views)}", views)
    if init.pose == "groundtruth":
        if capture.groundtruth is None:
            raise CaptureError(f"{capture.root}: init.pose: groundtruth, but the capture has no groundtruth.h5; "
                               "give init.pose: FILE or init.joints: FILE.csv")
        truth = read_groundtruth(capture.groundtruth)
        if tuple(truth.param_names) != tuple(model.param_names):
            raise CaptureError(f"{capture.groundtruth}: /human/pose is not a {model.name} pose")
        rows = np.flatnonzero(truth.frames == first)
        if rows.size == 0:
            raise CaptureError(f"{capture.groundtruth}: no ground truth for frame {first} (frames.start)")
        i = int(rows[0])
        object_pose = None
        if has_object:
            if truth.object_pose is None:
                raise CaptureError(f"{capture.groundtruth}: no /object/pose to initialise the stick from")
            object_pose = truth.object_pose[i]
        return InitialState(truth.human_pose[i], truth.contact[i], object_pose, f"groundtruth frame {first}")
    if init.joints is not None:
        frame = first if init.joints_frame is None else init.joints_frame
        pose, report = fit_pose_to_joints(model, read_joints_file(
            init.joints, model, frame=frame, up=init.joints_up, units=init.joints_units, person=init.joints_person))
        log.info("init.joints %s: fitted with %s", init.joints, report)
        return InitialState(pose, None, None, f"joints {init.joints}")
    return InitialState(read_pose_file(init.pose, model), None, None, f"pose file {init.pose}")


def _init_views(choice, capture: Capture, human_views: tuple[str, ...],
                key: str = "init.bootstrap.views") -> tuple[str, ...]:
    """``init.bootstrap.views`` or ``init.shape.views`` (``key``) resolved: ``tracking`` the human
    views, ``all`` every view, or names."""
    if choice == "tracking":
        return human_views
    if choice == "all":
        return capture.views
    return _known_views(choice, capture.views, key, capture)


# --------------------------------------------------------------------------------------------
# Running


@dataclass(frozen=True)
class FrameProgress:
    """What a run reports after each frame (the CLI's progress bar shows it)."""

    done: int
    total: int
    frame: int
    error: float
    baseline_error: float | None
    contact_prob: np.ndarray
    status: int


def run_plan(plan: RunPlan, *, overwrite: bool = False, resume: bool = False,
             progress: Callable[[FrameProgress], None] | None = None, lookahead: bool = True) -> dict[str, Any]:
    """Track every frame of the plan and write the results file; returns the run's summary.

    Parameters
    ----------
    plan : RunPlan
    overwrite : bool
        Replace an existing results file.
    resume : bool
        Continue the incomplete run in the results file (a missing file starts a new run; a
        complete one is left alone and summarised).
    progress : callable, optional
        ``progress(FrameProgress)`` after each frame.
    lookahead : bool
        Run the next frame's object filter on a worker thread while this frame's human filter
        runs, where that can pay (the module notes); False: one thread, frame after frame. The
        results are the same either way.

    Returns
    -------
    dict
        JSON-ready: output, capture, frames, runs with their mean Eq. 7 errors, flagged frames,
        timing (see :func:`summarise`).

    Raises
    ------
    InputError
        The results file is in the way (exists without ``overwrite``/``resume``, or cannot be
        resumed: another config, version, or no checkpoint).
    KeyboardInterrupt
        Passed on after the frames done are safely written (``complete`` stays false).
    """
    config_yaml = config_to_yaml(plan.config)
    started = time.perf_counter()
    if resume and plan.output.exists():
        existing = read_results(plan.output, allow_incomplete=True)
        if existing.complete:
            log.info("%s: already complete; nothing to resume", plan.output)
            return summarise(plan, resumed_from=existing.n_frames, seconds=0.0, tracked=0)
        writer = ResultsWriter.resume(plan.output, config_yaml=config_yaml, version=__version__)
    else:
        writer = ResultsWriter.create(
            plan.output, param_names=plan.model.param_names, joint_names=plan.model.point_names,
            object_param_names=STICK_PARAM_NAMES if plan.has_object else None, views=plan.views,
            heldout_views=plan.heldout_views, seed=plan.config.seed, config_yaml=config_yaml, runs=plan.runs,
            run_labels=plan.run_labels, init_views=plan.init.views, overwrite=overwrite,
        )
    with writer:
        done_before = writer.frames_written
        session = _HandSession(plan) if plan.config.model == "hand" else _Session(plan, lookahead=lookahead)
        remaining = plan.frames
        if done_before:
            state = writer.checkpoint
            if state is None:
                raise ResultsFileError(f"{plan.output}: no saved filter state for frame {writer.last_frame}; "
                                       "cannot resume exactly (use --overwrite to start again)")
            session.restore(state, subject=writer.subject[0])
            remaining = tuple(f for f in plan.frames if f > writer.last_frame)
        else:
            session.start()
            if plan.config.model != "hand":
                session.write_subject(writer)
        try:
            for frame, following in zip(remaining, (*remaining[1:], None)):
                record, state, report = session.track(frame, following)
                writer.append(record, checkpoint=state)
                if progress is not None:
                    progress(FrameProgress(writer.frames_written, len(plan.frames), frame, **report))
        finally:
            session.close()  # before the file closes: no worker still reading the capture
        writer.close(complete=True)
    return summarise(plan, resumed_from=done_before, seconds=time.perf_counter() - started,
                     tracked=len(remaining))


@dataclass(frozen=True)
class _FrameInputs:
    """What a frame's human stage takes from before it (:meth:`_Session.prepare`).

    Attributes
    ----------
    object_fields : dict
        The object filter's estimate, as :class:`FrameRecord` fields (empty without an object).
    stick : ndarray of shape (4, 4), or None
        Its object-to-world matrix: the human filter's context.
    object_state : dict of str to ndarray
        The object filter's particle set after this frame (the checkpoint's ``object.*``).
    silhouettes : dict of str to ObservedMask or MaskPyramid
        Every view's observed silhouette, by view name (pyramids on the human views when
        ``human.pyramid_level`` asks for them).
    chamfer : list of ChamferView, or None
        The human views' chamfer maps when a human filter uses them (the chamfer term or
        ``human.refine``), else None.
    """

    object_fields: dict[str, Any]
    stick: np.ndarray | None
    object_state: dict[str, np.ndarray]
    silhouettes: dict[str, ObservedMask | MaskPyramid]
    chamfer: list[ChamferView] | None


class _OverlapChooser:
    """Whether the next frame is prepared ahead, from what frames cost each way on this machine now.

    On an idle machine the worker pays (walk_stick: x1.1-1.2); with the cores busy with other
    work it can cost up to 25 % (two threads of ours then queue for one core). A frame's cost is the
    time from the end of one :meth:`_FramesAhead.inputs` call to the end of the next: the caller's
    work on frame t, then frame t+1's inputs, taken from the worker or prepared on the spot. In
    cycles of ``trial`` frames ahead, ``trial`` frames not, then ``hold`` frames the way whose
    median cost was lower (a tie: ahead). The results do not depend on the choice.
    """

    def __init__(self, trial: int = 4, hold: int = 32, clock: Callable[[], float] = time.perf_counter) -> None:
        self.trial, self.hold, self.clock = trial, hold, clock
        self._calls = 0
        self._last: float | None = None
        self._recorded: bool | None = None  # the mode of the frame now being timed, if a trial one
        self._costs: dict[bool, list[float]] = {True: [], False: []}
        self._choice = True

    def ahead(self) -> bool:
        """The mode for the frame after the one whose inputs were just handed over; call once a frame."""
        now = self.clock()
        if self._recorded is not None and self._last is not None:
            self._costs[self._recorded].append(now - self._last)
        self._last = now
        phase = self._calls % (2 * self.trial + self.hold)
        self._calls += 1
        if phase < 2 * self.trial:
            self._recorded = phase < self.trial
            return self._recorded
        if phase == 2 * self.trial:
            ahead, behind = (statistics.median(self._costs[m]) for m in (True, False))
            self._choice = ahead <= behind
            self._costs = {True: [], False: []}
        self._recorded = None
        return self._choice


class _FramesAhead:
    """``prepare(frame)`` of the next frame on one worker thread while the caller works on this
    one (the module notes, "The next frame's object filter, ahead").

    :meth:`inputs` returns frame t's inputs (from the worker when they were asked for ahead,
    else computed here) and hands frame t+1 to the worker when ``chooser`` says it pays.
    ``prepare`` must be a pure function of the frames prepared before, in order (the object
    filter steps once per frame): the worker prepares at most one frame, always the one after the
    last handed over.
    """

    def __init__(self, prepare: Callable[[int], _FrameInputs], enabled: bool,
                 chooser: _OverlapChooser | None = None) -> None:
        self._prepare = prepare
        self._enabled = enabled
        self._chooser = _OverlapChooser() if chooser is None else chooser
        self._executor: ThreadPoolExecutor | None = None
        self._pending: tuple[int, Future] | None = None

    def inputs(self, frame: int, following: int | None) -> _FrameInputs:
        if self._pending is not None and self._pending[0] == frame:
            inputs = self._pending[1].result()  # its error, if any, is frame t's: raised here, in order
        else:
            self.close()
            inputs = self._prepare(frame)
        self._pending = None
        # numba names its layer only after its first parallel call (a run without an object makes
        # none before its first human step): until then, this frame goes without the worker.
        safe = _overlap_is_safe() if self._enabled else False
        self._enabled = safe is not False
        if safe and following is not None and self._chooser.ahead():
            if self._executor is None:
                threads = numba.get_num_threads()  # thread-local in numba: the worker takes the caller's
                self._executor = ThreadPoolExecutor(1, thread_name_prefix="hoitrack-ahead",
                                                    initializer=numba.set_num_threads, initargs=(threads,))
            self._pending = (following, self._executor.submit(self._prepare, following))
        return inputs

    def close(self) -> None:
        """Stop the worker: a frame asked for ahead is dropped (its work, not its data: nothing of
        it was written)."""
        self._pending = None
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None


def _overlap_is_safe() -> bool | None:
    """Whether a worker thread may call the compiled kernels while the main thread does: more than
    one numba thread (one means one core), and a thread-safe threading layer; None while the
    layer is not known yet (no parallel call made)."""
    if numba.get_num_threads() < 2:
        return False
    try:
        return numba.threading_layer() in ("omp", "tbb")
    except ValueError:  # no parallel call made yet: the layer is unknown
        return None


class _Session:
    """The filters of one run, stepped frame by frame."""

    def __init__(self, plan: RunPlan, *, lookahead: bool = True) -> None:
        self.plan = plan
        self.ahead = _FramesAhead(self.prepare, lookahead)
        capture = plan.capture
        self.cameras = [capture.camera(v) for v in plan.views]
        self.object_cameras = [capture.camera(v) for v in plan.object_views]
        self.human_cameras = [capture.camera(v) for v in plan.human_views]
        self.stick_cones = stick_model(plan.stick_length, plan.stick_radius).cones if plan.has_object else None
        self.object: ObjectFilter | None = None
        self.humans: dict[str, HumanFilter] = {}
        self.detectors: dict[str, LossDetector] = {}
        self.human_view_index = [plan.views.index(v) for v in plan.human_views]
        self.subject, self.subject_source = dict(plan.capture.meta.subject), SUBJECT_FROM_CAPTURE

    def start(self) -> None:
        """Build the filters from the plan's initial state (a new run)."""
        plan = self.plan
        pose = plan.init.pose if plan.init.pose is not None else self._bootstrap(plan.frames[0])
        object_pose = plan.init.object_pose
        if plan.has_object and object_pose is None:
            object_pose = self._place_stick(plan.frames[0])
        if plan.shape_views:
            pose = self._fit_shape(pose, object_pose)
        contact = plan.init.contact
        if contact is None:
            contact = self._initial_contact(pose, object_pose)
        self._build(object_pose, pose, contact)

    def _fit_shape(self, pose: np.ndarray, object_pose: np.ndarray | None) -> np.ndarray:
        """``init.shape``: fit the subject's dimensions and the first frames' poses to the
        silhouettes of ``plan.shape_views`` (:func:`hoitrack_cli.init.shape.estimate_shape`); the
        run tracks with that body from here on. Returns the first frame's refitted pose.

        With an object, the first frame only, with the stick rendered at its first pose (as the
        tracker renders it) and that frame's pose kept (:mod:`hoitrack_cli.init.shape`'s notes)."""
        from .init.shape import estimate_shape

        plan, capture = self.plan, self.plan.capture
        settings = plan.config.init.shape
        frames = plan.frames[:1] if plan.has_object else plan.frames[: settings.frames]
        cameras = [capture.camera(v) for v in plan.shape_views]
        observed = [[ObservedMask.from_mask(capture.silhouette(v, f)) for v in plan.shape_views] for f in frames]
        stick = (stick_pose_to_matrix(object_pose), self.stick_cones) if plan.has_object else None
        rng = np.random.default_rng([plan.config.seed, frames[0], STREAM_INIT, 2])
        subject, poses, report = estimate_shape(capture.meta.subject, cameras, observed, pose, rng, settings.rounds,
                                                frames=frames, floor=settings.floor, lengths=settings.lengths,
                                                stick=stick, refit_pose=not plan.has_object)
        log.info("init.shape: %s", report)
        self.plan = dataclasses.replace(plan, model=body_model(subject))
        self.subject = subject
        self.subject_source = (f"init.shape: fitted on frames {frames[0]}-{frames[-1]} of views "
                               f"{', '.join(plan.shape_views)} from capture.yaml's subject")
        return poses[0]

    def write_subject(self, writer: ResultsWriter) -> None:
        """``/subject``: the dimensions the run tracks with, and where they came from."""
        model = self.plan.model
        writer.write_subject(self.subject, model.segment_names, model.lengths, model.cones[:, 2:4],
                             self.subject_source)

    def restore(self, state: dict[str, np.ndarray], subject: dict | None = None) -> None:
        """Build the filters and load the particle sets saved with the last row (a resumed run);
        ``subject`` is the file's ``/subject`` (None in a file from before it: the capture's)."""
        if subject is not None:
            self.plan = dataclasses.replace(self.plan, model=body_model(subject))
            self.subject = subject
        plan = self.plan
        self._build(np.zeros(6) if plan.has_object else None, np.zeros(plan.model.n_params), np.full(2, np.nan))
        try:
            if self.object is not None:
                self.object.restore({k: state[f"object.{k}"] for k in ("particles", "weights")})
            for run, human in self.humans.items():
                human.restore({k: state[f"{run or 'human'}.{k}"] for k in human.state_keys})
                prefix = f"{run or 'human'}.confidence."
                saved = {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}
                if saved:  # a checkpoint from before the loss detector starts it afresh
                    self.detectors[run].restore(saved)
        except (KeyError, ValueError) as exc:
            raise ResultsFileError(f"{plan.output}: the saved filter state does not fit this run ({exc}); "
                                   "use --overwrite to start again") from None

    def _build(self, object_pose, pose, contact) -> None:
        plan, cfg = self.plan, self.plan.config
        if plan.has_object:
            self.object = ObjectFilter(self.object_cameras, object_pose, plan.stick_length, plan.stick_radius,
                                       ObjectSettings(particles=cfg.object.particles, layers=cfg.object.layers,
                                                      pyramid_level=cfg.object.pyramid_level,
                                                      pyramid_fine_layers=cfg.object.pyramid_fine_layers))
        # Depth flips mirror an arm along one view's rays: the ambiguity of a single view. Every
        # further view sees the mirror image as wrong, so with several the flips only waste draws.
        flips = cfg.contact.flip_probability if len(plan.human_views) == 1 else 0.0
        if flips != cfg.contact.flip_probability:
            log.info("contact.flip_probability %g ignored: depth flips are for one human view, this run tracks %d",
                     cfg.contact.flip_probability, len(plan.human_views))
        for run in plan.runs:
            context = plan.object_context and run == RUN_MAIN
            settings = HumanSettings(
                particles=cfg.human.particles, layers=cfg.human.layers, object_context=context,
                p_letgo=cfg.contact.p_letgo, threshold_mm=cfg.contact.threshold_mm,
                slide_sigma_mm=cfg.contact.slide_sigma_mm, tolerance_mm=cfg.contact.penetration_tolerance_mm,
                max_tries=cfg.contact.max_tries, render_object=cfg.human.render_object,
                move_with_object=cfg.contact.move_with_object, flip_probability=flips,
                flip_within_mm=cfg.contact.flip_within_mm, search=cfg.human.search,
                partitions=cfg.human.partitions.budgets(),
                chamfer_weight=cfg.human.chamfer_weight, refine_steps=cfg.human.refine.steps,
                pyramid_level=cfg.human.pyramid_level, pyramid_fine_layers=cfg.human.pyramid_fine_layers,
                predict=cfg.human.predict, predict_damping=cfg.human.predict_damping,
                predict_widen=cfg.human.predict_widen, floor_weight=cfg.human.floor_weight,
            )
            self.humans[run] = HumanFilter(plan.model, self.human_cameras, pose, contact, plan.motion_std,
                                           plan.stick_length, plan.stick_radius, settings)
            self.detectors[run] = LossDetector(cfg.human.recovery.thresholds(), plan.fps)

    def _bootstrap(self, frame: int) -> np.ndarray:
        """``init.bootstrap``: search the first frame on ``plan.init.views`` from a standing pose
        at the visual hull's centre (:func:`hoitrack_cli.init.bootstrap.bootstrap_pose`).

        The hull is carved in the box of the whole rig (calibration only, no masks of the other
        views): the box of one camera's centre would be a line."""
        from .init.bootstrap import bootstrap_pose
        from .render.hull import default_hull_bounds

        plan, capture = self.plan, self.plan.capture
        settings = plan.config.init.bootstrap
        views = plan.init.views
        cameras = [capture.camera(v) for v in views]
        silhouettes = [capture.silhouette(v, frame) for v in views]
        objects = [capture.object_mask(v, frame) for v in views] if capture.has_object_masks else None
        rng = np.random.default_rng([plan.config.seed, frame, STREAM_INIT, 1])
        try:
            pose, report = bootstrap_pose(plan.model, cameras, silhouettes, rng, settings.particles,
                                          settings.layers, object_masks=objects,
                                          bounds=default_hull_bounds(self.cameras), restarts=settings.restarts)
        except ValueError as exc:
            raise CaptureError(f"{capture.root}: frame {frame}: bootstrap: {exc}") from None
        log.info("bootstrap of frame %d: %s", frame, report)
        return pose

    def _place_stick(self, frame: int) -> np.ndarray:
        plan = self.plan
        masks = [plan.capture.object_mask(v, frame) for v in plan.object_views]
        try:
            pose = stick_pose_from_masks(self.object_cameras, masks)
        except ValueError as exc:
            raise CaptureError(f"{plan.capture.root}: frame {frame}: {exc}") from None
        observed = [ObservedMask.from_mask(m) for m in masks]
        error_fn = object_error_function(self.object_cameras, observed, plan.stick_length, plan.stick_radius)
        rng = np.random.default_rng([plan.config.seed, frame, STREAM_INIT])
        refined = refine_stick_pose(pose, error_fn, rng)  # its own search size, not the tracking filter's
        log.info("stick placed from its masks at frame %d: 1 - IoU %.3f", frame, error_fn(refined[None])[0])
        return refined

    def _initial_contact(self, pose: np.ndarray, object_pose: np.ndarray | None) -> np.ndarray:
        """Eq. 4's capture test on the first pose: a hand within T_E of the stick holds it."""
        if object_pose is None:
            return np.full(2, np.nan)
        plan = self.plan
        transforms = forward_kinematics(plan.model, np.asarray(pose)[None])
        distance, coordinate = hand_stick_distances(plan.model, transforms, stick_pose_to_matrix(object_pose),
                                                    plan.stick_length, plan.stick_radius)
        return np.where(distance[0] < plan.config.contact.threshold_mm, coordinate[0], np.nan)

    def prepare(self, frame: int) -> _FrameInputs:
        """The frame's object filter step and every view's silhouette: all of a frame that does
        not depend on the human filters (so :class:`_FramesAhead` may run it a frame early)."""
        plan, capture = self.plan, self.plan.capture
        stick, object_fields, object_state = None, {}, {}
        if self.object is not None:
            level = plan.config.object.pyramid_level
            observed = [observed_mask(capture.object_mask(v, frame), level) for v in plan.object_views]
            result = self.object.step(observed, np.random.default_rng([plan.config.seed, frame, STREAM_OBJECT]))
            stick = result.matrix
            object_fields = {"object_pose": result.pose, "object_matrix": result.matrix,
                             "object_ess": result.ess, "object_error": result.error}
            object_state = {f"object.{k}": np.array(v) for k, v in self.object.state().items()}
        level = plan.config.human.pyramid_level
        silhouettes = {v: observed_mask(capture.silhouette(v, frame), level if v in plan.human_views else 0)
                       for v in plan.views}
        chamfer = None
        if any(human.uses_chamfer for human in self.humans.values()):  # one set serves every run
            chamfer = chamfer_views([full_resolution(silhouettes[v]) for v in plan.human_views])
        return _FrameInputs(object_fields, stick, object_state, silhouettes, chamfer)

    def close(self) -> None:
        """Stop the lookahead's worker (the run is over or interrupted)."""
        self.ahead.close()

    def track(self, frame: int, following: int | None = None
              ) -> tuple[FrameRecord, dict[str, np.ndarray], dict[str, Any]]:
        """One frame of every filter: the results row, the state to save, the progress report.

        ``following``: the frame tracked next, if any, whose object filter may start now."""
        plan, seed = self.plan, self.plan.config.seed
        inputs = self.ahead.inputs(frame, following)
        stick, silhouettes = inputs.stick, inputs.silhouettes
        state: dict[str, np.ndarray] = dict(inputs.object_state)
        human_observed = [silhouettes[v] for v in plan.human_views]
        all_observed = [full_resolution(m) for m in silhouettes.values()]
        records = {}
        for run, human in self.humans.items():
            stream = STREAM_HUMAN if run == RUN_MAIN else STREAM_BASELINE
            estimate = human.step(human_observed, stick, np.random.default_rng([seed, frame, stream]), inputs.chamfer)
            records[run] = self._checked(run, frame, estimate, self._run_record(estimate, stick, all_observed),
                                         stick, human_observed, all_observed)
            state.update({f"{run or 'human'}.{k}": v for k, v in human.state().items()})
            state.update({f"{run or 'human'}.confidence.{k}": v for k, v in self.detectors[run].state().items()})
        main = records[RUN_MAIN]
        report = {
            "error": main.error,
            "baseline_error": records[RUN_BASELINE].error if RUN_BASELINE in records else None,
            "contact_prob": main.contact_prob,
            "status": int(main.status),
        }
        return FrameRecord(frame=frame, runs=records, **inputs.object_fields), state, report

    def _checked(self, run: str, frame: int, estimate: HumanFrame, record: RunRecord, stick: np.ndarray | None,
                 human_observed: list[ObservedMask], all_observed: list[ObservedMask]) -> RunRecord:
        """The frame's record with its confidence (:mod:`hoitrack_cli.tracking.confidence`), and with
        ``human.recovery.enabled`` a lost body searched again (:meth:`_recover`)."""
        detector, human = self.detectors[run], self.humans[run]
        ess_fraction = estimate.ess / len(human.particles)
        verdict = detector.assess(record.error_per_view[self.human_view_index], ess_fraction, record.joints)
        recovery = self.plan.config.human.recovery
        attempted = verdict.lost and recovery.enabled and detector.may_retry and not estimate.empty
        if verdict.lost and recovery.enabled:
            status = int(record.status) | Status.LOST
            log.info("frame %d%s: body lost (%s)", frame, f" ({run})" if run else "", ratios_names(verdict.ratios))
            found = self._recover(run, frame, estimate, stick, human_observed) if attempted else None
            if found is not None:
                record = self._run_record(found, stick, all_observed)
                verdict = detector.assess(record.error_per_view[self.human_view_index], ess_fraction, None)
                status |= 0 if verdict.lost else Status.RECOVERED
                log.info("frame %d: %s (%s)", frame, "still lost" if verdict.lost else "recovered",
                         ratios_names(verdict.ratios))
            record = dataclasses.replace(record, status=status)
        detector.accept(record.joints, record.pose, None if verdict.lost else float(verdict.terms[0]),
                        np.asarray(record.contact, dtype=np.float64))
        if attempted and verdict.lost:
            detector.hold_off(recovery.retry_after)
        return dataclasses.replace(record, confidence=verdict.confidence, confidence_terms=verdict.terms)

    def _recover(self, run: str, frame: int, estimate: HumanFrame, stick: np.ndarray | None,
                 human_observed: list[ObservedMask]) -> HumanFrame | None:
        """Search a lost frame again on the tracking views (:mod:`hoitrack_cli.init.recovery`); when
        the pose found fits better than the lost estimate, re-seed the filter there and return
        it as the frame's estimate (its contact state: held hands kept where the fit allows,
        :func:`~hoitrack_cli.init.recovery.recovered_contact`), else None."""
        from .init.recovery import recover_pose, recovered_contact, recovery_starts
        from .render.hull import default_hull_bounds

        plan, human, detector = self.plan, self.humans[run], self.detectors[run]
        settings = plan.config.human.recovery
        error_fn = human.error_function(human_observed, stick)
        masks = None
        if len(plan.human_views) >= 2:
            masks = [plan.capture.silhouette(v, frame) for v in plan.human_views]
            if plan.capture.has_object_masks:
                masks = [m & ~plan.capture.object_mask(v, frame) for m, v in zip(masks, plan.human_views)]
        last_good = estimate.pose if detector.last_good_pose is None else detector.last_good_pose
        starts = recovery_starts(plan.model, last_good, estimate.pose, self.human_cameras, masks,
                                 default_hull_bounds(self.cameras))
        stream = STREAM_HUMAN if run == RUN_MAIN else STREAM_BASELINE
        rng = np.random.default_rng([plan.config.seed, frame, STREAM_RECOVERY, stream])
        pose, report = recover_pose(plan.model, error_fn, starts, rng, settings.particles, settings.layers,
                                    settings.std_factor)
        log.info("frame %d: re-initialisation: error %.3f (lost estimate %.3f), %d evaluations, %.1f s",
                 frame, report.error, estimate.error, report.evaluations, report.seconds)
        contact, error = np.full(2, np.nan), report.error
        if stick is not None and human.settings.object_context:
            held = estimate.contact if detector.last_good_pose is None else detector.last_good_contact
            pose, contact, error = recovered_contact(plan.model, pose, held, error_fn, stick,
                                                     plan.stick_length, plan.stick_radius,
                                                     plan.config.contact.threshold_mm, plan.motion_std)
        if not error < estimate.error:
            return None
        human.reseed(pose, contact)
        return dataclasses.replace(estimate, pose=pose, contact=contact, contact_prob=np.isfinite(contact) * 1.0,
                                   error=error)

    def _run_record(self, estimate: HumanFrame, stick: np.ndarray | None, observed: list[ObservedMask]) -> RunRecord:
        plan = self.plan
        per_view = view_errors(plan.model, self.cameras, observed, estimate.pose, stick, self.stick_cones)
        joints = joint_positions(plan.model, forward_kinematics(plan.model, estimate.pose[None]))[0]
        return RunRecord(
            pose=estimate.pose, joints=joints, contact=estimate.contact, contact_prob=estimate.contact_prob,
            status=frame_status(estimate), ess=estimate.ess, rejections=estimate.rejections,
            error=heldout_error(per_view, plan.views, plan.eq7_views), error_per_view=per_view,
        )


class _HandSession:
    """The hand filter of a ``model: hand`` run, stepped frame by frame (the second paper)."""

    def __init__(self, plan: RunPlan) -> None:
        self.plan = plan
        self.view = plan.human_views[0]
        self.cameras = [plan.capture.camera(v) for v in plan.views]
        self.filter = None

    def _settings(self):
        from .tracking.hand_tracker import HandTrackSettings

        hand = self.plan.config.hand
        return HandTrackSettings(particles=hand.particles, layers=hand.layers, constraints=hand.constraints)

    def start(self) -> None:
        from .tracking.hand_tracker import HandFilter, initialise_hand

        plan = self.plan
        pose = plan.init.pose
        if pose is None:
            mask = plan.capture.silhouette(self.view, plan.frames[0])
            try:
                pose = initialise_hand(plan.capture.camera(self.view), mask, plan.model)
            except ValueError as exc:
                raise CaptureError(f"{plan.capture.root}: view {self.view}, frame {plan.frames[0]}: {exc}") from None
        self.filter = HandFilter(plan.model, plan.capture.camera(self.view), pose, self._settings())

    def restore(self, state: dict[str, np.ndarray], subject: dict | None = None) -> None:  # noqa: ARG002 - no /subject for a hand
        from .tracking.hand_tracker import HandFilter

        plan = self.plan
        self.filter = HandFilter(plan.model, plan.capture.camera(self.view), np.zeros(plan.model.n_params),
                                 self._settings())
        try:
            self.filter.restore({k: state[f"hand.{k}"] for k in ("particles", "weights")})
        except (KeyError, ValueError) as exc:
            raise ResultsFileError(f"{plan.output}: the saved filter state does not fit this run ({exc}); "
                                   "use --overwrite to start again") from None

    def close(self) -> None:
        """Nothing to stop: the hand filter runs frame after frame on the caller's thread."""

    def track(self, frame: int, following: int | None = None  # noqa: ARG002 - no lookahead for a hand
              ) -> tuple[FrameRecord, dict[str, np.ndarray], dict[str, Any]]:
        plan, capture = self.plan, self.plan.capture
        masks = {v: capture.silhouette(v, frame) for v in plan.views}
        estimate = self.filter.step(masks[self.view], np.random.default_rng([plan.config.seed, frame, STREAM_HUMAN]),
                                    frame)
        observed = [ObservedMask.from_mask(masks[v]) for v in plan.views]
        per_view = view_errors(plan.model, self.cameras, observed, estimate.pose)
        joints = joint_positions(plan.model, forward_kinematics(plan.model, estimate.pose[None]))[0]
        record = RunRecord(pose=estimate.pose, joints=joints, contact=np.full(2, np.nan), contact_prob=np.zeros(2),
                           ess=estimate.ess, rejections=estimate.rejected,
                           error=heldout_error(per_view, plan.views, plan.eq7_views), error_per_view=per_view)
        state = {f"hand.{k}": v for k, v in self.filter.state().items()}
        tracking_view = per_view[plan.views.index(self.view)]
        report = {"error": float(tracking_view), "baseline_error": None, "contact_prob": np.zeros(2), "status": 0}
        return FrameRecord(frame=frame, runs={RUN_MAIN: record}), state, report


def observed_mask(mask: np.ndarray, pyramid_level: int) -> ObservedMask | MaskPyramid:
    """A frame's mask (H, W) prepared for the likelihood: an :class:`ObservedMask`, or with a
    pyramid level k > 0 a :class:`MaskPyramid` of levels 0..k (built once per view and frame;
    its level 0 is the ObservedMask)."""
    if pyramid_level == 0:
        return ObservedMask.from_mask(mask)
    return MaskPyramid.from_mask(mask, pyramid_level + 1)


def frame_status(estimate: HumanFrame) -> Status:
    """The ``/human/status`` flags of one frame's estimate."""
    status = Status.OK
    if estimate.at_bound:
        status |= Status.REJECTION_BOUND
    if estimate.empty:
        status |= Status.EMPTY_SILHOUETTE
    if estimate.degenerate:
        status |= Status.DEGENERATE_WEIGHTS
    return status


# --------------------------------------------------------------------------------------------
# Summary


def summarise(plan: RunPlan, *, resumed_from: int, seconds: float, tracked: int) -> dict[str, Any]:
    """The JSON summary of a finished run, read back from its results file."""
    results = read_results(plan.output)
    runs = {}
    for name, run in results.runs.items():
        flagged = run.status != 0
        held = run.contact_prob > 0.5
        runs[results.label(name)] = {
            "mean_error": _finite_mean(run.error),
            "mean_error_from_frame_20": _finite_mean(run.error[results.frames >= 20]),
            "flagged_frames": int(flagged.sum()),
            "rejection_bound_frames": int(((run.status & Status.REJECTION_BOUND) != 0).sum()),
            "lost_frames": int(((run.status & Status.LOST) != 0).sum()),
            "recovered_frames": int(((run.status & Status.RECOVERED) != 0).sum()),
            "contact_frames": {"left": int(held[:, 0].sum()), "right": int(held[:, 1].sum())},
        }
    summary = {
        "output": str(plan.output),
        "capture": str(plan.capture.root),
        "frames": int(results.n_frames),
        "first_frame": int(results.frames[0]) if results.n_frames else None,
        "last_frame": int(results.frames[-1]) if results.n_frames else None,
        "human_views": list(plan.human_views),
        "heldout_views": list(plan.heldout_views),
        "eq7_views": list(plan.eq7_views),
        "eq7_heldout": plan.eq7_heldout,  # false: heldout: none, Eq. 7 on the tracking views
        "object_views": list(plan.object_views),
        "seed": plan.config.seed,
        "init": plan.init.source,
        "init_views": list(plan.init.views),
        "subject": results.subject_source,  # capture.yaml, or the init.shape fit (/subject)
        "runs": runs,
        "object_mean_error": _finite_mean(results.object_error) if results.object_error is not None else None,
        "resumed_from_frames": resumed_from,
        "tracked_frames": tracked,
        "seconds": round(seconds, 3),
        "frames_per_s": round(tracked / seconds, 3) if seconds > 0 and tracked else None,
        "complete": results.complete,
    }
    if RUN_BASELINE in results.runs:
        main = runs[results.label(RUN_MAIN)]["mean_error_from_frame_20"]
        base = runs[RUN_BASELINE]["mean_error_from_frame_20"]
        summary["error_ratio_from_frame_20"] = main / base if main is not None and base else None
    return summary


def _finite_mean(values: np.ndarray) -> float | None:
    values = np.asarray(values, dtype=np.float64)
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else None


def track(config: RunConfig, *, overwrite: bool = False, resume: bool = False,
          progress: Callable[[FrameProgress], None] | None = None) -> dict[str, Any]:
    """Plan and run (see :func:`plan_run` and :func:`run_plan`)."""
    plan = plan_run(config)
    _check_output(plan, overwrite=overwrite, resume=resume)
    return run_plan(plan, overwrite=overwrite, resume=resume, progress=progress)


def _check_output(plan: RunPlan, *, overwrite: bool, resume: bool, config_path: Path | None = None) -> None:
    """Refuse a results path in the way before the work starts (the writer checks again).

    Refused: a folder that cannot hold it (a parent that is a file, a read-only folder), one of
    the run's own inputs (``config_path``, the capture's files, the init and motion files), an
    existing file without ``overwrite``/``resume``, and for ``overwrite`` anything but a results
    file no other process is writing (:func:`~hoitrack_cli.io.results.runs.check_replaceable`).
    """
    if overwrite and resume:
        raise InputError("give --overwrite or --resume, not both")
    path = plan.output
    _check_output_folder(path)
    if not (path.exists() or path.is_symlink()):
        return
    used = _input_using(path, plan, config_path)
    if used is not None:
        raise ResultsFileError(f"{path}: is {used}, an input of this run; give the results another path (-o)")
    if not path.is_file():
        raise ResultsFileError(f"{path}: exists and is not a file")
    if not (overwrite or resume):
        raise ResultsFileError(f"{path}: results file exists; use --overwrite to replace it or --resume to continue it")
    if overwrite:
        check_replaceable(path)


def _check_output_folder(path: Path) -> None:
    """The nearest existing folder above ``path`` must be a folder this process can write in
    (the writer creates the missing ones; :func:`~hoitrack_cli.io.output.output_problem`)."""
    problem = output_problem(path)
    if problem is None:
        return
    if problem.not_a_folder:
        raise ResultsFileError(f"{path}: cannot write the results there: {problem.folder} is a file, not a folder")
    raise ResultsFileError(f"{path}: cannot write the results there: folder {problem.folder} is not writable "
                           f"({problem.reason})")


def _run_inputs(plan: RunPlan, config_path: Path | None):
    """(what, path) of every file the run reads."""
    config, capture = plan.config, plan.capture
    if config_path is not None:
        yield "the run config", Path(config_path)
    yield "the capture's calibration", capture.root / CALIBRATION_FILE
    yield "the capture's description", capture.root / META_FILE
    if capture.groundtruth is not None:
        yield "the capture's ground truth", Path(capture.groundtruth)
    for kind, files in (("silhouette", capture.silhouette_files), ("object mask", capture.object_files)):
        for view, paths in files.items():
            yield from ((f"a {kind} of view {view}", Path(f)) for f in paths)
    if isinstance(config.init.pose, Path):
        yield "the init pose file (init.pose)", config.init.pose
    if config.init.joints is not None:
        yield "the init joints file (init.joints)", config.init.joints
    yield "the motion model", Path(config.human.motion_model or default_motion_model_path())


def _input_using(path: Path, plan: RunPlan, config_path: Path | None) -> str | None:
    """What ``path`` is among the run's inputs (the same file, by device and inode), else None."""
    target = os.stat(path)
    for what, used in _run_inputs(plan, config_path):
        try:
            found = os.stat(used)
        except OSError:
            continue
        if (found.st_dev, found.st_ino) == (target.st_dev, target.st_ino):
            return what
    return None


__all__ = [
    "InitialState",
    "RunPlan",
    "FrameProgress",
    "plan_run",
    "run_plan",
    "track",
    "frame_status",
    "summarise",
    "default_motion_model_path",
]
