"""Tests of the results writer's per-frame shortcuts (issue 17): it keeps its dataset, attribute
and checkpoint handles open between frames instead of looking them up, and grows datasets to an
extent it computes. These tests check that what lands on disk is still exactly what a fresh
lookup finds: after every frame (the bytes a crash would leave), after a checkpoint array changes
shape or dtype and back, and after a resume, whose handles are opened anew."""

import shutil

import h5py
import numpy as np
import pytest
from helpers import results_datasets

from hoitrack_cli.io.results import FrameRecord, ResultsWriter, RunRecord, read_results

PARAMS = [f"p{i}" for i in range(5)]
JOINTS = [f"j{i}" for i in range(3)]
VIEWS = ["cam0", "cam1"]
CONFIG = "seed: 3\n"


def create(path):
    return ResultsWriter.create(path, param_names=PARAMS, joint_names=JOINTS, object_param_names=None,
                                views=VIEWS, heldout_views=["cam1"], seed=3, config_yaml=CONFIG)


def record(frame: int) -> FrameRecord:
    """A row whose every value says which frame it is (frame * 10 + column)."""
    base = 10.0 * frame
    run = RunRecord(pose=base + np.arange(len(PARAMS)), joints=base + np.arange(3 * len(JOINTS)).reshape(-1, 3),
                    contact=[base, base + 1], status=frame % 4, ess=base + 0.5, rejections=frame,
                    error=base + 0.25, error_per_view=[base, base + 1])
    return FrameRecord(frame=frame, runs={"": run})


def state(frame: int, particles: int, dtype=np.float64) -> dict[str, np.ndarray]:
    """A checkpoint of ``particles`` rows that names its frame."""
    return {"human.particles": np.full((particles, 3), frame, dtype=dtype),
            "human.weights": np.arange(particles, dtype=np.float64) + frame}


def on_disk(path) -> dict:
    """What a reader of a copy of ``path``'s bytes finds, every handle looked up afresh: the row
    count of every frame-major dataset, ``frames_written``, and each checkpoint slot's frame tag
    and arrays (with dtype and shape)."""
    copy = path.with_name("copy.h5")
    shutil.copyfile(path, copy)
    found = {"rows": {}, "slots": {}}
    with h5py.File(copy, "r") as f:
        found["frames_written"] = int(f.attrs["frames_written"])

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and not name.startswith(("checkpoint", "subject")):
                found["rows"][name] = obj.shape[0]

        f.visititems(visit)
        for slot in ("slot0", "slot1"):
            group = f.get(f"checkpoint/{slot}")
            if group is not None:
                tag = group.attrs.get_id("frame")
                assert tag.dtype == np.int64 and tag.shape == ()
                found["slots"][slot] = (int(group.attrs["frame"]),
                                        {name: (group[name].dtype, group[name][()]) for name in group})
    copy.unlink()
    return found


def assert_slot_holds(found: dict, slot: str, frame: int, expected: dict[str, np.ndarray]) -> None:
    tag, arrays = found["slots"][slot]
    assert tag == frame
    assert set(arrays) == set(expected)
    for name, want in expected.items():
        dtype, got = arrays[name]
        assert dtype == want.dtype, name
        np.testing.assert_array_equal(got, want, err_msg=f"{slot}/{name}")


# The particle count of each frame's checkpoint: slot 0 gets 4, 7, 4 particles (frames 0, 2,
# 4), so a handle kept from frame 0 would be stale by frame 4; slot 1 changes dtype and back.
PARTICLES = [4, 4, 7, 7, 4, 4]
DTYPES = [np.float64, np.float64, np.float64, np.int64, np.float64, np.float64]


def test_every_frame_leaves_its_rows_count_and_checkpoint_on_disk(tmp_path):
    path = tmp_path / "run.h5"
    with create(path) as writer:
        for frame, (particles, dtype) in enumerate(zip(PARTICLES, DTYPES)):
            writer.append(record(frame), checkpoint=state(frame, particles, dtype))
            found = on_disk(path)  # what a kill right now would leave
            assert found["frames_written"] == frame + 1
            assert set(found["rows"].values()) == {frame + 1}, found["rows"]
            assert_slot_holds(found, f"slot{frame % 2}", frame, state(frame, particles, dtype))
            if frame:
                previous = frame - 1
                assert_slot_holds(found, f"slot{previous % 2}", previous,
                                  state(previous, PARTICLES[previous], DTYPES[previous]))
            assert writer.checkpoint.keys() == state(frame, particles).keys()
            np.testing.assert_array_equal(writer.checkpoint["human.weights"], state(frame, particles)["human.weights"])
        writer.close(complete=True)
    res = read_results(path)
    np.testing.assert_array_equal(res.frames, np.arange(len(PARTICLES)))
    np.testing.assert_array_equal(res.human.pose, [record(f).runs[""].pose for f in range(len(PARTICLES))])
    np.testing.assert_array_equal(res.human.joints, [record(f).runs[""].joints for f in range(len(PARTICLES))])


