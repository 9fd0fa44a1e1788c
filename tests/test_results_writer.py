"""Tests of the tracking results file (hoitrack_cli.io.results.ResultsWriter / read_results): the
round trip under DESIGN.md's names, reproducible bytes, an interrupted or killed writer leaving
exactly the frames it wrote, resume giving the same datasets as a run written in one go, the
overwrite and resume refusals, and read errors that name the file and the problem."""

import shutil
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from hoitrack_cli import __version__
from hoitrack_cli.core.errors import InputError
from hoitrack_cli.io import results
from hoitrack_cli.io.results import (
    FrameRecord,
    Results,
    ResultsFileError,
    ResultsWriter,
    RunRecord,
    Status,
    read_results,
)

REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent

PARAM_NAMES = [f"p{i:02d}" for i in range(40)]
JOINT_NAMES = [f"joint_{i}" for i in range(15)]
OBJECT_NAMES = ["x", "y", "z", "azimuth", "tilt", "roll"]
VIEWS = ["cam0", "cam1", "cam2", "cam3"]
HELDOUT = ["cam1", "cam2", "cam3"]
CONFIG = "capture: /data/walk_stick\nhuman:\n  particles: 100\n  layers: 10\nseed: 7\n"


def layout(runs=("",), with_object=True, **change):
    """Keyword arguments of ResultsWriter.create (besides the path)."""
    kwargs = dict(
        param_names=PARAM_NAMES,
        joint_names=JOINT_NAMES,
        object_param_names=OBJECT_NAMES if with_object else None,
        views=VIEWS,
        heldout_views=HELDOUT,
        seed=7,
        config_yaml=CONFIG,
        version="0.1.0",
        runs=runs,
    )
    kwargs.update(change)
    return kwargs


def run_record(rng, i, context=True):
    contact = rng.uniform(-600.0, 600.0, 2) if context else None
    if context and i % 3 == 0:
        contact[0] = np.nan  # the left hand lets go now and then
    per_view = rng.uniform(0.0, 1.0, len(VIEWS))
    return RunRecord(
        pose=rng.normal(size=40),
        joints=rng.normal(0.0, 800.0, (len(JOINT_NAMES), 3)),
        contact=contact,
        contact_prob=rng.uniform(0.0, 1.0, 2) if context else None,
        status=Status(i % 8),  # every combination of the three flags
        ess=float(rng.uniform(1.0, 100.0)),
        rejections=int(rng.integers(0, 50)),
        error=float(per_view[1:].mean()),
        error_per_view=per_view,
    )


