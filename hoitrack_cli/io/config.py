"""Run configuration: frozen dataclasses loaded from YAML, with ``--set key.path=value`` overrides.

The schema is the "Run config (YAML)" section of DESIGN.md::

    capture: ../sample_data/walk_stick      # relative to this file
    views: {object: [cam0, ...], human: cam0, heldout: auto}
    frames: {start: 0, stop: null}
    object: {particles: 500, layers: 10}
    human: {particles: 100, layers: 10, object_context: true, render_object: true, motion_model: null}
    contact: {p_letgo: 0.01, threshold_mm: 100, slide_sigma_mm: 10, penetration_tolerance_mm: 15, max_tries: 50,
              move_with_object: true, flip_probability: 0.5, flip_within_mm: 150}
    init: {pose: groundtruth}               # or a pose file, bootstrap: {...}, or joints: FILE.csv
    output: runs/walk_stick.h5
    compare: false                          # true: also the baseline, both runs in one file
    model: body40                           # or hand (the second paper's tracker, one view)
    hand: {particles: 150, layers: 6, constraints: true}
    masks: null                             # or {method: plate, object_colours: [...]}: make missing masks
    checks: {calibration: error}            # warn: run on a calibration that `calib check` finds implausible
    seed: 0

Decisions
---------
- Every key but ``capture`` has a default; a missing section takes its dataclass defaults.
- Unknown keys are errors naming the key path and suggesting the closest known key.
- Types are read from the dataclass annotations by one generic converter (:func:`from_dict`):
  ``int`` refuses booleans and floats, ``float`` accepts integers, ``bool`` accepts only
  ``true``/``false``, ``tuple[str, ...]`` accepts a YAML list and stores a tuple (the configs are
  frozen all the way down). Adding a section is adding a dataclass field with a default.
- ``Path`` fields (``capture``, ``output``, ``init.pose`` when it is a file, ``init.joints``,
  ``human.motion_model``) are
  resolved against the config file's directory. Paths given with ``--set`` are resolved against
  the current directory, like any other command-line path.
- ``views.object: null`` (the default) means every camera of the capture; an empty list means no
  object (the human is tracked alone). ``views.heldout: auto`` means every view not used for the
  human. Whether the names exist in the capture is checked when the capture is opened, not here.
- ``views.human: all`` tracks the human on every calibrated view. Then no view is left to hold
  out, and ``heldout: auto`` is refused when the capture is opened rather than giving an empty,
  NaN Eq. 7: ``heldout: none`` says so explicitly, and Eq. 7 is then the tracking views' mean,
  labelled "not held out" (the summary's ``eq7_heldout: false``). ``none`` may also be chosen
  with a list of human views that leaves views over.
- ``init`` takes exactly one of ``pose``, ``bootstrap`` and ``joints``; with none of them,
  ``pose: groundtruth`` applies. ``init.bootstrap.views`` (``tracking`` by default, ``all``, or
  names) picks the views the first-frame search sees.
- All problems found in one file are reported together, one line each. A message quotes at
  most :data:`QUOTE_LIMIT` characters of what the user wrote (:func:`excerpt`).
- ``seed`` is from 0 to :data:`MAX_SEED` (2**63-1): the results file stores it as an int64.
- ``checks.calibration``: before a run, the calibration's plausibility is checked for the views
  the run uses (:mod:`hoitrack_cli.io.calib.check`: metres labelled mm, a principal point off
  the image, a camera looking away from the rest). ``error`` (the default) refuses the run
  (exit 2, naming the camera and the reason); ``warn`` logs each finding as a warning and runs,
  for a rig that is odd on purpose. A rotation that is not one, or a focal length <= 0, is
  refused when the calibration is read, whatever this says.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import functools
import os
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Union

import yaml

from ..core.errors import ConfigError, HoitrackError
from ..tracking.confidence import LossThresholds

__all__ = [
    "RunConfig",
    "ViewsConfig",
    "FramesConfig",
    "ObjectConfig",
    "HumanConfig",
    "RecoveryConfig",
    "ContactConfig",
    "BootstrapConfig",
    "ShapeConfig",
    "InitConfig",
    "HandConfig",
    "ChecksConfig",
    "load_config",
    "config_from_dict",
    "config_to_dict",
    "config_to_yaml",
    "apply_overrides",
    "from_dict",
    "validate_dict",
    "read_yaml_mapping",
    "excerpt",
    "to_dict",
]


# The largest seed: results and ground-truth files store it as an int64 attribute
# (:mod:`hoitrack_cli.io.results.schema`); numpy's SeedSequence takes any integer >= 0.
MAX_SEED = 2**63 - 1

# The most characters of the user's own text (values, snippets, file contents) an error quotes.
QUOTE_LIMIT = 200

# ``views.human: all``: every calibrated view of the capture, resolved when it is opened.
ALL_VIEWS = "all"

# --------------------------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ViewsConfig:
    """Which views are used for what.

    Attributes
    ----------
    object : tuple of str or None
        Views the object is tracked on; None = all cameras of the capture, () = no object.
    human : str or tuple of str
        The view (the paper: one) or views the human is tracked on; ``'all'`` = every
        calibrated view of the capture (so a camera cannot be called ``all``).
    heldout : 'auto', 'none' or tuple of str
        Views of the Eq. 7 error; ``'auto'`` = every view not used for the human (an error
        when that leaves none: write ``none``); ``'none'`` = nothing held out, Eq. 7 is then
        the mean over the tracking views and is labelled "not held out" wherever it is
        reported. An empty list is refused (it would be a NaN Eq. 7).
    """

    object: tuple[str, ...] | None = None
    human: str | tuple[str, ...] = "cam0"
    heldout: Literal["auto", "none"] | tuple[str, ...] = "auto"

    def __post_init__(self) -> None:
        human = self.human_views
        if not human:
            raise ValueError("human: needs at least one view")
        if ALL_VIEWS in human and human != (ALL_VIEWS,):
            raise ValueError(f"human: '{ALL_VIEWS}' means every view; give it alone (human: {ALL_VIEWS}), "
                             "not in a list")
        if self.heldout == ():  # would make Eq. 7 NaN without saying why
            raise ValueError("heldout: an empty list holds no view out; write heldout: none to report Eq. 7 "
                             "on the tracking views (labelled not held out)")
        for name, views in (("object", self.object or ()), ("human", human), ("heldout", self.heldout)):
            if views not in ("auto", "none"):
                _check_unique(name, views)
        if self.heldout not in ("auto", "none"):
            shared = [v for v in self.heldout if v in human]
            if shared:
                raise ValueError(f"heldout: {', '.join(shared)} also tracked as human view(s)")
            if human == (ALL_VIEWS,):
                raise ValueError(f"heldout: human: {ALL_VIEWS} tracks every view, so none is left to hold out; "
                                 "write heldout: none")

    @property
    def human_views(self) -> tuple[str, ...]:
        """The human views as a tuple, whether one name or a list was given (``('all',)`` for
        ``all``: the capture resolves it, :func:`hoitrack_cli.pipeline.plan_run`)."""
        return (self.human,) if isinstance(self.human, str) else self.human


@dataclass(frozen=True)
class FramesConfig:
    """Frame range ``[start, stop)`` of the capture; ``stop: null`` = to the end."""

    start: int = 0
    stop: int | None = None

    def __post_init__(self) -> None:
        if self.start < 0:
            raise ValueError(f"start: must be >= 0, got {self.start}")
        if self.stop is not None and self.stop <= self.start:
            raise ValueError(f"stop: must be greater than start ({self.start}), got {self.stop}")


@dataclass(frozen=True)
class ObjectConfig:
    """Annealed particle filter of the object (the paper: 500 particles, 10 layers).

    Attributes
    ----------
    pyramid_level : 0, 1 or 2
        Coarse to fine (issue 17): the annealing layers before the last ``pyramid_fine_layers``
        weight on the masks and cameras reduced ``2^pyramid_level`` times
        (:mod:`hoitrack_cli.render.pyramid`, exact on its grid), the last ones and the
        estimate's error at full resolution. 0 (default): every layer at full resolution, the
        paper's filter bit for bit.
    pyramid_fine_layers : int
        In 1..layers: the last layers at full resolution (default 1).
    """

    particles: int = 500
    layers: int = 10
    pyramid_level: int = 0
    pyramid_fine_layers: int = 1

    def __post_init__(self) -> None:
        _check_positive(self, "particles", "layers")
        _check_pyramid_keys(self.pyramid_level, self.pyramid_fine_layers, self.layers)


CONFIG_PYRAMID_LEVELS = (0, 1, 2)


def _check_pyramid_keys(level: int, fine_layers: int, layers: int) -> None:
    """``pyramid_level`` in 0..2 and ``pyramid_fine_layers`` in 1..layers (``key: message``)."""
    if isinstance(level, bool) or level not in CONFIG_PYRAMID_LEVELS:
        raise ValueError(f"pyramid_level: must be 0, 1 or 2, got {level!r}")
    if isinstance(fine_layers, bool) or not 1 <= fine_layers <= layers:
        raise ValueError(f"pyramid_fine_layers: must be in 1..{layers} (the layers), got {fine_layers!r}")


@dataclass(frozen=True)
class PartitionBudget:
    """One partition of ``human.search: partitioned``: particles of each of its annealing layers."""

    particles: int = 50
    layers: int = 3

    def __post_init__(self) -> None:
        _check_positive(self, "particles", "layers")


@dataclass(frozen=True)
class PartitionsConfig:
    """The partitions of ``human.search: partitioned``, searched in this order
    (:mod:`hoitrack_cli.tracking.partition`). The default budget, with ``human.particles`` (100) for
    the whole-body temporal layer, is 100 + 100 x 3 + 4 x 50 x 3 = 1000 evaluations a frame, the
    paper's 100 x 10."""

    trunk: PartitionBudget = field(default_factory=lambda: PartitionBudget(particles=100))
    l_arm: PartitionBudget = field(default_factory=PartitionBudget)
    r_arm: PartitionBudget = field(default_factory=PartitionBudget)
    l_leg: PartitionBudget = field(default_factory=PartitionBudget)
    r_leg: PartitionBudget = field(default_factory=PartitionBudget)

    def budgets(self) -> tuple[tuple[str, int, int], ...]:
        """``(name, particles, layers)`` per partition, in search order."""
        return tuple((f.name, getattr(self, f.name).particles, getattr(self, f.name).layers)
                     for f in dataclasses.fields(self))


