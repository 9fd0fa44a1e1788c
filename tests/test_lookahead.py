"""The next frame's object filter on a worker thread (``pipeline._FramesAhead``, issue 17).

What must hold: the rows and checkpoints are byte-for-byte those of a run frame after frame; the
worker only ever prepares the frame after the last one handed over; an error of frame t+1 is
raised when frame t+1 is reached, after frame t's row is written; an interrupted run keeps its
rows and resumes exactly.
"""

from __future__ import annotations

import shutil
import threading
from pathlib import Path

import numba
import pytest
import yaml
from helpers import interrupt_after, results_datasets

from hoitrack_cli import pipeline
from hoitrack_cli.core.errors import CaptureReadError
from hoitrack_cli.io.config import load_config
from hoitrack_cli.io.results import read_results
from hoitrack_cli.pipeline import plan_run, run_plan

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_data"


@pytest.fixture
def two_threads():
    """numba's thread count is thread-local and other tests set it: two here, where there are two."""
    before = numba.get_num_threads()
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    yield numba.get_num_threads()
    numba.set_num_threads(before)


def _config(tmp_path: Path, capture: Path, n_frames: int = 5, name: str = "run", **changes) -> Path:
    data = {
        "capture": str(capture),
        "views": {"human": "cam0"},
        "frames": {"start": 0, "stop": n_frames},
        "object": {"particles": 60, "layers": 3},
        "human": {"particles": 30, "layers": 3},
        "output": str(tmp_path / f"{name}.h5"),
        "compare": True,
        "seed": 5,
        **changes,
    }
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _threads_preparing(monkeypatch) -> list[tuple[int, str]]:
    """Record (frame, thread name) of every ``_Session.prepare`` call."""
    calls: list[tuple[int, str]] = []
    original = pipeline._Session.prepare

    def prepare(self, frame):
        calls.append((frame, threading.current_thread().name))
        return original(self, frame)

    monkeypatch.setattr(pipeline._Session, "prepare", prepare)
    return calls


def _worker_expected() -> None:
    if not pipeline._overlap_is_safe():
        pytest.skip(f"the worker does not start here: numba has {numba.get_num_threads()} thread(s), "
                    f"layer {numba.threading_layer()} (it needs 2+ threads and omp or tbb)")


def test_rows_and_checkpoints_equal_a_run_frame_after_frame(tmp_path, monkeypatch, two_threads):
    sequential = plan_run(load_config(_config(tmp_path, SAMPLE / "grasp", name="sequential")))
    run_plan(sequential, lookahead=False)
    calls = _threads_preparing(monkeypatch)
    ahead = plan_run(load_config(_config(tmp_path, SAMPLE / "grasp", name="ahead")))
    run_plan(ahead)
    _worker_expected()
    # frame 0 on the caller's thread (numba's layer is known after it), frames 1-4 on the worker
    assert [frame for frame, _ in calls] == [0, 1, 2, 3, 4]
    assert calls[0][1] == threading.main_thread().name
    assert all(name.startswith("hoitrack-ahead") for _, name in calls[1:])
    a = results_datasets(tmp_path / "sequential.h5", checkpoint=True)
    b = results_datasets(tmp_path / "ahead.h5", checkpoint=True)
    assert set(a) == set(b) and any(name.startswith("checkpoint") for name in a)
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), name


def test_the_worker_makes_the_refinements_chamfer_maps_and_the_filter_uses_them(tmp_path, monkeypatch,
                                                                                 two_threads):
    # Two human views with refinement: the chamfer maps come with the frame's inputs (made on
    # the worker from frame 1), the human filter makes none of its own, and the rows are those
    # of a run frame after frame.
    from hoitrack_cli.tracking import tracker

    changes = {"views": {"human": ["cam0", "cam2"]}, "compare": False,
               "human": {"particles": 30, "layers": 3, "refine": {"steps": 2}}}
    run_plan(plan_run(load_config(_config(tmp_path, SAMPLE / "walk_stick", 4, "sequential", **changes))),
             lookahead=False)
    made_by: list[str] = []
    original = pipeline.chamfer_views

    def chamfer_views(observed, *args):
        made_by.append(threading.current_thread().name)
        return original(observed, *args)

    monkeypatch.setattr(pipeline, "chamfer_views", chamfer_views)
    monkeypatch.setattr(tracker, "chamfer_views", lambda *a: pytest.fail("the filter made its own chamfer maps"))
    run_plan(plan_run(load_config(_config(tmp_path, SAMPLE / "walk_stick", 4, "ahead", **changes))))
    _worker_expected()
    assert len(made_by) == 4 and all(name.startswith("hoitrack-ahead") for name in made_by[1:])
    a = results_datasets(tmp_path / "sequential.h5", checkpoint=True)
    b = results_datasets(tmp_path / "ahead.h5", checkpoint=True)
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), name


