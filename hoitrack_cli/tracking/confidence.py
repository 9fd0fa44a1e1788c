"""Per-frame confidence of the human track and the decision that the body is lost (issue 16, item 6).

Four indicators of one frame's estimate, each compared with a threshold (:class:`LossThresholds`):

- **fit**: the mean over the *tracking* views of ``1 - IoU`` of the estimate (Eq. 3 of the
  estimate, the stick rendered with the body as the tracker renders it). Lost above
  ``fit_max``, or above ``fit_ratio`` times the *reference fit*: the median fit of the last
  ``window`` frames judged good (the first frame's fit to begin with). The relative test is the
  one that sees a loss on noisy masks, where a well tracked body already scores 0.3; the
  absolute one bounds what counts as good at all.
- **view spread**: the largest minus the smallest ``1 - IoU`` over the tracking views (NaN with
  one view: no test). A body that fits some views and not others -- a limb beside the person
  in the views that see it from the side -- is lost in depth even when the mean looks fair.
- **ESS fraction**: the effective sample size of the last annealing layer over the particle
  count. With the default survival-rate schedule (:mod:`hoitrack_cli.tracking.apf`) it is the
  survival target (0.5) by construction, so it only falls when the errors are tied or
  degenerate (beta at its cap, all weights on a few particles); lost below ``ess_min``.
- **joint speed**: the largest speed of a joint between the previous frame's estimate and this
  one, mm/s (NaN on the first frame and after a recovery: no test). A person's joints move at a
  few m/s (a punching fist under 10), but a tracked estimate jitters: on walk_stick (30 fps, 4
  views, 40 well tracked frames) its fastest joint reached 8.7 m/s. The default, 15 m/s (half a
  metre in a frame at 30 fps), is a jump that only a captured or re-seeded estimate makes.

Each indicator gives a *ratio* to its threshold, oriented so that 1 is the threshold and
larger is worse (fit / fit_max, fit / (fit_ratio * reference), spread / spread_max,
ess_min / ess_fraction, speed / speed_max); the frame's **confidence** is
``clip(1 - max(ratios), 0, 1)``: the margin to the nearest threshold, 0 when the body is judged
lost. NaN ratios (an indicator that does not apply) are skipped.

Conventions: world millimetres, seconds. Shapes: C tracking views, J joints. Pure numpy: no file
I/O; the detector's state is a few arrays, saved with the filters' (:meth:`LossDetector.state`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

TERM_NAMES = ("fit", "view_spread", "ess_fraction", "joint_speed_mm_s")
"""The columns of :attr:`FrameConfidence.terms` (and of the results' ``/human/confidence_terms``)."""

REASONS = ("fit", "fit_ratio", "view_spread", "ess_fraction", "joint_speed")
"""The names of the ratios, in :attr:`FrameConfidence.ratios` order."""


@dataclass(frozen=True)
class LossThresholds:
    """Where each loss indicator says "lost" (see the module docstring).

    Attributes
    ----------
    fit_max : float
        Largest mean ``1 - IoU`` over the tracking views of a body still tracked.
    fit_ratio : float
        Largest fit as a multiple of the reference fit (median of the last ``window`` good frames).
    spread_max : float
        Largest difference of ``1 - IoU`` between two tracking views.
    ess_min : float
        Smallest ESS / particles.
    speed_max_mm_s : float
        Largest joint speed, mm/s.
    window : int
        Good frames the reference fit is the median of.
    """

    fit_max: float = 0.6
    fit_ratio: float = 1.8
    spread_max: float = 0.4
    ess_min: float = 0.05
    speed_max_mm_s: float = 15000.0
    window: int = 10

    def __post_init__(self) -> None:
        for name in ("fit_max", "fit_ratio", "spread_max", "speed_max_mm_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        if not 0 <= self.ess_min < 1:
            raise ValueError(f"ess_min: must be in [0, 1), got {self.ess_min}")
        if self.window < 1:
            raise ValueError(f"window: must be >= 1, got {self.window}")


@dataclass(frozen=True)
class FrameConfidence:
    """One frame's indicators and the decision.

    Attributes
    ----------
    terms : ndarray of shape (4,)
        fit, view spread, ESS fraction, joint speed (mm/s): :data:`TERM_NAMES`; NaN where one
        does not apply.
    ratios : ndarray of shape (5,)
        Each test's value over its threshold (:data:`REASONS`); > 1 fails it; NaN: no test.
    confidence : float
        ``clip(1 - max(ratios), 0, 1)``.
    lost : bool
        Some ratio exceeds 1.
    """

    terms: np.ndarray
    ratios: np.ndarray
    confidence: float
    lost: bool

    @property
    def reasons(self) -> tuple[str, ...]:
        """The tests that failed (names of :data:`REASONS`)."""
        return tuple(name for name, r in zip(REASONS, self.ratios) if r > 1)


def view_spread(view_fits: np.ndarray) -> float:
    """Largest minus smallest of the tracking views' ``1 - IoU`` (C,); NaN for fewer than two."""
    fits = np.asarray(view_fits, dtype=np.float64)
    fits = fits[np.isfinite(fits)]
    return float(fits.max() - fits.min()) if fits.size >= 2 else float("nan")


def max_joint_speed(joints: np.ndarray, previous: np.ndarray | None, fps: float) -> float:
    """Largest joint speed between two frames' joint positions (J, 3), mm/s; NaN without a previous."""
    if previous is None or not np.isfinite(previous).all():
        return float("nan")
    step = np.linalg.norm(np.asarray(joints, dtype=np.float64) - previous, axis=-1)
    return float(step.max() * fps)


def assess(view_fits: np.ndarray, ess_fraction: float, speed_mm_s: float, reference_fit: float,
           thresholds: LossThresholds) -> FrameConfidence:
    """The confidence and decision of one frame from its indicators.

    Parameters
    ----------
    view_fits : ndarray of shape (C,)
        ``1 - IoU`` of the estimate in each tracking view.
    ess_fraction : float
        ESS / particles of the last annealing layer.
    speed_mm_s : float
        :func:`max_joint_speed` (NaN: no test).
    reference_fit : float
        The median fit of recent good frames (NaN: no relative test).
    thresholds : LossThresholds
    """
    fits = np.asarray(view_fits, dtype=np.float64)
    if fits.ndim != 1 or not fits.size:
        raise ValueError(f"view_fits: expected shape (C,) with C >= 1, got {fits.shape}")
    fit = float(np.mean(fits))
    spread = view_spread(fits)
    terms = np.array([fit, spread, ess_fraction, speed_mm_s], dtype=np.float64)
    ess = terms[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = np.array([
            fit / thresholds.fit_max,
            fit / (thresholds.fit_ratio * reference_fit) if reference_fit > 0 else np.nan,
            spread / thresholds.spread_max,
            np.float64(thresholds.ess_min) / ess if thresholds.ess_min > 0 else np.nan,
            terms[3] / thresholds.speed_max_mm_s,
        ])
    known = ratios[~np.isnan(ratios)]
    worst = float(known.max()) if known.size else 0.0
    return FrameConfidence(terms=terms, ratios=ratios, confidence=float(np.clip(1.0 - worst, 0.0, 1.0)),
                           lost=bool(worst > 1.0))


class LossDetector:
    """The per-frame test of one run, with the memory it needs: the good frames' fits (the
    reference), the previous frame's joints (the speed), the last good pose (where a
    re-initialisation starts) and when the next re-initialisation may be tried.

    Parameters
    ----------
    thresholds : LossThresholds
    fps : float
        The capture's frame rate (joint speeds in mm/s).
    """

    def __init__(self, thresholds: LossThresholds, fps: float) -> None:
        if not fps > 0:
            raise ValueError(f"fps: must be > 0, got {fps}")
        self.thresholds = thresholds
        self.fps = float(fps)
        self.good_fits = np.full(thresholds.window, np.nan)
        self.previous_joints: np.ndarray | None = None
        self.last_good_pose: np.ndarray | None = None
        self.last_good_contact = np.full(2, np.nan)
        self.frames = 0
        self.next_try = 0

    @property
    def reference_fit(self) -> float:
        """The median fit of the last good frames; NaN before the first."""
        fits = self.good_fits[np.isfinite(self.good_fits)]
        return float(np.median(fits)) if fits.size else float("nan")

    @property
    def may_retry(self) -> bool:
        """A re-initialisation may be tried at this frame (:meth:`hold_off`)."""
        return self.frames >= self.next_try

    def assess(self, view_fits: np.ndarray, ess_fraction: float, joints: np.ndarray | None) -> FrameConfidence:
        """This frame's confidence (:func:`assess`); ``joints`` (J, 3), None: no speed test (a
        pose jumped to on purpose). The memory is not changed (:meth:`accept`)."""
        speed = float("nan") if joints is None else max_joint_speed(joints, self.previous_joints, self.fps)
        return assess(view_fits, ess_fraction, speed, self.reference_fit, self.thresholds)

    def accept(self, joints: np.ndarray, pose: np.ndarray, fit: float | None,
               contact: np.ndarray | None = None) -> None:
        """The frame's final estimate: its joints (J, 3) become the previous ones; when it was
        judged good (``fit`` given, else None) its fit joins the reference and its pose (D,) and
        contact state (2,; NaN = free hand; None: none) become the last good ones."""
        self.frames += 1
        self.previous_joints = np.array(joints, dtype=np.float64)
        if fit is not None and np.isfinite(fit):
            self.good_fits = np.roll(self.good_fits, -1)
            self.good_fits[-1] = fit
            self.last_good_pose = np.array(pose, dtype=np.float64)
            self.last_good_contact = np.full(2, np.nan) if contact is None else np.array(contact, dtype=np.float64)

    def hold_off(self, frames: int) -> None:
        """After a failed re-initialisation (called after :meth:`accept`): the next may be tried
        ``frames`` frames later (1: the next frame)."""
        self.next_try = self.frames + int(frames) - 1

    def state(self) -> dict[str, np.ndarray]:
        """The memory as arrays, to resume a run exactly (:meth:`restore`)."""
        def array(value, shape):
            return np.full(shape, np.nan) if value is None else np.array(value, dtype=np.float64)

        return {"good_fits": self.good_fits.copy(), "previous_joints": array(self.previous_joints, (0, 3)),
                "last_good_pose": array(self.last_good_pose, (0,)), "last_good_contact": self.last_good_contact.copy(),
                "counters": np.array([self.frames, self.next_try], dtype=np.int64)}

    def restore(self, state: dict[str, np.ndarray]) -> None:
        """Load a :meth:`state`; ValueError if it does not fit."""
        fits = np.asarray(state["good_fits"], dtype=np.float64)
        if fits.shape != self.good_fits.shape:
            raise ValueError(f"good_fits: expected shape {self.good_fits.shape}, got {fits.shape}")
        counters = np.asarray(state["counters"])
        if counters.shape != (2,):
            raise ValueError(f"counters: expected shape (2,), got {counters.shape}")
        joints = np.asarray(state["previous_joints"], dtype=np.float64)
        pose = np.asarray(state["last_good_pose"], dtype=np.float64)
        self.good_fits = fits.copy()
        self.previous_joints = joints.copy() if joints.size else None
        self.last_good_pose = pose.copy() if pose.size else None
        self.last_good_contact = np.array(state["last_good_contact"], dtype=np.float64).reshape(2)
        self.frames, self.next_try = int(counters[0]), int(counters[1])


def ratios_names(ratios: Sequence[float]) -> str:
    """``fit 1.30, view_spread 0.40`` for a log line."""
    return ", ".join(f"{n} {r:.2f}" for n, r in zip(REASONS, ratios) if np.isfinite(r))


__all__ = ["FrameConfidence", "LossDetector", "LossThresholds", "REASONS", "TERM_NAMES", "assess",
           "max_joint_speed", "ratios_names", "view_spread"]