@dataclass(frozen=True)
class RecoveryConfig:
    """Loss detection and local re-initialisation of the body (``human.recovery``; issue 16).

    Every frame's estimate gets a confidence (:mod:`hoitrack_cli.tracking.confidence`: its fit on
    the tracking views, the spread of that fit between them, the ESS fraction and the largest
    joint speed, each against the threshold below), stored in ``/human/confidence`` whether or
    not this is enabled. Enabled, a frame judged lost is searched again from the current
    silhouettes of the tracking views (:mod:`hoitrack_cli.init.recovery`: the bootstrap's staged
    search from the last good pose, the lost estimate and the hull centre, at ``std_factor`` of
    the bootstrap's std), the better of the two poses is the frame's estimate, and the particle
    set is re-seeded at it; the frame is flagged ``lost`` (and ``recovered`` when the new pose
    passes the fit tests) in ``/human/status``. Disabled (the default), the run is the one
    without this section, bit for bit.

    Attributes
    ----------
    enabled : bool
    fit_max : float
        Largest mean ``1 - IoU`` on the tracking views of a body still tracked.
    fit_ratio : float
        Largest fit as a multiple of the median fit of the last ``window`` good frames.
    spread_max : float
        Largest difference of ``1 - IoU`` between two tracking views.
    ess_min : float
        Smallest ESS / particles, in [0, 1) (the survival-rate schedule holds it near 0.5).
    speed_max_mm_s : float
        Largest joint speed between two frames, mm/s.
    window : int
        Good frames the reference fit is the median of.
    particles, layers : int
        Of each stage of the re-initialisation.
    std_factor : float
        The re-initialisation's std as a fraction of the bootstrap's (> 0).
    retry_after : int
        Frames after a failed re-initialisation before the next one is tried (>= 1): a body out
        of sight must not cost a search every frame.
    """

    enabled: bool = False
    # The detector's thresholds: defaults and checks are LossThresholds' own.
    fit_max: float = LossThresholds.fit_max
    fit_ratio: float = LossThresholds.fit_ratio
    spread_max: float = LossThresholds.spread_max
    ess_min: float = LossThresholds.ess_min
    speed_max_mm_s: float = LossThresholds.speed_max_mm_s
    window: int = LossThresholds.window
    particles: int = 200
    layers: int = 4
    std_factor: float = 0.5
    retry_after: int = 5

    def __post_init__(self) -> None:
        _check_positive(self, "window", "particles", "layers", "retry_after")
        if not self.std_factor > 0:
            raise ValueError(f"std_factor: must be > 0, got {self.std_factor}")
        self.thresholds()

    def thresholds(self) -> LossThresholds:
        """The loss detector's thresholds (:class:`~hoitrack_cli.tracking.confidence.LossThresholds`)."""
        return LossThresholds(**{f.name: getattr(self, f.name) for f in dataclasses.fields(LossThresholds)})


