"""benchmarks/motion_suite.py runs end to end on a tiny setting and writes what it prints.

A plumbing test (one short clip, 3 frames, one view mode, few particles), never a speed or an
accuracy target: the suite's figures are the README's, measured by running it.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
KICK = REPO.parent / "shared" / "mocap" / "deepmimic" / "humanoid3d_kick.txt"


@pytest.mark.integration
def test_motion_suite_tracks_a_clip_and_writes_its_figures(tmp_path: Path) -> None:
    if not KICK.is_file():
        pytest.skip(f"mocap clip not found at {KICK}")
    out = tmp_path / "suite"
    result = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "motion_suite.py"), "--clips", "kick", "--frames", "3",
         "--modes", "8", "1", "--inits", "gt", "--seeds", "0", "--set", "human.particles=12", "--set",
         "human.layers=2", "--out", str(out)],
        capture_output=True, text=True, timeout=600, check=True, cwd=tmp_path,
    )
    rows = json.loads(out.with_suffix(".json").read_text())
    assert [(r["sequence"], r["mode"], r["init"]) for r in rows] == [("kick", "8", "gt"), ("kick", "1", "gt")]
    for r in rows:
        assert r["frames"] == 3 and len(r["per_frame_mm"]) == 3
        # Started at the truth and tracked 3 frames on 8 (or 1) views: frame 0 is within the
        # estimate's spread of the truth (~10-60 mm); 300 mm would mean the wrong body or frames.
        assert r["per_frame_mm"][0] < 150.0
        assert r["contact_left"] is None and r["lag_left"] is None  # the clip has no stick
    with out.with_suffix(".csv").open() as f:
        table = list(csv.DictReader(f))
    assert len(table) == 2 and float(table[0]["max_mm"]) >= float(table[0]["all_mm"])
    # One table, a row per sequence x mode x init and the ALL medians.
    lines = [line for line in result.stdout.splitlines() if line.startswith(("kick", "ALL"))]
    assert len(lines) == 4 and lines[0].split()[:3] == ["kick", "8", "gt"]
    # --resume keeps the finished runs (written after each one) and runs none of them again.
    again = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "motion_suite.py"), "--clips", "kick", "--frames", "3",
         "--modes", "8", "1", "--inits", "gt", "--seeds", "0", "--set", "human.particles=12", "--set",
         "human.layers=2", "--out", str(out), "--resume"],
        capture_output=True, text=True, timeout=600, check=True, cwd=tmp_path,
    )
    assert "views gt: mean" not in again.stderr  # no run was made
    assert json.loads(out.with_suffix(".json").read_text()) == rows