def test_a_frame_that_fails_to_decode_stops_the_run_after_the_rows_before_it(tmp_path, two_threads):
    capture = tmp_path / "grasp"
    shutil.copytree(SAMPLE / "grasp", capture)
    damaged = capture / "cam3" / "object" / "000003.png"
    data = bytearray(damaged.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 8] = b"\xff" * 8  # inside: passes the plan's header checks
    damaged.write_bytes(bytes(data))
    plan = plan_run(load_config(_config(tmp_path, capture)))
    seen = []
    with pytest.raises(CaptureReadError, match=rf"{damaged}: view cam3, object frame 3"):
        run_plan(plan, progress=lambda step: seen.append(step.frame))
    # the worker read frame 3 while frame 2 was tracked; the error waited for frame 3's turn
    assert seen == [0, 1, 2]
    partial = read_results(tmp_path / "run.h5", allow_incomplete=True)
    assert not partial.complete and partial.frames.tolist() == [0, 1, 2]


def test_an_interrupted_run_resumes_to_the_same_file(tmp_path, two_threads):
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    whole.mkdir(), cut.mkdir()
    run_plan(plan_run(load_config(_config(whole, SAMPLE / "walk_stick"))))

    with pytest.raises(KeyboardInterrupt):
        run_plan(plan_run(load_config(_config(cut, SAMPLE / "walk_stick"))), progress=interrupt_after(2))
    assert read_results(cut / "run.h5", allow_incomplete=True).frames.tolist() == [0, 1]
    assert not [t for t in threading.enumerate() if t.name.startswith("hoitrack-ahead")]  # the worker stopped
    run_plan(plan_run(load_config(_config(cut, SAMPLE / "walk_stick"))), resume=True)
    a = results_datasets(whole / "run.h5", checkpoint=True)
    b = results_datasets(cut / "run.h5", checkpoint=True)
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), name


# --- _FramesAhead on its own (no numba: a stand-in prepare) ----------------------------------------


class _Recorder:
    def __init__(self, fail_at: int | None = None) -> None:
        self.calls: list[tuple[int, str]] = []
        self.fail_at = fail_at

    def __call__(self, frame: int):
        self.calls.append((frame, threading.current_thread().name))
        if frame == self.fail_at:
            raise CaptureReadError(f"frame {frame} is damaged")
        return f"inputs of {frame}"


@pytest.fixture
def overlap_allowed(monkeypatch):
    monkeypatch.setattr(pipeline, "_overlap_is_safe", lambda: True)


def test_the_worker_prepares_the_following_frame_only(overlap_allowed):
    prepare = _Recorder()
    ahead = pipeline._FramesAhead(prepare, enabled=True)
    try:
        assert ahead.inputs(10, 12) == "inputs of 10"
        assert ahead.inputs(12, 15) == "inputs of 12"
        assert ahead.inputs(15, None) == "inputs of 15"
    finally:
        ahead.close()
    assert [frame for frame, _ in prepare.calls] == [10, 12, 15]
    assert prepare.calls[0][1] == threading.current_thread().name
    assert all(name.startswith("hoitrack-ahead") for _, name in prepare.calls[1:])


def test_a_frame_not_asked_for_ahead_is_prepared_by_the_caller(overlap_allowed):
    prepare = _Recorder()
    ahead = pipeline._FramesAhead(prepare, enabled=True)
    try:
        ahead.inputs(0, 1)
        assert ahead.inputs(5, None) == "inputs of 5"  # not frame 1: the pending work is dropped
    finally:
        ahead.close()
    assert prepare.calls[-1] == (5, threading.current_thread().name)