@dataclass(frozen=True)
class RefineConfig:
    """Local refinement of the annealed human estimate (:mod:`hoitrack_cli.tracking.refine`).

    Attributes
    ----------
    steps : int
        Levenberg-Marquardt steps (Jacobians) on the silhouette-boundary chamfer residuals of the
        tracking views after each frame's annealing, every body DOF free within its limits; 0
        (default): none. A refined pose is kept only when it does not raise the filter's error
        and keeps a held hand at the stick; it then replaces the estimate and moves every
        particle by the same offset (the next frame predicts from it).
    """

    steps: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.steps, bool) or self.steps < 0:
            raise ValueError(f"steps: must be an integer >= 0, got {self.steps!r}")


@dataclass(frozen=True)
class HumanConfig:
    """Annealed particle filter of the human (the paper: 100 particles on one view).

    Attributes
    ----------
    object_context : bool
        ``false`` is the baseline tracker of the paper (no contact, no object).
    render_object : bool
        Render the tracked stick with each particle's body in the likelihood (Section 4.1; on
        by default: the observed silhouettes contain the stick, and a body rendered alone is
        drawn towards its pixels). The baseline never renders it: it knows no object.
    motion_model : Path or None
        A motion-model YAML (``hoitrack learn-motion``) giving Eq. 2's C; None = the learned
        default shipped with the package (``configs/motion_body40.yaml``).
    search : 'paper' or 'partitioned'
        ``paper``: the plain APF, ``particles`` x ``layers`` over the whole body (the paper's
        search, bit for bit). ``partitioned``: a whole-body temporal layer of ``particles``, then
        the trunk and each limb annealed on its own with the ``partitions`` budgets (``layers``
        unused; :mod:`hoitrack_cli.tracking.partition`).
    partitions : PartitionsConfig
        Particles and layers of each partition (``search: partitioned`` only).
    recovery : RecoveryConfig
        Loss detection and local re-initialisation (off by default).
    chamfer_weight : float
        >= 0, dimensionless. The error of every particle becomes ``(1 - IoU) + chamfer_weight x``
        the silhouette-boundary chamfer term per tracking view, averaged over the views
        (:mod:`hoitrack_cli.tracking.chamfer`): the mean distance (px) of the rendered parts'
        outlines to the observed silhouette plus that of the observed edge to the rendered parts
        (cut off at 3 px against shadows and noise), divided by ``sqrt(|D|)`` (px, ``|D|`` the
        observed area), so the weight does not depend on the resolution. At weight 1 an outline
        ``d`` px off costs about ``d / sqrt(|D|)``: 0.018 a pixel for walk_stick's ~3000 px
        silhouettes, a slope that goes on where ``1 - IoU`` has gone flat (a limb off its
        silhouette). 0 (default): Eq. 3 alone, bit for bit. See the README ("Chamfer term and
        refinement") for its measured effect.
    refine : RefineConfig
        Local refinement after the annealing (off by default).
    pyramid_level : 0, 1 or 2
        Coarse to fine, as ``object.pyramid_level``: the ``1 - IoU`` of the layers before the
        last ``pyramid_fine_layers`` on the tracking views' masks reduced ``2^pyramid_level``
        times (a chamfer term stays at full resolution); with ``search: partitioned`` the
        temporal layer and each partition's layers but its last ``pyramid_fine_layers``. 0
        (default): off, bit for bit.
    pyramid_fine_layers : int
        In 1..layers (with ``search: partitioned``: 1..the fewest layers of a partition).
    predict : 'none', 'velocity' or 'root_velocity'
        ``none`` (default): Eq. 2 as in the paper, a random walk around each particle's last
        value, bit for bit. ``velocity``: before each frame's diffusion every particle's body is
        shifted by ``predict_damping x`` the step between the filter's last two estimates (a
        damped constant-velocity prediction; contact coordinates not shifted; limits kept by
        reflection; Eq. 4-6 applied after it as without it). For motion faster than the
        learned random walk follows (a run's ~110 mm a frame against its ~38 mm std).
        ``root_velocity``: the root's six parameters only (a joint's step between two
        estimates is mostly their noise, and extrapolating it drifts).
    predict_damping : float
        In [0, 1] (default 0.5): the share of the last step carried into the prediction (0.8
        drifted an arm off on walk_stick's rig: 78 mm against 27.5).
    predict_widen : float
        >= 0 (default 0: off). With a prediction, the frame's Eq. 2 std of each predicted
        parameter becomes ``sqrt(std^2 + (predict_widen x |last step|)^2)``: a fast motion is
        searched more widely, a still one keeps the learned std.
    floor_weight : float
        >= 0 (default 0: off, bit for bit). A particle whose body reaches below the floor (z = 0)
        costs ``floor_weight`` more per 10 mm (:class:`hoitrack_cli.tracking.tracker.HumanSettings`):
        a silhouette's shadow under the feet otherwise draws the legs into the floor.
    """

    particles: int = 100
    layers: int = 10
    object_context: bool = True
    render_object: bool = True
    motion_model: Path | None = None
    search: Literal["paper", "partitioned"] = "paper"
    partitions: PartitionsConfig = field(default_factory=PartitionsConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    chamfer_weight: float = 0.0
    refine: RefineConfig = field(default_factory=RefineConfig)
    pyramid_level: int = 0
    pyramid_fine_layers: int = 1
    predict: Literal["none", "velocity", "root_velocity"] = "none"
    predict_damping: float = 0.5
    predict_widen: float = 0.0
    floor_weight: float = 0.0

    def __post_init__(self) -> None:
        _check_positive(self, "particles", "layers")
        if not 0.0 <= self.floor_weight < float("inf"):
            raise ValueError(f"floor_weight: must be finite and >= 0, got {self.floor_weight!r}")
        if not 0.0 <= self.predict_damping <= 1.0:
            raise ValueError(f"predict_damping: must be in [0, 1], got {self.predict_damping!r}")
        if not 0.0 <= self.predict_widen < float("inf"):
            raise ValueError(f"predict_widen: must be finite and >= 0, got {self.predict_widen!r}")
        layers = self.layers
        if self.search == "partitioned":
            layers = min(budget[2] for budget in self.partitions.budgets())
        _check_pyramid_keys(self.pyramid_level, self.pyramid_fine_layers, layers)
        if not 0.0 <= self.chamfer_weight < float("inf"):
            raise ValueError(f"chamfer_weight: must be finite and >= 0, got {self.chamfer_weight!r}")


@dataclass(frozen=True)
class ContactConfig:
    """Hand-object contact (Eq. 4-6).

    Attributes
    ----------
    p_letgo : float
        Probability per frame that a hand in contact lets go, in [0, 1].
    threshold_mm : float
        Largest hand-to-stick distance that counts as contact, mm.
    slide_sigma_mm : float
        Standard deviation of the contact point sliding along the stick per frame, mm.
    penetration_tolerance_mm : float
        Stick-body interpenetration allowed before a sample is rejected, mm (the model's
        uncertainty about the subject's girth; see :mod:`hoitrack_cli.tracking.contact`).
    max_tries : int
        The bound on the rejection sampler's draws per particle and layer; a frame where a
        particle reaches it is flagged in ``/human/status``.
    move_with_object : bool
        Eq. 5's ``K``: before Eq. 2's noise, move each held hand's arm onto this frame's stick
        (:func:`hoitrack_cli.tracking.contact.project_onto_contacts`); false: a random walk around the
        previous pose, rejection sampling alone (the paper's implementation).
    flip_probability : float
        In [0, 1]: the chance per frame that a free hand's arm is mirrored in depth when its
        mirror image lands within ``flip_within_mm`` of the stick (not in the paper; the
        forward/backward ambiguity of one view, see :mod:`hoitrack_cli.tracking.contact`); 0: no flips,
        the paper's proposal.
    flip_within_mm : float
        How near the stick's axis a mirrored hand must land to be flipped, mm (> 0).
    """

    p_letgo: float = 0.01
    threshold_mm: float = 100.0
    slide_sigma_mm: float = 10.0
    penetration_tolerance_mm: float = 15.0
    max_tries: int = 50
    move_with_object: bool = True
    flip_probability: float = 0.5
    flip_within_mm: float = 150.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.flip_probability <= 1.0:
            raise ValueError(f"flip_probability: must be in [0, 1], got {self.flip_probability}")
        if not self.flip_within_mm > 0:
            raise ValueError(f"flip_within_mm: must be > 0, got {self.flip_within_mm}")
        if self.max_tries < 1:
            raise ValueError(f"max_tries: must be >= 1, got {self.max_tries}")
        if not self.penetration_tolerance_mm >= 0:
            raise ValueError(f"penetration_tolerance_mm: must be >= 0, got {self.penetration_tolerance_mm}")
        if not 0.0 <= self.p_letgo <= 1.0:
            raise ValueError(f"p_letgo: must be in [0, 1], got {self.p_letgo}")
        if not self.threshold_mm > 0:
            raise ValueError(f"threshold_mm: must be > 0, got {self.threshold_mm}")
        if not self.slide_sigma_mm >= 0:
            raise ValueError(f"slide_sigma_mm: must be >= 0, got {self.slide_sigma_mm}")


@dataclass(frozen=True)
class BootstrapConfig:
    """First-frame search from a standing pose at the visual-hull centre.

    Attributes
    ----------
    particles, layers : int
        Of each annealed search stage.
    views : 'tracking', 'all' or tuple of str
        The views whose silhouettes the search sees: ``tracking`` (default) the human's
        tracking views, so that Eq. 7 on the held-out views stays held out from frame 0;
        ``all`` every view of the capture (the held-out ones shape the first pose); or names.
    restarts : int
        Independent full searches of each kept heading, the best kept (1: the search before
        issue 16's suite, which on 8 views put walk seed 1 backwards, 406 mm; 2 doubles the
        search's time and found it, 57 mm).
    """

    particles: int = 500
    layers: int = 10
    views: Literal["tracking", "all"] | tuple[str, ...] = "tracking"
    restarts: int = 2

    def __post_init__(self) -> None:
        _check_positive(self, "particles", "layers", "restarts")
        _check_view_choice(self.views)


@dataclass(frozen=True)
class ShapeConfig:
    """The subject's shape estimated before tracking (``init.shape``; issue 16;
    :mod:`hoitrack_cli.init.shape`).

    The radii of every rendered segment group (left and right together; with ``lengths`` also
    every group's length and the stature) are fitted, with the poses of the first ``frames``
    frames, to the silhouettes of ``views``, starting from the capture's ``subject`` entry (a
    hint). Opt-in: not in the shipped configs (README: Many views, the subject's shape). The fitted
    dimensions are stored in ``/subject`` and the run tracks with them (``evaluate`` reads them
    back). Absent (the default), the run tracks with the capture's subject, bit for bit as before.

    Attributes
    ----------
    frames : int
        The first frames fitted together (>= 1): a pose error differs from frame to frame, a
        shape error does not. A run with an object fits its first frame only, with the stick
        rendered at its first pose (its later poses are not known yet).
    rounds : int
        Rounds of pose annealing and factor search (:mod:`hoitrack_cli.init.shape`).
    views : 'tracking', 'all' or tuple of str
        As ``init.bootstrap.views``: ``tracking`` (default) keeps the held-out views out of it.
    floor : bool
        The subject touches the floor (z = 0) in the fitted frames (standing, walking, lying):
        the body's lowest point is held there softly. Without it the legs grow into the shadow
        real silhouettes carry under the feet. False for a capture that starts mid-jump.
    lengths : bool
        Fit the stature and the segment lengths as well as the radii. Off by default: on the
        synthetic captures (406 x 306, medium noise) the fitted lengths made tracking worse than
        the radii alone (walk, 8 views, seed 0: 23.4 against 22.3 mm from the true pose, 27.8
        against 25.5 from the bootstrap), and over the motion suite even the radii alone made it
        worse than no fit (README: Many views, the subject's shape).
    """

    frames: int = 3
    rounds: int = 3
    views: Literal["tracking", "all"] | tuple[str, ...] = "tracking"
    floor: bool = True
    lengths: bool = False

    def __post_init__(self) -> None:
        _check_positive(self, "frames", "rounds")
        _check_view_choice(self.views)


@dataclass(frozen=True)
class InitConfig:
    """How the first frame is initialised: exactly one of the three.

    Attributes
    ----------
    pose : 'groundtruth' or Path or None
        The synthetic capture's truth, or a pose file (``.npy`` or ``.csv`` with parameter names).
    bootstrap : BootstrapConfig or None
        Search the first frame instead.
    joints : Path or None
        3D joint positions to fit the model to: a CSV ``joint,x,y,z`` (mm, world), or another
        tracker's keypoints (Pose2Sim ``.trc``, Anipose ``points_3d`` ``.csv``, EasyMocap
        ``keypoints3d`` folder or ``.json``; :mod:`hoitrack_cli.io.keypoints`).
    joints_frame : int or None
        The keypoint file's frame index fitted (default: the run's first frame, ``frames.start``).
    joints_up : 'auto', 'y' or 'z'
        The keypoint file's up axis (``auto``: y for TRC, z for Anipose and EasyMocap).
    joints_units : 'auto', 'mm', 'cm' or 'm'
        Override the keypoint file's units (``auto``: TRC's header, mm for Anipose, m for EasyMocap).
    joints_person : int or None
        EasyMocap's person id (default: the first person of the first file).
    shape : ShapeConfig or None
        Estimate the subject's shape after the first pose is found, whichever of the three found
        it (None: the capture's subject).
    """

    pose: Literal["groundtruth"] | Path | None = None
    bootstrap: BootstrapConfig | None = None
    joints: Path | None = None
    joints_frame: int | None = None
    joints_up: Literal["auto", "y", "z"] = "auto"
    joints_units: Literal["auto", "mm", "cm", "m"] = "auto"
    joints_person: int | None = None
    shape: ShapeConfig | None = None

    def __post_init__(self) -> None:
        given = [name for name in ("pose", "bootstrap", "joints") if getattr(self, name) is not None]
        if not given:
            object.__setattr__(self, "pose", "groundtruth")
        elif len(given) > 1:
            raise ValueError(f"give only one of pose, bootstrap, joints (got {', '.join(given)})")
        if self.joints is None:
            for name, default in (("joints_frame", None), ("joints_up", "auto"), ("joints_units", "auto"),
                                  ("joints_person", None)):
                if getattr(self, name) != default:
                    raise ValueError(f"{name}: only with init.joints")
        if self.joints_frame is not None and self.joints_frame < 0:
            raise ValueError(f"joints_frame: must be >= 0, got {self.joints_frame}")


@dataclass(frozen=True)
class ChecksConfig:
    """What a pre-run check does when it finds something implausible (not invalid).

    Attributes
    ----------
    calibration : 'error' or 'warn'
        The calibration's plausibility findings (``hoitrack calib check``) for the views of the
        run: ``error`` refuses the run, ``warn`` logs them and runs.
    """

    calibration: Literal["error", "warn"] = "error"


@dataclass(frozen=True)
class HandConfig:
    """The hand tracker of the second paper (``model: hand``; ICPR 2004): particles and layers
    per annealing stage (global pose, then fingers), and its kinematic constraints on or off."""

    particles: int = 150
    layers: int = 6
    constraints: bool = True

    def __post_init__(self) -> None:
        _check_positive(self, "particles", "layers")


@dataclass(frozen=True)
class RunConfig:
    """A tracking run. ``output: null`` lets the caller derive the results path.

    ``compare: true`` also runs the baseline (the same human tracker without object context)
    and writes both runs to one file (``/human``, ``/baseline/human``). ``model: hand`` tracks
    a hand (the second paper) on the one view ``views.human`` with the ``hand:`` settings; the
    object and contact sections do not apply to it. ``masks`` (the settings of
    :class:`hoitrack_cli.io.masks.MaskSettings`, checked when the run is planned) makes the masks
    from the capture's frames or videos when it has none, and caches them into the capture.
    """

    capture: Path
    views: ViewsConfig = field(default_factory=ViewsConfig)
    frames: FramesConfig = field(default_factory=FramesConfig)
    object: ObjectConfig = field(default_factory=ObjectConfig)
    human: HumanConfig = field(default_factory=HumanConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    init: InitConfig = field(default_factory=InitConfig)
    output: Path | None = None
    compare: bool = False
    model: Literal["body40", "hand"] = "body40"
    hand: HandConfig = field(default_factory=HandConfig)
    masks: dict[str, Any] | None = None
    checks: ChecksConfig = field(default_factory=ChecksConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"seed: must be an integer from 0 to 2**63-1 ({MAX_SEED}), got {_describe(self.seed)}")
        if self.compare and not self.human.object_context:
            raise ValueError("compare: true needs human.object_context: true (the baseline is the run without it)")
        if self.model == "hand" and self.compare:
            raise ValueError("compare: true applies to the body tracker, not to model: hand")
        if self.compare and self.views.object == ():
            raise ValueError("compare: true needs an object to compare against (views.object is empty)")


def _check_positive(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if value < 1:
            raise ValueError(f"{name}: must be >= 1, got {value}")


def _check_view_choice(views) -> None:
    """``tracking``, ``all`` or a non-empty list of distinct view names (``init.bootstrap.views``,
    ``init.shape.views``); the names themselves are checked against the capture when it is opened."""
    if not isinstance(views, str):
        if not views:
            raise ValueError("views: needs at least one view (or tracking, all)")
        _check_unique("views", views)


def _check_unique(name: str, views: tuple[str, ...]) -> None:
    repeated = sorted({v for v in views if views.count(v) > 1})
    if repeated:
        raise ValueError(f"{name}: view(s) listed twice: {', '.join(repeated)}")


# --------------------------------------------------------------------------------------------
# Loading a run config
# --------------------------------------------------------------------------------------------


def load_config(path: str | Path, overrides: typing.Sequence[str] = ()) -> RunConfig:
    """Read a run config file, apply ``--set`` overrides, validate.

    Parameters
    ----------
    path : str or Path
        The YAML file; relative paths inside it are relative to its directory.
    overrides : sequence of str
        ``"key.path=value"`` strings; each value is parsed as YAML (``200``, ``null``, ``[a, b]``).

    Raises
    ------
    ConfigError
        Naming the file (or ``--set``) and the key path of every problem found.
    """
    path = Path(path)
    raw, origins = _apply_overrides(read_yaml_mapping(path), overrides, RunConfig)
    return from_dict(RunConfig, raw, base_dir=path.parent, source=str(path), origins=origins)


def config_from_dict(data: dict, *, base_dir: str | Path = ".", source: str = "config") -> RunConfig:
    """Validate a parsed run-config mapping; relative paths are resolved against ``base_dir``."""
    return from_dict(RunConfig, data, base_dir=Path(base_dir), source=source)


def read_yaml_mapping(path: Path, error: type[HoitrackError] = ConfigError, allow_empty: bool = True) -> dict:
    """Parse a YAML file whose top level is a mapping (an empty file is ``{}`` if ``allow_empty``).

    Every failure (unreadable, not UTF-8, not YAML, not a mapping) raises ``error`` naming the
    file; readers of other YAML files (calibrations, model specs) pass their own error class.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    try:
        data = yaml.safe_load(text)
    except (yaml.YAMLError, ValueError) as exc:  # ValueError: an integer of more than 4300 digits
        raise error(f"{path}: not valid YAML ({_one_line(str(exc))})") from None
    except RecursionError:  # PyYAML's composer recurses once per level: "[[[[..." thousands deep
        raise error(f"{path}: not valid YAML (nested too deeply)") from None
    if data is None and allow_empty:
        return {}
    if not isinstance(data, dict):
        raise error(f"{path}: expected a mapping of keys at the top level, got {_describe(data)}")
    return data


def config_to_dict(cfg: RunConfig) -> dict:
    """The resolved config as plain YAML-ready values (paths as strings, tuples as lists)."""
    return to_dict(cfg)


def config_to_yaml(cfg: RunConfig) -> str:
    """The resolved config as YAML text (what a results file stores); it loads back equal."""
    return yaml.safe_dump(config_to_dict(cfg), sort_keys=False, default_flow_style=False, width=1000)


# --------------------------------------------------------------------------------------------
# --set overrides
# --------------------------------------------------------------------------------------------


def apply_overrides(raw: dict, overrides: typing.Sequence[str], schema: type) -> dict:
    """Apply ``key.path=value`` overrides to a raw mapping, checking each path against ``schema``.

    Parameters
    ----------
    raw : dict
        Parsed YAML; not modified (a deep copy is returned).
    overrides : sequence of str
        ``"a.b=value"``; the value is parsed with ``yaml.safe_load``.
    schema : type
        The dataclass the mapping will be converted to.

    Returns
    -------
    dict
        The merged mapping.
    """
    return _apply_overrides(raw, overrides, schema)[0]


def _apply_overrides(raw: dict, overrides: typing.Sequence[str], schema: type) -> tuple[dict, dict[str, str]]:
    """The merged mapping, and key path -> ``"--set ..."`` for blaming errors on the override."""
    merged, origins = copy.deepcopy(raw), {}
    for text in overrides:
        keys, value = _parse_override(text)
        leaf = _schema_leaf(schema, keys, text)
        _set_path(merged, keys, _absolute_if_path(leaf, value), text)
        origins[".".join(keys)] = f"--set {excerpt(text)}"
    return merged, origins


def _parse_override(text: str) -> tuple[list[str], Any]:
    key, sep, value_text = text.partition("=")
    keys = key.strip().split(".")
    if not sep or not all(k.strip() for k in keys):
        raise ConfigError(f"--set {excerpt(text)}: expected KEY.PATH=VALUE, e.g. human.particles=200")
    try:
        value = yaml.safe_load(value_text)
    except (yaml.YAMLError, ValueError) as exc:  # ValueError: an integer of more than 4300 digits
        raise ConfigError(f"--set {excerpt(text)}: value is not valid YAML ({_one_line(str(exc))})") from None
    except RecursionError:  # as in read_yaml_mapping
        raise ConfigError(f"--set {excerpt(text)}: value is not valid YAML (nested too deeply)") from None
    return [k.strip() for k in keys], value


def _schema_leaf(schema: type, keys: list[str], text: str) -> Any:
    """The type annotation at ``keys`` in the dataclass tree; ConfigError for unknown paths."""
    hint: Any = schema
    for depth, key in enumerate(keys):
        where = ".".join(keys[: depth + 1])
        section = _dataclass_in(hint)
        if section is None:
            if _is_mapping_hint(hint):
                return Any
            raise ConfigError(f"--set {excerpt(text)}: '{excerpt('.'.join(keys[:depth]))}' is a value, not a section")
        hints = _field_hints(section)
        if key not in hints:
            raise ConfigError(f"--set {excerpt(text)}: unknown key '{excerpt(where)}'"
                              f"{_suggest(key, hints, '.'.join(keys[:depth]))}")
        hint = hints[key]
    return hint


def _set_path(data: dict, keys: list[str], value: Any, text: str) -> None:
    node = data
    for key in keys[:-1]:
        child = node.get(key)
        if child is None:
            child = node[key] = {}
        if not isinstance(child, dict):
            raise ConfigError(f"--set {excerpt(text)}: '{key}' is set to {_describe(child)} in the file, not a mapping")
        node = child
    node[keys[-1]] = value


def _absolute_if_path(hint: Any, value: Any) -> Any:
    """Command-line paths are relative to the current directory, not the config file."""
    if not isinstance(value, str) or not _admits(hint, Path) or value in _literal_values(hint):
        return value
    return str(Path(value).expanduser().absolute())


# --------------------------------------------------------------------------------------------
# The generic converter: nested dict -> dataclass tree, guided by type hints
# --------------------------------------------------------------------------------------------


class _Invalid:
    """Marker for a value that failed conversion (its error is already recorded)."""


_INVALID = _Invalid()


class _Conversion:
    """One conversion run: the base directory for paths and the errors collected so far."""

    def __init__(self, base_dir: Path | None):
        self.base_dir = base_dir
        self.errors: list[tuple[str, str]] = []  # (key path, message)

    def fail(self, where: str, message: str) -> _Invalid:
        self.errors.append((where, message))
        return _INVALID


def from_dict(
    cls: type,
    data: Any,
    *,
    base_dir: str | Path | None = None,
    source: str = "config",
    origins: typing.Mapping[str, str] | None = None,
):
    """Convert a nested mapping to an instance of the (frozen) dataclass ``cls``.

    Supported annotations: ``int``, ``float``, ``bool``, ``str``, ``Path``, ``None``, ``Any``,
    ``Literal[...]``, unions (``X | Y``, ``Optional[X]``), ``list[X]``, ``tuple[X, ...]``,
    ``tuple[X, Y]``, ``dict[str, X]`` and nested dataclasses. A dataclass's ``__post_init__``
    may raise ``ValueError("key: message")``; it is reported under that dataclass's key path.

    Parameters
    ----------
    cls : type
        A dataclass.
    data : mapping
        Parsed YAML.
    base_dir : str or Path, optional
        Relative ``Path`` values are resolved against it; None leaves them as written.
    source : str
        Prefix of every error message (usually the file name).
    origins : mapping of str to str, optional
        Key path -> prefix for errors at or below that path (``"--set human.particles=x"``).

    Raises
    ------
    ConfigError
        Listing every problem, each as ``source: key.path: message``.
    """
    value, errors = validate_dict(cls, data, base_dir=base_dir, source=source, origins=origins)
    if len(errors) == 1:
        raise ConfigError(errors[0])
    if errors:
        raise ConfigError(f"{len(errors)} problems:\n" + "\n".join(f"  {line}" for line in errors))
    return value


def validate_dict(
    cls: type,
    data: Any,
    *,
    base_dir: str | Path | None = None,
    source: str = "config",
    origins: typing.Mapping[str, str] | None = None,
) -> tuple[Any, list[str]]:
    """Like :func:`from_dict`, but return ``(instance or None, error lines)`` instead of raising."""
    run = _Conversion(None if base_dir is None else Path(base_dir))
    value = _convert(run, cls, data, "")
    lines = [_error_line(where, message, source, origins or {}) for where, message in run.errors]
    return (None, lines) if lines else (value, [])


def _error_line(where: str, message: str, source: str, origins: typing.Mapping[str, str]) -> str:
    """``source: key.path: message``, blaming the override that set the key if one did."""
    # __post_init__ messages start with their field ("particles: must be >= 1")
    field_name = re.match(r"^([A-Za-z_]\w*): ", message)
    full = _join(where, field_name.group(1)) if field_name else where
    full = re.sub(r"\[\d+\]", "", full)
    for path, label in reversed(list(origins.items())):
        if full == path or full.startswith(path + "."):
            source = label
            break
    else:  # a section's own check ("init: give only one of ...") that an override inside it took part in
        inside = [label for path, label in origins.items() if path.startswith(full + ".")] if full else []
        if inside:
            source = f"{source} (with {', '.join(inside)})"
    where, message = excerpt(where), excerpt(message, 4 * QUOTE_LIMIT)  # keys and values are the user's text
    return f"{source}: {where}: {message}" if where else f"{source}: {message}"


def _convert(run: _Conversion, hint: Any, value: Any, where: str) -> Any:
    if hint is Any:
        return value
    if dataclasses.is_dataclass(hint):
        return _convert_dataclass(run, hint, value, where)
    origin = typing.get_origin(hint)
    if origin in (Union, types.UnionType):
        return _convert_union(run, hint, value, where)
    if origin is Literal:
        if value in typing.get_args(hint) and not isinstance(value, bool):
            return value
        return run.fail(where, f"expected {_expected(hint)}, got {_describe(value)}")
    if origin in (list, tuple):
        return _convert_sequence(run, hint, value, where)
    if origin is dict or hint is dict:
        return _convert_mapping(run, hint, value, where)
    scalar = _SCALARS.get(hint)
    if scalar is None:
        raise TypeError(f"config schema: unsupported annotation {hint!r} at {where or 'top level'}")
    result = scalar(value, run.base_dir)
    if result is _INVALID:
        return run.fail(where, f"expected {_expected(hint)}, got {_describe(value)}")
    return result


def _convert_dataclass(run: _Conversion, cls: type, value: Any, where: str) -> Any:
    if not isinstance(value, dict):
        return run.fail(where, f"expected a mapping of {cls.__name__} keys, got {_describe(value)}")
    errors_before = len(run.errors)
    hints = _field_hints(cls)
    for key in value:
        if key not in hints:
            run.fail(_join(where, str(key)), f"unknown key{_suggest(str(key), hints)}")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in value:
            kwargs[f.name] = _convert(run, hints[f.name], value[f.name], _join(where, f.name))
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            run.fail(_join(where, f.name), "required key missing")
    if len(run.errors) > errors_before:
        return _INVALID
    try:
        return cls(**kwargs)
    except ValueError as exc:
        return run.fail(where, str(exc))


def _convert_union(run: _Conversion, hint: Any, value: Any, where: str) -> Any:
    options = typing.get_args(hint)
    if value is None:
        if type(None) in options:
            return None
        return run.fail(where, f"expected {_expected(hint)}, got null")
    options = [o for o in options if o is not type(None)]
    same_shape = [o for o in options if _container_kind(o) == _container_kind(value)]
    if len(same_shape) == 1 and _container_kind(value) is not None:
        return _convert(run, same_shape[0], value, where)  # its own, more precise, errors
    for option in options:
        trial = _Conversion(run.base_dir)
        result = _convert(trial, option, value, where)
        if not trial.errors:
            return result
    if len(options) == 1:
        return _convert(run, options[0], value, where)
    return run.fail(where, f"expected {_expected(hint)}, got {_describe(value)}")


def _convert_sequence(run: _Conversion, hint: Any, value: Any, where: str) -> Any:
    if not isinstance(value, (list, tuple)):
        return run.fail(where, f"expected {_expected(hint)}, got {_describe(value)}")
    args = typing.get_args(hint) or (Any, ...)
    if typing.get_origin(hint) is list:
        items = [_convert(run, args[0], v, f"{where}[{i}]") for i, v in enumerate(value)]
        return _INVALID if _INVALID in items else items
    if len(args) == 2 and args[1] is Ellipsis:
        item_hints = [args[0]] * len(value)
    elif len(value) != len(args):
        return run.fail(where, f"expected {_expected(hint)}, got {len(value)} values")
    else:
        item_hints = list(args)
    items = [_convert(run, h, v, f"{where}[{i}]") for i, (h, v) in enumerate(zip(item_hints, value))]
    return _INVALID if _INVALID in items else tuple(items)


def _convert_mapping(run: _Conversion, hint: Any, value: Any, where: str) -> Any:
    if not isinstance(value, dict):
        return run.fail(where, f"expected a mapping, got {_describe(value)}")
    key_hint, value_hint = typing.get_args(hint) or (Any, Any)
    out = {}
    for key, item in value.items():
        inner = _join(where, str(key))
        if key_hint is str and not isinstance(key, str):
            run.fail(inner, f"keys must be strings, got {_describe(key)}")
            continue
        out[key] = _convert(run, value_hint, item, inner)
    return _INVALID if _INVALID in out.values() else out


# Scalar converters return the converted value or _INVALID.

# PyYAML follows YAML 1.1, where ``1e3`` (no dot) is a string; accept it for float fields.
_SCIENTIFIC = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$")


def _to_int(value: Any, base_dir: Path | None) -> Any:
    return value if isinstance(value, int) and not isinstance(value, bool) else _INVALID


def _to_float(value: Any, base_dir: Path | None) -> Any:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        try:
            return float(value)
        except OverflowError:  # an integer beyond float64 (10**400): "expected a number"
            return _INVALID
    if isinstance(value, str) and _SCIENTIFIC.match(value.strip()):
        return float(value)
    return _INVALID


def _to_bool(value: Any, base_dir: Path | None) -> Any:
    return value if isinstance(value, bool) else _INVALID


def _to_str(value: Any, base_dir: Path | None) -> Any:
    return value if isinstance(value, str) else _INVALID


def _to_path(value: Any, base_dir: Path | None) -> Any:
    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    if not isinstance(value, str) or not value.strip():
        return _INVALID
    path = Path(value).expanduser()
    if base_dir is not None and not path.is_absolute():
        path = base_dir / path
    return Path(os.path.normpath(path.absolute())) if base_dir is not None else path


def _to_none(value: Any, base_dir: Path | None) -> Any:
    return None if value is None else _INVALID


_SCALARS = {int: _to_int, float: _to_float, bool: _to_bool, str: _to_str, Path: _to_path, type(None): _to_none}


# --------------------------------------------------------------------------------------------
# Back to plain data
# --------------------------------------------------------------------------------------------


def to_dict(obj: Any) -> Any:
    """A dataclass tree as plain YAML/JSON-ready values: dicts, lists, str, numbers, None."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): to_dict(v) for k, v in obj.items()}
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj


# --------------------------------------------------------------------------------------------
# Type-hint helpers and messages
# --------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def _field_hints(cls: type) -> dict[str, Any]:
    """Resolved annotations of a dataclass's fields (``from __future__`` strings evaluated)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _container_kind(hint_or_value: Any) -> str | None:
    """'sequence' or 'mapping' for a container annotation or value; None for scalars."""
    x = hint_or_value
    if isinstance(x, (list, tuple)) or typing.get_origin(x) in (list, tuple):
        return "sequence"
    if isinstance(x, dict) or x is dict or typing.get_origin(x) is dict or dataclasses.is_dataclass(x):
        return "mapping"
    return None


def _dataclass_in(hint: Any) -> type | None:
    """The dataclass ``hint`` is, or the one in its union; None if there is none."""
    if dataclasses.is_dataclass(hint):
        return hint
    if typing.get_origin(hint) in (Union, types.UnionType):
        for option in typing.get_args(hint):
            if dataclasses.is_dataclass(option):
                return option
    return None


def _is_mapping_hint(hint: Any) -> bool:
    options = typing.get_args(hint) if typing.get_origin(hint) in (Union, types.UnionType) else (hint,)
    return any(o is dict or typing.get_origin(o) is dict or o is Any for o in options)


def _admits(hint: Any, target: type) -> bool:
    if hint is target:
        return True
    return typing.get_origin(hint) in (Union, types.UnionType) and target in typing.get_args(hint)


def _literal_values(hint: Any) -> tuple:
    options = typing.get_args(hint) if typing.get_origin(hint) in (Union, types.UnionType) else (hint,)
    return tuple(v for o in options if typing.get_origin(o) is Literal for v in typing.get_args(o))


_NAMES = {
    int: "an integer",
    float: "a number",
    bool: "true or false",
    str: "a string",
    Path: "a path",
    type(None): "null",
}


def _expected(hint: Any) -> str:
    """Human description of an annotation: 'an integer', "'auto' or a list of strings"."""
    if hint in _NAMES:
        return _NAMES[hint]
    if dataclasses.is_dataclass(hint):
        return "a mapping"
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (Union, types.UnionType):
        return " or ".join(_expected(a) for a in args)
    if origin is Literal:
        return " or ".join(repr(a) for a in args)
    if origin in (list, tuple):
        if origin is tuple and args and args[-1] is not Ellipsis:
            return f"a list of {len(args)} values"
        item = _expected(args[0]) if args else "values"
        return f"a list of {_plural(item)}"
    return "a mapping" if origin is dict else repr(hint)


def _plural(item: str) -> str:
    for article in ("an ", "a "):
        if item.startswith(article):
            return item[len(article):] + "s"
    return item


def _describe(value: Any) -> str:
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 256:
        return f"an integer of {value.bit_length()} bits"  # str() of a huge int is slow, or refused
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, (list, tuple)):
        return "a list"
    return excerpt(repr(value))


def _suggest(key: str, known: typing.Iterable[str], prefix: str = "") -> str:
    close = difflib.get_close_matches(key, list(known), n=1, cutoff=0.6)
    if close:
        return f" (did you mean '{_join(prefix, close[0])}'?)"
    return f" (known keys: {', '.join(known)})"


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _one_line(text: str) -> str:
    return excerpt(" ".join(text.split()))


def excerpt(text: str, limit: int = QUOTE_LIMIT) -> str:
    """``text`` as an error message may quote it: whole up to ``limit`` characters, else its
    start, ``...`` and its length.

    Every message that quotes what the user gave (a value, a YAML snippet, a ``--set``
    argument, a file's contents) goes through here: a 50 MB file given as a config must not
    come back whole on stderr.
    """
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text)} characters)"