def test_a_resumed_writer_continues_slots_and_rows_as_one_run_would(tmp_path):
    whole = tmp_path / "whole" / "run.h5"
    whole.parent.mkdir()
    with create(whole) as writer:
        for frame, (particles, dtype) in enumerate(zip(PARTICLES, DTYPES)):
            writer.append(record(frame), checkpoint=state(frame, particles, dtype))
    cut = tmp_path / "cut" / "run.h5"
    cut.parent.mkdir()
    with create(cut) as writer:  # interrupted after frame 2 (slot 0 holds 7 particles by then)
        for frame in range(3):
            writer.append(record(frame), checkpoint=state(frame, PARTICLES[frame], DTYPES[frame]))
    with ResultsWriter.resume(cut, config_yaml=CONFIG) as resumed:
        assert resumed.frames_written == 3 and resumed.next_frame == 3
        np.testing.assert_array_equal(resumed.checkpoint["human.particles"], state(2, 7)["human.particles"])
        for frame in range(3, len(PARTICLES)):
            resumed.append(record(frame), checkpoint=state(frame, PARTICLES[frame], DTYPES[frame]))
            found = on_disk(cut)
            assert found["frames_written"] == frame + 1 and set(found["rows"].values()) == {frame + 1}
            assert_slot_holds(found, f"slot{frame % 2}", frame, state(frame, PARTICLES[frame], DTYPES[frame]))
    assert_same(on_disk(cut), on_disk(whole))
    a, b = results_datasets(cut, checkpoint=True), results_datasets(whole, checkpoint=True)
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].dtype == b[name].dtype and a[name].tobytes() == b[name].tobytes(), name


def assert_same(a: dict, b: dict) -> None:
    """Two :func:`on_disk` results are equal, arrays compared by dtype and value."""
    assert a["frames_written"] == b["frames_written"] and a["rows"] == b["rows"]
    assert a["slots"].keys() == b["slots"].keys()
    for slot, (tag, arrays) in a["slots"].items():
        other_tag, other = b["slots"][slot]
        assert tag == other_tag and arrays.keys() == other.keys()
        for name, (dtype, value) in arrays.items():
            assert dtype == other[name][0], f"{slot}/{name}"
            np.testing.assert_array_equal(value, other[name][1], err_msg=f"{slot}/{name}")


def test_a_slot_written_again_is_tagged_invalid_while_its_arrays_are_written(tmp_path, monkeypatch):
    # Slot 0's handles are kept from frame 0; frame 2 writes it again in place, and a writer
    # stopped half way must leave it tagged -1 (not frame 0's tag on frame 2's half arrays).
    path = tmp_path / "run.h5"
    writer = create(path)
    for frame in range(2):
        writer.append(record(frame), checkpoint=state(frame, 4))
    original = h5py.Dataset.__setitem__
    written = []

    def stop_after_one(self, key, value):
        if self.name.startswith("/checkpoint/") and written:
            raise OSError("killed")
        original(self, key, value)
        written.append(self.name)

    monkeypatch.setattr(h5py.Dataset, "__setitem__", stop_after_one)
    with pytest.raises(OSError, match="killed"):
        writer.append(record(2), checkpoint=state(2, 4))
    monkeypatch.undo()
    writer._file.flush()  # whatever reached the file, on disk
    found = on_disk(path)
    assert found["slots"]["slot0"][0] == -1 and written == ["/checkpoint/slot0/human.particles"]
    assert found["frames_written"] == 2
    assert_slot_holds(found, "slot1", 1, state(1, 4))
    writer.close()
    with ResultsWriter.resume(path) as resumed:
        np.testing.assert_array_equal(resumed.checkpoint["human.weights"], state(1, 4)["human.weights"])
