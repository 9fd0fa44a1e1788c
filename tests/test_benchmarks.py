"""The benchmark scripts keep running and print the figures scripts rely on.

They are run with tiny sizes: this checks the plumbing and the agreement between the kernel and
the OpenCV baseline, never a speed (tests assert no wall-clock times).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _figures(output: str) -> dict[str, float]:
    figures = {}
    for line in output.splitlines():
        name, sep, value = line.partition(": ")
        if sep and " " not in name and not name.startswith("#"):
            figures[name] = float(value)
    return figures


def test_bench_render_prints_named_figures():
    result = subprocess.run(
        [sys.executable, str(BENCHMARKS / "bench_render.py"), "--particles", "20", "--rounds", "1", "--repeats", "1"],
        capture_output=True, text=True, timeout=600, check=True,
    )
    figures = _figures(result.stdout)
    for case in ("body_640x480", "stick_640x480", "body_1624x1224", "stick_1624x1224"):
        assert figures[f"{case}_evals_per_s"] > 0
        assert figures[f"{case}_ratio_vs_opencv"] > 0
    # The baseline paints every pixel its outline touches, the kernel only pixels whose centre is
    # inside, so the baseline's body area is a few percent larger; anything beyond 10 % would
    # mean the two renderers draw different silhouettes and the ratio compares different work.
    assert figures["body_640x480_area_rel_diff_vs_opencv"] < 0.10
    assert figures["body_1624x1224_area_rel_diff_vs_opencv"] < 0.10


def test_bench_track_prints_frames_per_second():
    result = subprocess.run(
        [sys.executable, str(BENCHMARKS / "bench_track.py"), "--frames", "2", "--rounds", "1"],
        capture_output=True, text=True, timeout=600, check=True,
    )
    figures = _figures(result.stdout)
    for name in ("track_frames_per_s", "sequential_frames_per_s", "lookahead_gain", "compare_frames_per_s",
                 "single_thread_frames_per_s", "ratio_vs_single_thread", "parallel_efficiency",
                 "sequential.object_s_per_frame", "sequential.human_s_per_frame",
                 "sequential.kernel_human_s_per_frame", "sequential.human_overhead_ratio"):
        assert figures[name] > 0, name
    # The stage breakdown nests: the kernel's share of the human stage is inside it, and the
    # human filter makes the paper's 100 x 10 evaluations (plus the estimate's own) a frame.
    assert figures["sequential.kernel_human_s_per_frame"] < figures["sequential.human_s_per_frame"]
    assert figures["sequential.human_evaluations_per_frame"] >= 1000
    assert figures["lookahead_gain"] == pytest.approx(
        figures["track_frames_per_s"] / figures["sequential_frames_per_s"], rel=2e-3)


def test_context_ceiling_replaces_exactly_the_groups_context_can_reach():
    # The oracle bound's variants: which parameters come from the truth. A wrong group (the legs
    # swapped in, or the held arm left out) would make the printed bound meaningless.
    sys.path.insert(0, str(BENCHMARKS))
    import context_ceiling

    from hoitrack_cli.models.body import body_model

    names = body_model().param_names
    baseline, truth = np.zeros((2, len(names))), np.ones((2, len(names)))
    got = context_ceiling.variants(names, baseline, truth, held_sides=["r"])
    from_truth = {k: {n for n, v in zip(names, pose[0]) if v == 1.0} for k, pose in got.items()}
    trunk = {n for n in names if n.startswith(("root_", "torso_", "head_"))}
    right_arm = {n for n in names if n.startswith(("r_clavicle", "r_shoulder", "r_elbow", "r_forearm", "r_wrist"))}
    left_arm = {n.replace("r_", "l_", 1) for n in right_arm}
    assert len(trunk) == 12 and len(right_arm) == 8
    assert from_truth["baseline"] == set()
    assert from_truth["root+torso"] == trunk
    assert from_truth["+held arms"] == trunk | right_arm
    assert from_truth["all but legs"] == trunk | right_arm | left_arm
    assert from_truth["truth"] == set(names)
    assert not any("hip" in n or "knee" in n or "ankle" in n for n in from_truth["all but legs"])


def test_the_retracking_oracle_holds_its_parameters_at_the_truth():
    # context_ceiling --retrack: the held parameters must come out exactly true every frame (no
    # noise, no drift), the others must be tracked (not the truth).
    sys.path.insert(0, str(BENCHMARKS))
    import context_ceiling

    from hoitrack_cli.io.capture import Capture
    from hoitrack_cli.io.results import read_groundtruth
    from hoitrack_cli.models.body import body_model
    from hoitrack_cli.render.spans import ObservedMask
    from hoitrack_cli.tracking.tracker import HumanSettings

    capture = Capture.open(BENCHMARKS.parent / "sample_data" / "walk_stick")
    truth = read_groundtruth(capture.groundtruth)
    model = body_model(capture.meta.subject)
    names = model.param_names
    held = context_ceiling.oracle_groups(names, ["r"])["retracked root+torso+held arms"]
    std = np.full(model.n_params, 0.02)
    std[:3] = 20.0
    human = context_ceiling.TruthHeldFilter(
        model, [capture.camera("cam0")], truth.human_pose[0], np.full(2, np.nan), std, None, None,
        HumanSettings(particles=12, layers=2, object_context=False), held=held, truth=truth.human_pose)
    free = np.setdiff1d(np.arange(model.n_params), held)
    for frame in range(3):
        pose = human.step([ObservedMask.from_mask(capture.silhouette("cam0", frame))], None,
                          np.random.default_rng(frame)).pose
        # The estimate is a weighted mean of equal values: the truth up to round-off (~1e-13 mm).
        assert np.abs(pose[held] - truth.human_pose[frame, held]).max() < 1e-9
        assert np.abs(pose[free] - truth.human_pose[frame, free]).max() > 1e-6
