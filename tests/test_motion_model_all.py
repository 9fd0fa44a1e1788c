"""The motion model for more than walking (``configs/motion_body40_all.yaml``) and what makes it
learnable: ``learn_motion_model(max_step_deg=...)`` leaving out the retargeting's Euler-branch jumps.

Tolerances: exact sums of squares (1e-12 relative); the shipped file against its documented
command, 1e-9 (rad, mm), as for the default model (tests/test_motion.py).
"""

from __future__ import annotations

import shlex
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hoitrack_cli.cli.app import app
from hoitrack_cli.io.motion_file import read_motion_model
from hoitrack_cli.models.body import BODY40_PARAM_NAMES
from hoitrack_cli.tracking.motion import learn_motion_model, representation_jumps

REPO = Path(__file__).resolve().parents[1]
ALL = REPO / "configs" / "motion_body40_all.yaml"
DEEPMIMIC = REPO.parent / "shared" / "mocap" / "deepmimic"
D = len(BODY40_PARAM_NAMES)
SHOULDER = BODY40_PARAM_NAMES.index("l_shoulder_flex")


def _walk(rng, frames=400):
    steps = rng.standard_normal((frames - 1, D)) * np.deg2rad(2.0)
    steps[:, :3] = rng.standard_normal((frames - 1, 3)) * 20.0
    return np.vstack([np.zeros(D), np.cumsum(steps, axis=0)])


def test_a_branch_jump_is_left_out_and_nothing_else():
    rng = np.random.default_rng(5)
    poses = _walk(rng)
    clean = learn_motion_model([poses], [30.0])
    jumped = poses.copy()
    jumped[200:, SHOULDER] += np.deg2rad(170.0)  # the other Euler branch from frame 200 on
    # Without the cap one 170-degree step dominates the shoulder's RMS.
    assert learn_motion_model([jumped], [30.0]).std[SHOULDER] > 3 * clean.std[SHOULDER]
    capped = learn_motion_model([jumped], [30.0], max_step_deg=45.0)
    # With it: the RMS of the other 398 increments, exactly.
    increments = np.delete(np.diff(jumped[:, SHOULDER]), 199)
    assert capped.std[SHOULDER] == pytest.approx(np.sqrt(np.mean(increments**2)), rel=1e-12)
    others = np.arange(D) != SHOULDER
    np.testing.assert_allclose(capped.std[others], clean.std[others], rtol=1e-12)


def test_a_cap_no_step_reaches_changes_nothing():
    poses = _walk(np.random.default_rng(6))
    np.testing.assert_array_equal(learn_motion_model([poses], [30.0], max_step_deg=1e6).std,
                                  learn_motion_model([poses], [30.0]).std)


def test_the_root_translation_is_never_a_jump():
    deltas = np.zeros((3, D))
    deltas[:, :3] = 500.0  # mm: fast, but never an angle's branch
    deltas[1, 3] = np.deg2rad(90.0)
    jumps = representation_jumps(deltas, 45.0)
    assert not jumps[:, :3].any() and jumps.sum() == 1 and jumps[1, 3]


def test_a_bad_cap_is_refused():
    with pytest.raises(ValueError, match="max_step_deg"):
        learn_motion_model([_walk(np.random.default_rng(7), 10)], [30.0], max_step_deg=0.0)


def test_shipped_all_clips_model_is_what_its_documented_command_writes(tmp_path, monkeypatch):
    if not (DEEPMIMIC / "humanoid.urdf").is_file():
        pytest.skip(f"mocap clips not found in {DEEPMIMIC}")
    lines = ALL.read_text().splitlines()
    documented = [ln[1:].strip() for ln in lines if ln.startswith("#   hoitrack learn-motion ")]
    recorded = [ln[len("# command:"):].strip() for ln in lines if ln.startswith("# command: ")]
    assert len(documented) == 1 and recorded == documented
    args = shlex.split(documented[0])[1:]
    out = tmp_path / "regenerated.yaml"
    args[args.index("-o") + 1] = str(out)
    monkeypatch.chdir(REPO)
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    shipped, fresh = read_motion_model(ALL), read_motion_model(out)
    np.testing.assert_allclose(shipped.std, fresh.std, rtol=0, atol=1e-9)
    assert shipped.clips == fresh.clips
    # Every clip of the folder, acrobatics included.
    assert set(shipped.clips) == {p.stem for p in DEEPMIMIC.glob("*.txt")} and len(shipped.clips) == 18


def test_shipped_all_clips_model_loads_and_is_wider_than_the_walk_default():
    wide, default = read_motion_model(ALL), read_motion_model(REPO / "configs" / "motion_body40.yaml")
    assert wide.fps == default.fps == 30.0
    for name in ("root_yaw", "root_pitch", "root_roll", "torso_flex", "l_shoulder_abd", "root_z"):
        i = BODY40_PARAM_NAMES.index(name)
        assert wide.std[i] > 1.5 * default.std[i], name