def records(n=6, runs=("",), with_object=True, seed=0, start=100):
    """n FrameRecords of random values for frames start, start + 1, ..."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        matrix = np.eye(4)
        matrix[:3, 3] = rng.normal(0.0, 500.0, 3)
        out.append(FrameRecord(
            frame=start + i,
            runs={run: run_record(rng, i, context=(run == "")) for run in runs},
            object_pose=rng.normal(size=6) if with_object else None,
            object_matrix=matrix if with_object else None,
            object_ess=float(rng.uniform(1.0, 500.0)) if with_object else np.nan,
            object_error=float(rng.uniform(0.0, 1.0)) if with_object else np.nan,
        ))
    return out


def write(path, recs, complete=True, **kwargs):
    with ResultsWriter.create(path, **layout(**kwargs)) as writer:
        for rec in recs:
            writer.append(rec)
        writer.close(complete=complete)
    return Path(path)


def datasets(path):
    """Every dataset of a file: name -> (dtype, shape, bytes, attrs)."""
    found = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                data = obj[()]
                attrs = {k: np.asarray(v).tolist() for k, v in sorted(obj.attrs.items())}
                found[name] = (data.dtype, data.shape, data.tobytes(), attrs)
        f.visititems(visit)
        root = {k: np.asarray(v).tolist() for k, v in sorted(f.attrs.items())}
    return found, root


def assert_rows_equal(res: Results, recs, runs=("",)):
    """The rows of ``res`` are exactly ``recs`` (NaN == NaN, omitted contact reads NaN)."""
    assert res.n_frames == len(recs)
    np.testing.assert_array_equal(res.frames, [r.frame for r in recs])
    if res.object_pose is not None:
        np.testing.assert_array_equal(res.object_pose, [r.object_pose for r in recs])
        np.testing.assert_array_equal(res.object_matrix, [r.object_matrix for r in recs])
        np.testing.assert_array_equal(res.object_ess, [r.object_ess for r in recs])
        np.testing.assert_array_equal(res.object_error, [r.object_error for r in recs])
    for run in runs:
        got, want = res.run(run), [r.runs[run] for r in recs]
        for name in ("pose", "joints", "status", "ess", "rejections", "error", "error_per_view"):
            np.testing.assert_array_equal(getattr(got, name), [getattr(w, name) for w in want], err_msg=f"{run}:{name}")
        for name in ("contact", "contact_prob"):
            expected = [np.full(2, np.nan) if getattr(w, name) is None else getattr(w, name) for w in want]
            np.testing.assert_array_equal(getattr(got, name), expected, err_msg=f"{run}:{name}")


# ---- round trip and the documented names -------------------------------------------------


def test_round_trip(tmp_path):
    recs = records()
    path = write(tmp_path / "run.h5", recs)
    res = read_results(path)
    assert isinstance(res, Results) and res.complete and res.path == path
    assert_rows_equal(res, recs)
    assert res.frames.dtype == np.int64 and res.human.pose.dtype == np.float64
    assert res.human.status.dtype == np.int32 and res.human.rejections.dtype == np.int64
    assert res.param_names == tuple(PARAM_NAMES) and res.joint_names == tuple(JOINT_NAMES)
    assert res.object_param_names == tuple(OBJECT_NAMES)
    assert res.views == tuple(VIEWS) and res.heldout_views == tuple(HELDOUT)
    assert (res.seed, res.config_yaml, res.version, res.schema_version) == (7, CONFIG, "0.1.0", 1)
    assert res.baseline is None and list(res.runs) == [""]
    with pytest.raises(KeyError, match="no run 'baseline'"):
        res.run("baseline")


def test_plain_h5py_sees_the_documented_names(tmp_path):
    path = write(tmp_path / "run.h5", records(n=5))
    with h5py.File(path, "r") as f:
        assert set(f) == {"frames", "object", "human", "eval"}
        assert set(f["object"]) == {"pose", "matrix", "ess", "error"}
        assert set(f["human"]) == {"pose", "joints", "contact", "contact_prob", "status", "ess", "rejections",
                                   "confidence", "confidence_terms"}
        assert set(f["eval"]) == {"error", "error_per_view"}
        shapes = {"frames": (5,), "object/pose": (5, 6), "object/matrix": (5, 4, 4), "human/pose": (5, 40),
                  "human/joints": (5, 15, 3), "human/contact": (5, 2), "human/contact_prob": (5, 2),
                  "human/status": (5,), "eval/error": (5,), "eval/error_per_view": (5, 4),
                  "human/confidence": (5,), "human/confidence_terms": (5, 4)}
        for name, shape in shapes.items():
            dataset = f[name]
            assert dataset.shape == shape, name
            # Frame-major: chunked along frames, resizable along them.
            assert dataset.maxshape == (None,) + shape[1:] and dataset.chunks[1:] == shape[1:], name
        assert np.isnan(f["human/pose"].fillvalue)
        assert list(f["human/pose"].attrs["names"]) == PARAM_NAMES
        assert list(f["human/joints"].attrs["names"]) == JOINT_NAMES and f["human/joints"].attrs["units"] == "mm"
        assert list(f["human/contact"].attrs["names"]) == ["left", "right"]
        assert f["human/contact"].attrs["units"] == "mm"
        assert list(f["object/pose"].attrs["names"]) == OBJECT_NAMES
        assert list(f["eval/error_per_view"].attrs["views"]) == VIEWS
        assert list(f["eval/error"].attrs["views"]) == HELDOUT
        assert list(f["human/confidence_terms"].attrs["names"]) == ["fit", "view_spread", "ess_fraction",
                                                                    "joint_speed_mm_s"]
        attrs = f.attrs
        assert attrs["schema_version"] == 1 and attrs["units"] == "mm" and "Z up" in attrs["conventions"]
        assert attrs["seed"] == 7 and attrs["config"] == CONFIG and attrs["version"] == "0.1.0"
        assert list(attrs["views"]) == VIEWS and list(attrs["heldout_views"]) == HELDOUT
        assert list(attrs["param_names"]) == PARAM_NAMES and list(attrs["joint_names"]) == JOINT_NAMES
        assert list(attrs["runs"]) == [""] and bool(attrs["complete"]) and attrs["frames_written"] == 5


def test_version_defaults_to_the_package_version(tmp_path):
    kwargs = layout()
    del kwargs["version"]
    ResultsWriter.create(tmp_path / "r.h5", **kwargs).close()
    assert read_results(tmp_path / "r.h5", allow_incomplete=True).version == __version__


def test_compare_mode_writes_both_runs(tmp_path):
    runs = ("", "baseline")
    recs = records(runs=runs)
    path = write(tmp_path / "compare.h5", recs, runs=runs)
    res = read_results(path)
    assert list(res.runs) == ["", "baseline"] and res.baseline is res.run("baseline")
    assert_rows_equal(res, recs, runs=runs)
    assert np.isnan(res.baseline.contact).all()  # no object context: no contact
    with h5py.File(path, "r") as f:
        assert set(f["baseline"]) == {"human", "eval"}
        assert set(f["baseline/human"]) == set(f["human"]) and set(f["baseline/eval"]) == set(f["eval"])
        assert list(f["baseline/human/pose"].attrs["names"]) == PARAM_NAMES
        assert list(f.attrs["runs"]) == ["", "baseline"]
    # A row holds both runs: a record missing one is refused.
    with ResultsWriter.create(tmp_path / "c2.h5", **layout(runs=runs)) as writer:
        only_main = FrameRecord(frame=0, runs={"": recs[0].runs[""]}, object_pose=np.zeros(6), object_matrix=np.eye(4))
        with pytest.raises(ValueError, match=r"runs: got \[''\], the file has runs \['', 'baseline'\]"):
            writer.append(only_main)


def test_without_object(tmp_path):
    recs = records(with_object=False)
    path = write(tmp_path / "alone.h5", recs, with_object=False)
    res = read_results(path)
    assert res.object_pose is None and res.object_matrix is None and res.object_param_names is None
    assert res.object_ess is None and res.object_error is None
    assert_rows_equal(res, recs)
    with h5py.File(path, "r") as f:
        assert "object" not in f and "object_param_names" not in f.attrs
    with ResultsWriter.create(tmp_path / "a2.h5", **layout(with_object=False)) as writer:
        with pytest.raises(ValueError, match="the file has no object"):
            writer.append(records(n=1)[0])


def test_status_codes_are_documented_and_round_trip(tmp_path):
    # Bits are never renumbered: the three first ones, then the loss detector's (issue 16).
    assert [s.value for s in Status] == [1, 2, 4, 8, 16] and Status.OK == 0
    assert Status.REJECTION_BOUND | Status.EMPTY_SILHOUETTE == 3
    assert Status.LOST == 8 and Status.RECOVERED == 16
    path = write(tmp_path / "r.h5", records(n=8))
    with h5py.File(path, "r") as f:
        status = f["human/status"]
        assert list(status.attrs["flag_masks"]) == [1, 2, 4, 8, 16]
        assert status.attrs["flag_meanings"].split() == ["rejection_bound", "empty_silhouette", "degenerate_weights",
                                                         "lost", "recovered"]
        assert "0 = ok" in status.attrs["description"]
    codes = read_results(path).human.status
    np.testing.assert_array_equal(codes, np.arange(8))
    assert Status(int(codes[5])) == Status.REJECTION_BOUND | Status.DEGENERATE_WEIGHTS
    # Codes outside the flags are refused (they would mean nothing to a reader).
    base = records(n=1)[0]
    for bad in (32, -1, 1.0, True):
        rec = FrameRecord(frame=0, runs={"": RunRecord(pose=np.zeros(40), joints=np.zeros((15, 3)), status=bad)},
                          object_pose=base.object_pose, object_matrix=base.object_matrix)
        with ResultsWriter.create(tmp_path / "bad.h5", **layout(), overwrite=True) as writer:
            with pytest.raises(ValueError, match=r"runs\[''\]\.status"):
                writer.append(rec)


# ---- reproducible bytes ------------------------------------------------------------------


def test_no_object_carries_a_timestamp_and_bytes_are_reproducible(tmp_path):
    first = write(tmp_path / "a.h5", records(runs=("", "baseline")), runs=("", "baseline"))
    second = write(tmp_path / "b.h5", records(runs=("", "baseline")), runs=("", "baseline"))
    assert first.read_bytes() == second.read_bytes()
    assert write(tmp_path / "c.h5", records(seed=1)).read_bytes() != write(tmp_path / "d.h5", records()).read_bytes()
    with h5py.File(first, "r") as f:
        objects = [f]
        f.visititems(lambda name, obj: objects.append(obj))
        for obj in objects:
            info = h5py.h5o.get_info(obj.id)
            assert (info.atime, info.btime, info.ctime, info.mtime) == (0, 0, 0, 0), obj.name


# ---- interruption, crash, resume -----------------------------------------------------------


def test_an_unclosed_writer_leaves_the_frames_written(tmp_path):
    recs = records()
    path = tmp_path / "run.h5"
    writer = ResultsWriter.create(path, **layout())
    for rec in recs[:3]:
        writer.append(rec)
    # The bytes on disk now are what a crash would leave: copy them and read the copy.
    crashed = tmp_path / "crashed.h5"
    shutil.copyfile(path, crashed)
    res = read_results(crashed, allow_incomplete=True)
    assert not res.complete and res.attrs["frames_written"] == 3
    assert_rows_equal(res, recs[:3])
    with pytest.raises(ResultsFileError, match=r"crashed\.h5: incomplete run: 3 frames written .*--resume"):
        read_results(crashed)
    writer.close()


def test_a_half_written_row_is_not_read_and_resume_drops_it(tmp_path, monkeypatch):
    recs = records()
    path = tmp_path / "run.h5"
    writer = ResultsWriter.create(path, **layout())
    for rec in recs[:3]:
        writer.append(rec)
    # The fourth row fails after some datasets got theirs (a crash in the middle of a row).
    calls = {"n": 0}
    original = h5py.Dataset.__setitem__

    def failing(self, key, value):
        calls["n"] += 1
        if calls["n"] > 4:
            raise OSError("disk full")
        original(self, key, value)

    monkeypatch.setattr(h5py.Dataset, "__setitem__", failing)
    with pytest.raises(OSError, match="disk full"):
        writer.append(recs[3])
    monkeypatch.undo()
    writer._file.flush()  # whatever reached the file, let it be on disk
    crashed = tmp_path / "crashed.h5"
    shutil.copyfile(path, crashed)
    with h5py.File(crashed, "r") as f:
        assert f["frames"].shape[0] == 4 and f.attrs["frames_written"] == 3  # the row is there, half
    assert_rows_equal(read_results(crashed, allow_incomplete=True), recs[:3])
    # The writer itself can go on: the failed row is written over.
    writer.append(recs[3])
    writer.close()
    assert_rows_equal(read_results(path, allow_incomplete=True), recs[:4])
    # Resume truncates the half row and continues.
    with ResultsWriter.resume(crashed, config_yaml=CONFIG) as resumed:
        assert resumed.frames_written == 3 and resumed.next_frame == recs[3].frame
        for rec in recs[3:]:
            resumed.append(rec)
        resumed.close(complete=True)
    single = write(tmp_path / "single.h5", recs)
    assert datasets(crashed) == datasets(single)


_WRITER_SCRIPT = """
import sys
sys.path.insert(0, sys.argv[2])
from test_results_writer import layout, records
from hoitrack_cli.io.results import ResultsWriter
writer = ResultsWriter.create(sys.argv[1], **layout(runs=("", "baseline")))
for i, rec in enumerate(records(runs=("", "baseline"))):
    writer.append(rec)
    print(i, flush=True)
    sys.stdin.readline()  # wait for the test between appends
