"""The command's threading policy (hoitrack_cli/core/threads.py): passive OpenMP workers and a
one-thread BLAS by default, the user's environment kept, in effect before numba's first parallel
region and before NumPy loads its BLAS."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from hoitrack_cli.core.threads import apply_thread_policy, thread_environment


BLAS_ONE = {"OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def test_default_is_a_passive_wait_policy_and_one_blas_thread():
    assert thread_environment({}) == {"OMP_WAIT_POLICY": "PASSIVE", **BLAS_ONE}


@pytest.mark.parametrize("value", ["active", "PASSIVE", ""])
def test_the_users_wait_policy_is_kept(value):
    assert thread_environment({"OMP_WAIT_POLICY": value}) == BLAS_ONE
    environ = {"OMP_WAIT_POLICY": value, "NUMBA_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "4", "MKL_NUM_THREADS": ""}
    before = dict(environ)
    assert apply_thread_policy(environ) == {}
    assert environ == before


def test_numba_settings_are_never_touched():
    environ = {"NUMBA_THREADING_LAYER": "workqueue", "NUMBA_NUM_THREADS": "3"}
    assert apply_thread_policy(environ) == {"OMP_WAIT_POLICY": "PASSIVE", **BLAS_ONE}
    assert environ == {"NUMBA_THREADING_LAYER": "workqueue", "NUMBA_NUM_THREADS": "3", "OMP_WAIT_POLICY": "PASSIVE",
                       **BLAS_ONE}


# NumPy's OpenBLAS (the scipy-openblas of the PyPI wheels) asked for its thread count after the
# CLI's entry module and then NumPy were imported, as `hoitrack` imports them.
_BLAS_SCRIPT = textwrap.dedent("""
    import ctypes, glob, os, sys
    import hoitrack_cli.cli.app
    import numpy
    libs = glob.glob(os.path.join(os.path.dirname(numpy.__file__) + ".libs", "libscipy_openblas*.so*"))
    if not libs:
        sys.exit(3)
    blas = ctypes.CDLL(libs[0])
    for name in ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads"):
        if hasattr(blas, name):
            print(getattr(blas, name)())
            sys.exit(0)
    sys.exit(3)
""")


def test_the_cli_runs_numpys_openblas_on_one_thread():
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                                           "OMP_NUM_THREADS")}
    done = subprocess.run([sys.executable, "-c", _BLAS_SCRIPT], env=env, capture_output=True, text=True, timeout=300,
                          check=False)
    if done.returncode == 3:
        pytest.skip("this NumPy has no scipy-openblas library to ask (another BLAS build)")
    assert done.returncode == 0, done.stderr
    assert int(done.stdout) == 1


# A parallel region after importing the CLI's entry module, as `hoitrack track` runs one.
# GNU OpenMP prints its settings at start-up with OMP_DISPLAY_ENV=verbose: a passive policy
# shows as a zero spin count (the default spins 300000 times after each region).
_SCRIPT = textwrap.dedent("""
    import numpy as np
    import hoitrack_cli.cli.app
    from numba import njit, prange

    @njit(parallel=True)
    def bump(a):
        for i in prange(a.shape[0]):
            a[i] += 1.0

    bump(np.zeros(8))
""")


def _openmp_settings(extra: dict[str, str]) -> str:
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    env.update({"NUMBA_THREADING_LAYER": "omp", "OMP_DISPLAY_ENV": "verbose", **extra})
    done = subprocess.run([sys.executable, "-c", _SCRIPT], env=env, capture_output=True, text=True, timeout=300,
                          check=False)
    if done.returncode != 0 or "GOMP_SPINCOUNT" not in done.stderr:
        pytest.skip(f"numba's omp layer with GNU OpenMP is not available here: {done.stderr[-300:]}")
    return done.stderr


def test_the_cli_starts_openmp_with_passive_workers():
    settings = _openmp_settings({})
    assert "GOMP_SPINCOUNT = '0'" in settings
    assert "OMP_WAIT_POLICY = 'PASSIVE'" in settings


def test_the_cli_keeps_an_explicit_active_policy():
    settings = _openmp_settings({"OMP_WAIT_POLICY": "ACTIVE"})
    assert "OMP_WAIT_POLICY = 'ACTIVE'" in settings
    assert "GOMP_SPINCOUNT = '0'" not in settings
