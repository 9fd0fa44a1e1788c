"""Bounded damped least squares (Levenberg-Marquardt) over a subset of a parameter vector.

Shared by the inverse kinematics of :mod:`hoitrack_cli.synth.scenarios` (a hand reaching the stick), the
pose fit of :mod:`hoitrack_cli.init.poses` (a body fitted to 3D joints) and the silhouette refinement of
:mod:`hoitrack_cli.tracking.refine` (the annealed body estimate on the chamfer term). Pure numpy.

The residual function is *batched*: it maps parameter vectors of shape (P, D) to residual vectors
of shape (P, R), so the forward-difference Jacobian costs one call on ``N + 1`` vectors (N free
parameters), which batched forward kinematics evaluates at once. Bounds are enforced by clipping
each trial step into them (a projected step), leaving out the parameters held on a bound (an
active set); a step is kept only if it lowers the sum of squared residuals.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

# Forward-difference step for the Jacobian, in the parameters' own units (rad or mm).
JACOBIAN_STEP = 1e-5


@dataclass(frozen=True)
class LMResult:
    """The outcome of :func:`levenberg_marquardt`.

    Attributes
    ----------
    x : ndarray of shape (D,)
        The best parameter vector found.
    cost : float
        Its sum of squared residuals.
    iterations : int
        Jacobian evaluations made (accepted and rejected steps).
    """

    x: np.ndarray
    cost: float
    iterations: int


def levenberg_marquardt(
    residuals: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    free: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    iterations: int,
    ftol: float = 0.0,
    active_set: bool = True,
    step: float | np.ndarray = JACOBIAN_STEP,
) -> LMResult:
    """Minimise ``sum(residuals(x)**2)`` over ``x[free]`` with ``lower <= x <= upper``.

    Marquardt's diagonal scaling (``J^T J + lambda diag(J^T J)``), damping divided by 3 on an
    accepted step (down to 1e-7) and multiplied by 4 on a rejected one; it stops after
    ``iterations`` Jacobians, on an accepted step shorter than 1e-8 or (``ftol > 0``) one that lowers
    the cost by less than the fraction ``ftol``, or when the damping exceeds 1e8 (no step lowers
    the cost).

    Parameters
    ----------
    residuals : callable
        ndarray of shape (P, D) -> ndarray of shape (P, R).
    x0 : ndarray of shape (D,)
        The start; the parameters not in ``free`` keep their values.
    free : ndarray of int, shape (N,)
        Indices of the parameters to optimise.
    lower, upper : ndarray of shape (D,)
        Bounds (``-inf``/``inf`` where unbounded); each trial is clipped into them (``x0`` is not).
    iterations : int
        The most Jacobians to evaluate.
    ftol : float
        Relative cost decrease below which an accepted step ends the search (0: never).
    active_set : bool
        Leave out of each step the parameters that sit on a bound the gradient pushes them
        against. Without this (the plain clipped step) a parameter held on its limit keeps
        spoiling the step of the others, and the search crawls along the bound.
    step : float or ndarray of shape (D,)
        The forward-difference step of each parameter, in its own units (default
        :data:`JACOBIAN_STEP`). Residuals read from a pixel grid (a distance map) want a step of
        a fraction of a pixel's worth, not round-off's.

    Returns
    -------
    LMResult
    """
    damping = 1e-2
    eps = step if np.ndim(step) == 0 else np.asarray(step, dtype=np.float64)[free]
    x = x0
    current = residuals(x[None])[0]
    done = 0
    for _ in range(iterations):
        done += 1
        probes = np.repeat(x[None], len(free), axis=0)
        probes[np.arange(len(free)), free] += eps
        jac = (residuals(probes) - current).T / eps  # (R, N)
        if active_set:
            gradient = jac.T @ current
            held = ((x[free] <= lower[free]) & (gradient > 0)) | ((x[free] >= upper[free]) & (gradient < 0))
            jac = jac * ~held  # a zero column: no step for that parameter
        jtj = jac.T @ jac
        step = np.linalg.solve(jtj + damping * np.diag(np.diag(jtj) + 1e-9), -jac.T @ current)
        trial = x.copy()
        trial[free] += step
        trial = np.clip(trial, lower, upper)
        trial_res = residuals(trial[None])[0]
        old_cost, new_cost = current @ current, trial_res @ trial_res
        if new_cost < old_cost:
            x, current = trial, trial_res
            damping = max(damping / 3.0, 1e-7)
            if np.linalg.norm(step) < 1e-8 or old_cost - new_cost < ftol * old_cost:
                break
        else:
            damping *= 4.0
            if damping > 1e8:
                break
    return LMResult(x=x, cost=float(current @ current), iterations=done)