"""


def test_a_killed_writer_leaves_a_readable_file_and_resume_completes_it(tmp_path):
    runs = ("", "baseline")
    recs = records(runs=runs)
    path = tmp_path / "killed.h5"
    proc = subprocess.Popen([sys.executable, "-c", _WRITER_SCRIPT, str(path), str(TESTS)], cwd=REPO,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        for i in range(3):
            assert proc.stdout.readline().strip() == str(i)
            if i < 2:
                proc.stdin.write("\n")
                proc.stdin.flush()
        # While the writer holds the file, a reader is told so (HDF5 file locking).
        with pytest.raises(ResultsFileError, match="open for writing in another process"):
            read_results(path, allow_incomplete=True)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    res = read_results(path, allow_incomplete=True)
    assert res.attrs["frames_written"] == 3 and not res.complete
    assert_rows_equal(res, recs[:3], runs=runs)
    with h5py.File(path, "r") as f:  # plain h5py opens it too (no HDF5 "open for write" flag left)
        assert f["frames"].shape == (3,)

    with ResultsWriter.resume(path, config_yaml=CONFIG, version="0.1.0") as writer:
        assert writer.frames_written == 3 and writer.last_frame == 102 and writer.next_frame == 103
        assert writer.runs == runs
        for rec in recs[3:]:
            writer.append(rec)
        writer.close(complete=True)
    single = write(tmp_path / "single.h5", recs, runs=runs)
    got, want = datasets(path), datasets(single)
    assert got == want  # every dataset byte-identical, the same attributes, root ones too
    assert_rows_equal(read_results(path), recs, runs=runs)


def test_interrupt_inside_with_block_keeps_what_was_written(tmp_path):
    recs = records()
    path = tmp_path / "run.h5"
    with pytest.raises(KeyboardInterrupt):
        with ResultsWriter.create(path, **layout()) as writer:
            for i, rec in enumerate(recs):
                if i == 2:
                    raise KeyboardInterrupt  # Ctrl-C in the tracker, between frames
                writer.append(rec)
    assert writer.closed
    res = read_results(path, allow_incomplete=True)
    assert not res.complete and res.n_frames == 2
    with ResultsWriter.resume(path) as resumed:
        assert resumed.next_frame == 102
        with pytest.raises(ValueError, match="frame 101 does not follow the last frame written \\(101\\)"):
            resumed.append(recs[1])


def test_resume_of_an_empty_file_starts_at_the_beginning(tmp_path):
    ResultsWriter.create(tmp_path / "r.h5", **layout()).close()
    with ResultsWriter.resume(tmp_path / "r.h5") as writer:
        assert writer.frames_written == 0 and writer.last_frame is None and writer.next_frame is None


# ---- refusals ------------------------------------------------------------------------------


def test_create_refuses_an_existing_file_without_overwrite(tmp_path):
    path = write(tmp_path / "run.h5", records(n=2))
    before = path.read_bytes()
    with pytest.raises(ResultsFileError, match=r"run\.h5: results file exists; use --overwrite .* or --resume"):
        ResultsWriter.create(path, **layout())
    assert path.read_bytes() == before
    assert issubclass(ResultsFileError, InputError)  # the CLI's exit code 2
    write(path, records(n=3, seed=5), overwrite=True)
    assert read_results(path).n_frames == 3
    (tmp_path / "folder.h5").mkdir()
    with pytest.raises(ResultsFileError, match="not a file"):
        ResultsWriter.create(tmp_path / "folder.h5", **layout(), overwrite=True)
    # Parent folders are created.
    write(tmp_path / "a" / "b" / "run.h5", records(n=1))


def test_resume_refuses_a_complete_file(tmp_path):
    path = write(tmp_path / "done.h5", records(n=2))
    before = path.read_bytes()
    with pytest.raises(ResultsFileError, match=r"done\.h5: the run is complete \(2 frames\); nothing to resume"):
        ResultsWriter.resume(path)
    assert path.read_bytes() == before


def test_resume_refuses_another_config_naming_what_differs(tmp_path):
    path = write(tmp_path / "run.h5", records(n=2), complete=False)
    before = path.read_bytes()
    other = CONFIG.replace("particles: 100", "particles: 200").replace("seed: 7", "seed: 8")
    with pytest.raises(ResultsFileError, match=r"config differs.*human\.particles: file has 100, this run has 200"
                                               r".*seed: file has 7, this run has 8"):
        ResultsWriter.resume(path, config_yaml=other)
    with pytest.raises(ResultsFileError, match=r"output: in this run's config, not in the file"):
        ResultsWriter.resume(path, config_yaml=CONFIG + "output: x.h5\n")
    with pytest.raises(ResultsFileError, match=r"written by hoitrack 0\.1\.0, this is 9\.9"):
        ResultsWriter.resume(path, version="9.9")
    assert path.read_bytes() == before  # refusals change nothing
    # The same config written differently (flow style, key order) is the same config.
    same = "seed: 7\nhuman: {layers: 10, particles: 100}\ncapture: /data/walk_stick\n"
    ResultsWriter.resume(path, config_yaml=same).close()
    assert read_results(path, allow_incomplete=True).n_frames == 2


def test_resume_refuses_other_schema_versions_and_non_results(tmp_path):
    path = write(tmp_path / "run.h5", records(n=2), complete=False)
    with h5py.File(path, "a") as f:
        f.attrs["schema_version"] = 2
    with pytest.raises(ResultsFileError, match="schema version 2 is newer"):
        ResultsWriter.resume(path)
    gt = results.write_groundtruth(
        tmp_path / "gt.h5", frames=np.arange(2), human_pose=np.zeros((2, 40)), param_names=PARAM_NAMES,
        joints=np.zeros((2, 15, 3)), joint_names=JOINT_NAMES, object_pose=None, object_param_names=None,
        object_matrix=None, contact=np.full((2, 2), np.nan))
    with pytest.raises(ResultsFileError, match="no 'frames_written' root attribute: not a tracking results file"):
        ResultsWriter.resume(gt)
    with pytest.raises(ResultsFileError, match="nothing.h5: no such file"):
        ResultsWriter.resume(tmp_path / "nothing.h5")


# ---- read errors ---------------------------------------------------------------------------


def test_not_hdf5_or_not_results(tmp_path):
    with pytest.raises(ResultsFileError, match=r"nothing\.h5: no such file"):
        read_results(tmp_path / "nothing.h5")
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    with pytest.raises(ResultsFileError, match=r"junk\.h5: not an HDF5 file"):
        read_results(junk)
    plain = tmp_path / "plain.h5"
    with h5py.File(plain, "w") as f:
        f["frames"] = np.arange(3)
    with pytest.raises(ResultsFileError, match=r"plain\.h5: no 'schema_version' root attribute"):
        read_results(plain)


@pytest.mark.parametrize("value, match", [(99, "schema version 99 is newer than this hoitrack reads"),
                                          (0, "root attribute 'schema_version' is 0, not a schema version"),
                                          ("1", "root attribute 'schema_version' is '1', not a schema version")])
def test_wrong_schema_version(tmp_path, value, match):
    path = write(tmp_path / "run.h5", records(n=2))
    with h5py.File(path, "a") as f:
        f.attrs["schema_version"] = value
    with pytest.raises(ResultsFileError, match=rf"run\.h5: {match}"):
        read_results(path)


@pytest.mark.parametrize("dataset", ["frames", "object/pose", "object/matrix", "object/ess", "object/error",
                                     "human/pose", "human/joints", "human/contact", "human/contact_prob",
                                     "human/status", "human/ess", "human/rejections", "eval/error",
                                     "eval/error_per_view", "baseline/human/pose", "baseline/eval/error"])
def test_missing_dataset_is_named(tmp_path, dataset):
    path = write(tmp_path / "run.h5", records(n=2, runs=("", "baseline")), runs=("", "baseline"))
    with h5py.File(path, "a") as f:
        del f[dataset]
    with pytest.raises(ResultsFileError, match=rf"run\.h5: dataset /{dataset} is missing"):
        read_results(path)


@pytest.mark.parametrize("group", ["baseline", "baseline/eval", "human"])
def test_missing_group_is_named(tmp_path, group):
    path = write(tmp_path / "run.h5", records(n=2, runs=("", "baseline")), runs=("", "baseline"))
    with h5py.File(path, "a") as f:
        del f[group]
    with pytest.raises(ResultsFileError, match=r"run\.h5: group /(baseline/)?(human|eval) is missing"):
        read_results(path)


def test_malformed_contents_are_named(tmp_path):
    def broken(edit):
        path = write(tmp_path / "run.h5", records(n=3), overwrite=True)
        with h5py.File(path, "a") as f:
            edit(f)
        return path

    def replace(f, name, data):
        del f[name]
        f[name] = data

    cases = [
        (lambda f: f["human/joints"].resize(2, axis=0), "/human/joints has 2 rows, 'frames_written' says 3"),
        (lambda f: replace(f, "human/contact", np.zeros((3, 3))),
         r"/human/contact has shape \(3, 3\), expected \(F, 2\)"),
        (lambda f: replace(f, "eval/error", np.zeros((3, 1))), r"/eval/error has shape \(3, 1\), expected \(F,\)"),
        (lambda f: f["human/pose"].attrs.__delitem__("names"), "/human/pose has no 'names' attribute"),
        (lambda f: f["object/pose"].attrs.__setitem__("names", ["a"] * 6), "/object/pose attribute 'names' disagrees"),
        (lambda f: f.attrs.__delitem__("views"), "root attribute 'views' is missing"),
        (lambda f: f.attrs.__delitem__("config"), "root attribute 'config' is missing"),
        (lambda f: f.attrs.__setitem__("frames_written", -1), "'frames_written' is -1"),
    ]
    for edit, match in cases:
        with pytest.raises(ResultsFileError, match=rf"run\.h5: .*{match}"):
            read_results(broken(edit))


def test_incomplete_run_is_refused_unless_allowed(tmp_path):
    path = write(tmp_path / "run.h5", records(n=4), complete=False)
    with pytest.raises(ResultsFileError, match=r"run\.h5: incomplete run: 4 frames written through frame 103 "
                                               r"\(interrupted\?\); 'hoitrack track CONFIG --resume' continues it"):
        read_results(path)
    assert read_results(path, allow_incomplete=True).n_frames == 4
    # Rows past frames_written (a row being written when the run stopped) are never read.
    with h5py.File(path, "a") as f:
        f.attrs["frames_written"] = 2
    res = read_results(path, allow_incomplete=True)
    assert res.n_frames == 2 and res.human.pose.shape == (2, 40)


# ---- bad input to the writer ---------------------------------------------------------------


def test_append_checks_the_record_whole_before_writing(tmp_path):
    good = records(n=2)
    cases = [
        (dict(pose=np.zeros(39)), r"runs\[''\]\.pose must have shape \(40,\), got \(39,\)"),
        (dict(joints=np.zeros((15, 2))), r"runs\[''\]\.joints must have shape \(15, 3\)"),
        (dict(error_per_view=np.zeros(3)), r"runs\[''\]\.error_per_view must have shape \(4,\)"),
        (dict(contact=np.zeros(3)), r"runs\[''\]\.contact must have shape \(2,\)"),
        (dict(rejections=-1), r"rejections must be >= 0"),
        (dict(ess="many"), r"runs\[''\]\.ess must be a number"),
        (dict(error="0.5"), r"runs\[''\]\.error must be a number"),
        (dict(pose=None), r"pose and joints are required"),
    ]
    path = tmp_path / "run.h5"
    with ResultsWriter.create(path, **layout()) as writer:
        writer.append(good[0])
        for change, match in cases:
            fields = {**good[1].runs[""].__dict__, **change}
            rec = FrameRecord(frame=101, runs={"": RunRecord(**fields)}, object_pose=good[1].object_pose,
                              object_matrix=good[1].object_matrix)
            with pytest.raises(ValueError, match=match):
                writer.append(rec)
        with pytest.raises(ValueError, match=r"object_matrix must have shape \(4, 4\)"):
            writer.append(FrameRecord(frame=101, runs=good[1].runs, object_pose=np.zeros(6), object_matrix=np.eye(3)))
        with pytest.raises(ValueError, match="object_pose and object_matrix are required"):
            writer.append(FrameRecord(frame=101, runs=good[1].runs))
        with pytest.raises(ValueError, match="does not follow"):
            writer.append(good[0])
        with pytest.raises(ValueError, match="runs must be a mapping"):
            FrameRecord(frame=101, runs=good[1].runs[""])
        assert writer.frames_written == 1
        writer.append(good[1])
        writer.close(complete=True)
    assert_rows_equal(read_results(path), good)  # the refused records left no trace
    with pytest.raises(ValueError, match="closed"):
        writer.append(good[1])


@pytest.mark.parametrize("change, match", [
    (dict(param_names=["a", "a"]), "param_names: duplicate names a"),
    (dict(object_param_names=["x"] * 5), "object_param_names: 5 names, expected 6"),
    (dict(heldout_views=["cam9"]), "heldout_views: cam9 not among views"),
    (dict(views="cam0"), "views must be a sequence"),
    (dict(runs=("", "human")), "runs: 'human' is not a valid run name"),
    (dict(runs=()), "runs must be non-empty"),
    (dict(seed=1.5), "seed must be an int"),
    (dict(config_yaml=None), "config_yaml"),
])
def test_create_checks_its_arguments_before_making_a_file(tmp_path, change, match):
    with pytest.raises(ValueError, match=match):
        ResultsWriter.create(tmp_path / "r.h5", **layout(**change))
    assert not (tmp_path / "r.h5").exists()


def test_empty_heldout_views(tmp_path):
    # A run on every view has nothing to hold out: Eq. 7 is NaN, the file says which views it used.
    path = write(tmp_path / "r.h5", records(n=2), heldout_views=[])
    res = read_results(path)
    assert res.heldout_views == ()
    with h5py.File(path, "r") as f:
        assert "views" not in f["eval/error"].attrs


# ---- checkpoints: the state handed back on resume -----------------------------------------------


def test_resume_hands_back_the_checkpoint_of_the_last_row(tmp_path):
    recs = records()
    path = tmp_path / "run.h5"
    with ResultsWriter.create(path, **layout()) as writer:
        for i, rec in enumerate(recs[:3]):
            writer.append(rec, checkpoint={"human.particles": np.full((4, 3), float(i)), "human.weights": np.ones(4)})
    resumed = ResultsWriter.resume(path)
    state = resumed.checkpoint
    assert set(state) == {"human.particles", "human.weights"}
    np.testing.assert_array_equal(state["human.particles"], np.full((4, 3), 2.0))  # the third row's
    resumed.close()
    # A reader sees the schema's results only; the checkpoint is beside them.
    assert_rows_equal(read_results(path, allow_incomplete=True), recs[:3])


def test_a_checkpoint_killed_half_way_leaves_the_previous_rows_state(tmp_path, monkeypatch):
    # Slots alternate: the fourth row's checkpoint goes to slot 1 (frame tag -1 while it is
    # written); if the write dies there, the row is not counted and slot 0 still holds the
    # state of row 3 -- which is what resume must hand back.
    recs = records()
    path = tmp_path / "run.h5"
    writer = ResultsWriter.create(path, **layout())
    for i, rec in enumerate(recs[:3]):
        writer.append(rec, checkpoint={"state": np.full(5, float(i))})
    original = h5py.Dataset.__setitem__

    def failing(self, key, value):
        if self.name.startswith("/checkpoint/"):
            raise OSError("killed")
        original(self, key, value)

    monkeypatch.setattr(h5py.Dataset, "__setitem__", failing)
    with pytest.raises(OSError, match="killed"):
        writer.append(recs[3], checkpoint={"state": np.full(5, 3.0)})
    monkeypatch.undo()
    writer.close()
    resumed = ResultsWriter.resume(path)
    assert resumed.frames_written == 3
    np.testing.assert_array_equal(resumed.checkpoint["state"], np.full(5, 2.0))
    resumed.close()


def test_no_checkpoint_reads_as_none(tmp_path):
    path = write(tmp_path / "run.h5", records()[:2], complete=False)
    resumed = ResultsWriter.resume(path)
    assert resumed.checkpoint is None
    resumed.close()


# ---- run labels and the bootstrap's views (issue 19, items 5-6) ------------------------------


def test_run_labels_and_init_views_are_root_attributes(tmp_path):
    path = write(tmp_path / "alone.h5", records(with_object=False), with_object=False, run_labels=("human",),
                 init_views=("cam0",))
    with h5py.File(path, "r") as f:  # plain h5py sees what the run is and where frame 0 came from
        assert [v.decode() if isinstance(v, bytes) else v for v in f.attrs["run_labels"]] == ["human"]
        assert [v.decode() if isinstance(v, bytes) else v for v in f.attrs["init_views"]] == ["cam0"]
        assert list(f.attrs["runs"]) in ([""], [b""])  # the dataset paths are unchanged: /human/...
        assert "human/pose" in f
    res = read_results(path)
    assert res.label("") == "human" and res.run_named("human") == ""
    assert res.init_views == ("cam0",)
    with pytest.raises(KeyError, match="no 'object_context' run; the file has runs human"):
        res.run_named("object_context")


def test_compare_mode_labels_both_runs(tmp_path):
    path = write(tmp_path / "both.h5", records(runs=("", "baseline")), runs=("", "baseline"),
                 run_labels=("object_context", "baseline"))
    res = read_results(path)
    assert dict(res.run_labels) == {"": "object_context", "baseline": "baseline"}
    assert res.init_views == ()  # written, and empty: the first pose was read, not searched


def test_a_file_without_labels_reads_as_before(tmp_path):
    # A file written before the attributes: its main run was always called object_context.
    path = write(tmp_path / "old.h5", records(runs=("", "baseline")), runs=("", "baseline"))
    with h5py.File(path, "r+") as f:
        del f.attrs["run_labels"], f.attrs["init_views"]
    res = read_results(path)
    assert res.label("") == "object_context" and res.label("baseline") == "baseline"
    assert res.run_named("object_context") == "" and res.init_views is None


@pytest.mark.parametrize("labels, match", [
    (("human", "human"), "unique"), (("human",), "2 unique labels"), (("not a name", "baseline"), "identifiers"),
])
def test_bad_run_labels_are_refused(tmp_path, labels, match):
    with pytest.raises(ValueError, match=match):
        ResultsWriter.create(tmp_path / "bad.h5", **layout(runs=("", "baseline"), run_labels=labels))


def test_bad_run_labels_in_a_file_name_the_attribute(tmp_path):
    path = write(tmp_path / "old.h5", records())
    with h5py.File(path, "r+") as f:
        f.attrs["run_labels"] = np.array(["human", "baseline"], dtype=h5py.string_dtype())
    with pytest.raises(ResultsFileError, match="root attribute 'run_labels'"):
        read_results(path)


def test_init_views_must_be_views(tmp_path):
    with pytest.raises(ValueError, match="init_views: camX not among views"):
        ResultsWriter.create(tmp_path / "bad.h5", **layout(init_views=("camX",)))