def test_the_worker_error_is_raised_at_its_own_frame(overlap_allowed):
    prepare = _Recorder(fail_at=1)
    ahead = pipeline._FramesAhead(prepare, enabled=True)
    try:
        assert ahead.inputs(0, 1) == "inputs of 0"  # frame 1 fails on the worker, not here
        with pytest.raises(CaptureReadError, match="frame 1 is damaged"):
            ahead.inputs(1, 2)
    finally:
        ahead.close()


def test_disabled_or_unsafe_means_the_callers_thread(monkeypatch):
    for enabled, safe in ((False, True), (True, False)):
        monkeypatch.setattr(pipeline, "_overlap_is_safe", lambda safe=safe: safe)
        prepare = _Recorder()
        ahead = pipeline._FramesAhead(prepare, enabled=enabled)
        for frame in range(3):
            ahead.inputs(frame, frame + 1)
        ahead.close()
        assert prepare.calls == [(f, threading.current_thread().name) for f in range(3)]


def test_one_numba_thread_starts_no_worker():
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        assert not pipeline._overlap_is_safe()
    finally:
        numba.set_num_threads(before)


# --- _OverlapChooser: the worker only where it pays (a stand-in clock) ---------------------------


def _modes(costs_by_frame, trial=2, hold=5):
    """The chooser's modes for len(costs_by_frame) frames; frame k, done in mode m, costs
    costs_by_frame[k][m] seconds of the stand-in clock."""
    now = [0.0]
    chooser = pipeline._OverlapChooser(trial=trial, hold=hold, clock=lambda: now[0])
    modes = []
    for costs in costs_by_frame:
        mode = chooser.ahead()
        modes.append(mode)
        now[0] += costs[mode]
    return modes


def test_the_chooser_keeps_the_worker_where_frames_are_cheaper_with_it():
    ahead_cheaper = [{True: 1.0, False: 2.0}] * 18
    assert _modes(ahead_cheaper) == [True] * 2 + [False] * 2 + [True] * 5 + [True] * 2 + [False] * 2 + [True] * 5


def test_the_chooser_goes_frame_after_frame_where_the_worker_costs():
    ahead_dearer = [{True: 2.0, False: 1.0}] * 18
    assert _modes(ahead_dearer) == [True] * 2 + [False] * 2 + [False] * 5 + [True] * 2 + [False] * 2 + [False] * 5


def test_the_chooser_follows_a_change_of_load_at_its_next_trial():
    # Free cores for the first cycle, then another job takes one: the second trial sees it.
    costs = [{True: 1.0, False: 2.0}] * 9 + [{True: 3.0, False: 2.0}] * 9
    modes = _modes(costs)
    assert modes[4:9] == [True] * 5 and modes[13:18] == [False] * 5


def test_the_chooser_compares_medians_not_a_single_slow_frame():
    # One slow frame among the worker's trial frames (frame 0 loads the compiled kernels) does
    # not decide against it.
    costs = [{True: 50.0, False: 2.0}] + [{True: 1.0, False: 2.0}] * 12
    assert _modes(costs, trial=3, hold=4)[6:10] == [True] * 4


def test_an_unknown_threading_layer_waits_for_the_next_frame(monkeypatch):
    # Before numba's first parallel call its layer is unknown (None): that frame goes without the
    # worker, and the worker starts once the layer is known safe; a layer known unsafe ends it.
    answers = iter([None, True, True])
    monkeypatch.setattr(pipeline, "_overlap_is_safe", lambda: next(answers))
    prepare = _Recorder()
    ahead = pipeline._FramesAhead(prepare, enabled=True)
    try:
        for frame in range(3):
            ahead.inputs(frame, frame + 1)
    finally:
        ahead.close()
    caller = threading.current_thread().name
    assert [name == caller for _, name in prepare.calls] == [True, True, False]
    answers = iter([False, True])
    monkeypatch.setattr(pipeline, "_overlap_is_safe", lambda: next(answers))
    prepare = _Recorder()
    ahead = pipeline._FramesAhead(prepare, enabled=True)
    for frame in range(3):
        ahead.inputs(frame, frame + 1)
    ahead.close()
    assert all(name == caller for _, name in prepare.calls)  # asked once: False stays False
