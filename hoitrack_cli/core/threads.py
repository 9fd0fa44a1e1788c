"""The numba/OpenMP threading defaults of the ``hoitrack`` command, set before numba starts its threads.

Why: the likelihood kernel is a numba ``prange`` over particles, started ~20 times a frame. With
OpenMP's default wait policy an idle worker spins for a while after each parallel region; on a
machine whose other cores are busy (a shared cloud VM, other jobs) the spinning worker is
descheduled and the next region waits for it to get a core back. Measured on a 2-core VM at a
load average of 8 (the README's Speed section), a trivial ``prange`` called after 200 µs of
Python cost a median 23.8 ms a call on 2 threads with the default policy, 14 µs with
``OMP_WAIT_POLICY=passive``, 2.2 µs on one thread; the whole pipeline on 2 threads ran at 0.54-0.56
of one thread's speed with the default, 0.88-1.10 passive. A passive worker sleeps on a futex
and is woken per region: ~10-20 µs a region, little against the kernel's milliseconds a call,
and no core burnt while Python runs between regions.

The policy (:func:`thread_environment`), applied only to variables the user has not set:

- ``OMP_WAIT_POLICY=PASSIVE``: read by the OpenMP runtime (GNU's or Intel's) when it loads, i.e.
  at numba's first parallel call with the ``omp`` layer; the other layers ignore it.
- ``OPENBLAS_NUM_THREADS=1`` and ``MKL_NUM_THREADS=1``: NumPy's BLAS on one thread, read when
  NumPy loads (the CLI applies the policy before it imports NumPy). hoitrack's matrices are
  small (the largest, the 8-view refinement's Jacobian, is 2304 x 40), its parallel work is
  numba's kernel and the next frame's object filter (``pipeline._FramesAhead``), and OpenBLAS's
  own threads spin after each call like OpenMP's: measured on the 2-core VM (2026-12-18), one
  Levenberg-Marquardt step's ``J^T J`` and solve took a median 8.4 ms with OpenBLAS's default two
  threads and 1.8 ms on one, and the 8-view ``walk_stick_rig.yaml`` ran at 1.4 frames/s against
  3.4-4.4 with one BLAS thread, alternating runs at a load average of 2.3-2.8.

The threading layer and the thread count stay numba's (``NUMBA_THREADING_LAYER``,
``NUMBA_NUM_THREADS``, ``hoitrack track --threads``): a user's setting always wins.

Layer 1 (core): imports nothing else of hoitrack_cli, and not numba.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, MutableMapping

# The defaults, applied where the environment does not name the variable.
THREAD_DEFAULTS: tuple[tuple[str, str], ...] = (
    ("OMP_WAIT_POLICY", "PASSIVE"),
    ("OPENBLAS_NUM_THREADS", "1"),
    ("MKL_NUM_THREADS", "1"),
)


def thread_environment(environ: Mapping[str, str]) -> dict[str, str]:
    """The variables to add to ``environ`` for the default threading policy.

    Only variables absent from ``environ`` are returned (an empty value counts as set: the
    user's choice); the caller applies them before numba's first parallel call.

    Parameters
    ----------
    environ : mapping of str to str
        The process environment (``os.environ``).

    Returns
    -------
    dict of str to str
    """
    return {name: value for name, value in THREAD_DEFAULTS if name not in environ}


def apply_thread_policy(environ: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """Set :func:`thread_environment`'s defaults in ``environ`` (default ``os.environ``).

    Call before NumPy is imported and numba's first parallel call (the CLI does at start-up); child processes
    (``hoitrack batch``'s spawned workers) inherit the variables. Returns what was set.
    """
    environ = os.environ if environ is None else environ
    added = thread_environment(environ)
    environ.update(added)
    return added
