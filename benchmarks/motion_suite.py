"""The motion suite (issue 16): varied motion tracked with 8, 4 and 1 views, from the truth and from the bootstrap.

Synthesises, into a temporary folder, captures of DeepMimic clips (``hoitrack synth motion``, no
stick), ``pick_up`` and the paper's three sequences for each seed, and tracks each with the
shipped configs of each mode (the public pipeline: ``plan_run`` / ``run_plan``):

- ``8``: ``configs/<seq>_rig.yaml`` (human on all views, ``heldout: none``);
- ``4``: ``configs/<seq>_rig4.yaml`` (cam0, cam2, cam4, cam6; the other four held out);
- ``1``: ``configs/<seq>.yaml`` (the paper's one view, cam0).

``--frames`` frames are tracked (a clip that is shorter and does not loop: all of it; ``grasp``
and ``stick_trick`` are made with at least 31). ``pick_up`` is made with ``--pick-up-frames``
frames (default 120, ``hoitrack synth pick_up``'s default: the squat takes 16 frames, about half
a second at 30 fps) and tracked whole; fewer compress its phases (at 40 frames the squat takes 5
frames, a sixth of a second: faster than a person squats, and no mode followed it). ``<seq>`` is the sequence itself for the paper's three and ``walk_stick`` for the others (the
clips have no stick: ``views.object: []``). Every run gets ``compare: false``, ``init`` from the
ground truth (``gt``) or ``init: {bootstrap: {}}`` (``bootstrap``), ``frames.stop``, ``seed`` and
any ``--set`` overrides. Each is evaluated with :func:`hoitrack_cli.evaluation.evaluate.load_evaluation`.

Figures (one table; a row per sequence, mode and init, frames pooled over the seeds):

- joint error: the per-frame mean 3D error over body40's points (``joint_error_mm.all`` of
  ``hoitrack evaluate``), its mean, median, 95th percentile and maximum over frames, mm;
- lost: the fraction of frames whose joint error exceeds 150 mm;
- torso / arms / hands / legs: the mean per limb group (:data:`JOINT_GROUPS`), mm;
- contact: the fraction of frames whose contact state is right, left / right hand, and the grasp
  lag (frames from the first true grasp to its detection; ``-`` no grasp in the truth, ``never``
  not detected), median over seeds; only for sequences with a stick;
- fps: frames tracked per second of the whole pipeline (``run_plan``'s summary; with the
  bootstrap its search of frame 0 is included), median.

Rows ``ALL`` give the medians over the sequences of each mode and init. Per-run figures go to
``--out`` (``.csv`` and ``.json``).

    python benchmarks/motion_suite.py                       # the full suite (hours on 2 cores)
    python benchmarks/motion_suite.py --quick               # 2 sequences, 10 frames, seed 0, gt init
    python benchmarks/motion_suite.py --clips walk kick pick_up --modes 8 4 --inits gt --frames 30 --seeds 0
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from hoitrack_cli.core.errors import InputError  # noqa: E402
from hoitrack_cli.evaluation.evaluate import JOINT_GROUPS, format_table, load_evaluation  # noqa: E402
from hoitrack_cli.io.config import RunConfig, apply_overrides, config_from_dict, read_yaml_mapping  # noqa: E402
from hoitrack_cli.pipeline import plan_run, run_plan  # noqa: E402
from hoitrack_cli.synth.masks import noise_from_level  # noqa: E402
from hoitrack_cli.synth.motion import PICK_UP_DEFAULT_FRAMES, PICK_UP_MIN_FRAMES  # noqa: E402
from hoitrack_cli.synth.scenarios import make_sequence, synthetic_rig  # noqa: E402
from hoitrack_cli.synth.writer import write_synthetic_capture  # noqa: E402

MOCAP = REPO.parent / "shared" / "mocap" / "deepmimic"
# Short name -> DeepMimic clip (those of ../shared/mocap/deepmimic/).
CLIPS = {
    "walk": "humanoid3d_walk.txt", "run": "humanoid3d_run.txt", "jump": "humanoid3d_jump.txt",
    "dance_a": "humanoid3d_dance_a.txt", "dance_b": "humanoid3d_dance_b.txt", "punch": "humanoid3d_punch.txt",
    "kick": "humanoid3d_kick.txt", "spin": "humanoid3d_spin.txt", "spinkick": "humanoid3d_spinkick.txt",
    "getup_faceup": "humanoid3d_getup_faceup.txt", "getup_facedown": "humanoid3d_getup_facedown.txt",
    "crawl": "humanoid3d_crawl.txt", "roll": "humanoid3d_roll.txt", "cartwheel": "humanoid3d_cartwheel.txt",
    "backflip": "humanoid3d_backflip.txt", "turn_left": "turn_left0.txt", "turn_right": "turn_right0.txt",
}  # fmt: skip
PAPER = ("walk_stick", "grasp", "stick_trick")
SCRIPTED = PAPER + ("pick_up",)
DEFAULT_CLIPS = ("walk", "run", "jump", "dance_a", "punch", "kick", "spin", "getup_faceup", "pick_up") + PAPER
MODES = {"8": "{seq}_rig.yaml", "4": "{seq}_rig4.yaml", "1": "{seq}.yaml"}
INITS = {"gt": {"pose": "groundtruth"}, "bootstrap": {"bootstrap": {}}}
LOST_MM = 150.0
QUICK = {"clips": ["walk", "pick_up"], "frames": 10, "pick_up_frames": PICK_UP_MIN_FRAMES, "seeds": [0],
         "modes": ["8", "4", "1"], "inits": ["gt"]}


def synthesise(name: str, seed: int, frames: int, root: Path, pick_up_frames: int = PICK_UP_DEFAULT_FRAMES) -> Path:
    """Write the capture of one sequence and seed under ``root``; returns its folder."""
    folder = root / (f"pick_up{pick_up_frames}_seed{seed}" if name == "pick_up" else f"{name}_seed{seed}")
    if (folder / "groundtruth.h5").is_file():
        return folder
    if name in SCRIPTED:
        minimum = {"grasp": 31, "stick_trick": 31}.get(name, 2)
        n = pick_up_frames if name == "pick_up" else max(frames, minimum)
        sequence = make_sequence(name, frames=n, seed=seed, mocap=MOCAP / CLIPS["walk"])
        command = f"hoitrack synth {name} -o {folder.name} --seed {seed} --frames {n}"
    else:
        clip = MOCAP / CLIPS[name]
        try:  # a looping clip is looped to the frames asked for
            sequence = make_sequence("motion", seed=seed, mocap=clip, stick="none", frames=frames)
        except InputError:  # one that does not loop and is shorter: all of it
            sequence = make_sequence("motion", seed=seed, mocap=clip, stick="none")
        n = sequence.n_frames
        command = f"hoitrack synth motion --mocap {clip.name} --stick none -o {folder.name} --seed {seed} --frames {n}"
    rig = synthetic_rig(8, (406, 306), 0)
    write_synthetic_capture(folder, sequence, rig, noise_from_level("medium"), seed=seed,
                            attrs={"scenario": sequence.scenario, "seed": seed, "noise": "medium", "command": command})
    return folder


def run_config(name: str, mode: str, init: str, capture: Path, output: Path, frames: int, seed: int,
               overrides: list[str]) -> RunConfig:
    """The shipped config of the mode, pointed at the synthetic capture."""
    template = REPO / "configs" / MODES[mode].format(seq=name if name in PAPER else "walk_stick")
    data = read_yaml_mapping(template)
    shipped = data.get("init") or {}
    # the start is the suite's (truth or bootstrap); the rest of init (shape) the shipped config's
    data.update(capture=str(capture), output=str(output), compare=False, seed=seed,
                init={**{k: v for k, v in shipped.items() if k == "shape"}, **INITS[init]},
                frames={"start": 0, "stop": frames})
    if name not in SCRIPTED:
        data["views"] = {**data["views"], "object": []}
    data = apply_overrides(data, overrides, RunConfig)
    return config_from_dict(data, base_dir=template.parent, source=str(template))


def track_one(name: str, mode: str, init: str, capture: Path, out_dir: Path, frames: int, seed: int,
              overrides: list[str]) -> dict:
    """Track and evaluate one run; returns its figures (JSON-ready)."""
    output = out_dir / f"{name}_seed{seed}_{mode}v_{init}.h5"
    length = len(list((capture / "cam0" / "silhouette").glob("*.png")))
    # A short clip: all of it; pick_up: all of it too (its phases span its frames).
    frames = length if name == "pick_up" else min(frames, length)
    plan = plan_run(run_config(name, mode, init, capture, output, frames, seed, overrides))
    started = time.perf_counter()
    summary = run_plan(plan, overwrite=True)
    seconds = time.perf_counter() - started
    evaluation = load_evaluation(output)
    run = evaluation.main
    errors = run.joint_error
    row = {"sequence": name, "seed": seed, "mode": mode, "init": init, "frames": int(errors["all"].shape[0]),
           "seconds": round(seconds, 2), "fps": summary["frames_per_s"], "per_frame_mm": errors["all"].tolist()}
    row.update({f"{group}_mm": float(np.mean(errors[group])) for group in ("all", *JOINT_GROUPS)})
    has_stick = name in SCRIPTED
    for k, hand in enumerate(("left", "right")):
        row[f"contact_{hand}"] = float(run.contact_accuracy[k]) if has_stick else None
        lag = run.detection_lag[k] if has_stick else None
        row[f"lag_{hand}"] = lag
        row[f"grasp_{hand}"] = bool(has_stick and truth_grasps(evaluation.truth_contact[:, k]))
    return row


def truth_grasps(contact: np.ndarray) -> bool:
    """Whether a hand's true contact (F,) (NaN = free) goes from free to held: a lag of None then
    means the grasp was never detected."""
    held = np.isfinite(contact)
    return bool(np.any(held[1:] & ~held[:-1]))


def aggregate(rows: list[dict]) -> dict:
    """One table row's figures from the runs of a sequence, mode and init (frames pooled over seeds)."""
    pooled = np.concatenate([np.asarray(r["per_frame_mm"]) for r in rows])
    out = {"mean": float(pooled.mean()), "median": float(np.median(pooled)), "p95": float(np.percentile(pooled, 95)),
           "max": float(pooled.max()), "lost": float((pooled > LOST_MM).mean()),
           "fps": _median([r["fps"] for r in rows]), "runs": len(rows)}
    out.update({g: float(np.mean([r[f"{g}_mm"] for r in rows])) for g in JOINT_GROUPS})
    for hand in ("left", "right"):
        out[f"contact_{hand}"] = _median([r[f"contact_{hand}"] for r in rows])
        lags = [r[f"lag_{hand}"] for r in rows]
        out[f"lag_{hand}"] = _median(lags) if any(v is not None for v in lags) else None
        out[f"lag_{hand}_never"] = sum(1 for r in rows if r[f"grasp_{hand}"] and r[f"lag_{hand}"] is None)
    return out


def _median(values) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.median(values)) if values else None


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def table(rows: list[dict], sequences: list[str], modes: list[str], inits: list[str]) -> str:
    header = ["sequence", "views", "init", "mean", "median", "p95", "max", "lost", "torso", "arms", "hands", "legs",
              "contact L/R", "lag L/R", "fps"]
    lines, per_mode = [], {}
    for name in sequences:
        for mode in modes:
            for init in inits:
                runs = [r for r in rows if (r["sequence"], r["mode"], r["init"]) == (name, mode, init)]
                if not runs:
                    continue
                a = aggregate(runs)
                per_mode.setdefault((mode, init), []).append(a)
                lines.append(_line(name, mode, init, a))
    for (mode, init), items in per_mode.items():
        lines.append(_line("ALL (median)", mode, init, {key: _median([i[key] for i in items]) for key in items[0]}))
    return format_table(header, lines)


def _line(name: str, mode: str, init: str, a: dict) -> list[str]:
    contact = "-" if a["contact_left"] is None else f"{a['contact_left']:.2f}/{a['contact_right']:.2f}"
    lag = "/".join(_lag(a.get(f"lag_{h}"), a.get(f"lag_{h}_never")) for h in ("left", "right"))
    return [name, mode, init, *(_fmt(a[k], ".0f") for k in ("mean", "median", "p95", "max")), _fmt(a["lost"], ".2f"),
            *(_fmt(a[g], ".0f") for g in JOINT_GROUPS), contact, lag, _fmt(a["fps"], ".2f")]


def _lag(value, never) -> str:
    if never:
        return f"never x{never:g}" if value is None else f"{value:g} (never x{never:g})"
    return "-" if value is None else f"{value:g}"


def write_outputs(rows: list[dict], out: Path) -> None:
    """OUT.json and OUT.csv, each written beside and then moved into place, so an interruption mid-write
    leaves the previous complete file."""
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_suffix(".json.partial")
    partial.write_text(json.dumps(rows, indent=1), encoding="utf-8")
    partial.replace(out.with_suffix(".json"))
    fields = [k for k in rows[0] if k != "per_frame_mm"] + ["p95_mm", "max_mm", "lost_frames"]
    partial = out.with_suffix(".csv.partial")
    with partial.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for r in rows:
            e = np.asarray(r["per_frame_mm"])
            writer.writerow({**{k: r[k] for k in fields[:-3]}, "p95_mm": float(np.percentile(e, 95)),
                             "max_mm": float(e.max()), "lost_frames": int((e > LOST_MM).sum())})
    partial.replace(out.with_suffix(".csv"))


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", nargs="+", choices=list(CLIPS) + list(SCRIPTED), default=None,
                        help=f"sequences (default: {' '.join(DEFAULT_CLIPS)})")
    parser.add_argument("--modes", nargs="+", choices=list(MODES), default=None, help="views: 8 4 1 (default all)")
    parser.add_argument("--inits", nargs="+", choices=list(INITS), default=None, help="gt bootstrap (default both)")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="default 0 1 2")
    parser.add_argument("--frames", type=int, default=None, help="frames tracked per run (default 30)")
    parser.add_argument("--pick-up-frames", type=int, default=None,
                        help=f"frames of pick_up, tracked whole (default {PICK_UP_DEFAULT_FRAMES}; at least "
                             f"{PICK_UP_MIN_FRAMES})")
    parser.add_argument("--quick", action="store_true", help=f"preset: {QUICK} (explicit options win)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="config override for every run (as hoitrack track --set), repeatable")
    parser.add_argument("--work-dir", type=Path, default=None, help="keep captures and results here "
                        "(default: a temporary folder, removed afterwards)")
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "motion_suite", help="per-run figures: "
                        "OUT.csv and OUT.json (default runs/motion_suite)")
    parser.add_argument("--resume", action="store_true", help="keep the runs already in OUT.json (from a suite "
                        "that was interrupted, with the same options) and run only the others")
    args = parser.parse_args(argv)
    preset = QUICK if args.quick else {"clips": list(DEFAULT_CLIPS), "frames": 30,
                                       "pick_up_frames": PICK_UP_DEFAULT_FRAMES, "seeds": [0, 1, 2],
                                       "modes": list(MODES), "inits": list(INITS)}
    for key, value in preset.items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    if args.frames < 2:
        parser.error("--frames must be at least 2")
    if args.pick_up_frames < PICK_UP_MIN_FRAMES:
        parser.error(f"--pick-up-frames must be at least {PICK_UP_MIN_FRAMES}")
    missing = [c for c in args.clips if c in CLIPS and not (MOCAP / CLIPS[c]).is_file()]
    if missing or (any(c in SCRIPTED for c in args.clips) and not (MOCAP / CLIPS["walk"]).is_file()):
        parser.error(f"mocap clips not found in {MOCAP}: {', '.join(missing) or CLIPS['walk']}")
    return args


def run_key(row: dict) -> tuple:
    return row["sequence"], row["seed"], row["mode"], row["init"]


def earlier_rows(args: argparse.Namespace) -> list[dict]:
    """With ``--resume``, the runs already in OUT.json (written after every run), so a suite that was
    interrupted goes on where it stopped instead of starting again."""
    path = args.out.with_suffix(".json")
    if not args.resume or not path.is_file():
        return []
    return json.loads(path.read_text(encoding="utf-8"))


def run_suite(args: argparse.Namespace, work: Path) -> list[dict]:
    rows = earlier_rows(args)
    done = {run_key(r) for r in rows}
    for name in args.clips:
        for seed in args.seeds:
            todo = [(m, i) for m in args.modes for i in args.inits if (name, seed, m, i) not in done]
            if not todo:
                continue
            capture = synthesise(name, seed, args.frames, work / "captures", args.pick_up_frames)
            for mode, init in todo:
                row = track_one(name, mode, init, capture, work / "runs", args.frames, seed, args.overrides)
                rows.append(row)
                write_outputs(rows, args.out)  # after every run: an interruption loses nothing finished
                print(f"{name} seed {seed} {mode} views {init}: mean {np.mean(row['per_frame_mm']):.0f} mm, "
                      f"{row['seconds']:.0f} s", file=sys.stderr, flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING)
    args = parse_args(argv)
    started = time.perf_counter()
    if args.work_dir is not None:
        rows = run_suite(args, args.work_dir)
    else:
        with tempfile.TemporaryDirectory(prefix="motion_suite_") as tmp:
            rows = run_suite(args, Path(tmp))
    if not rows:
        print("no runs", file=sys.stderr)
        return 1
    write_outputs(rows, args.out)
    print(f"motion suite: seeds {' '.join(map(str, args.seeds))}, {args.frames} frames, joint error = per-frame "
          f"mean over body40's points (mm), lost = fraction of frames > {LOST_MM:.0f} mm; frames pooled over seeds")
    print(table(rows, args.clips, args.modes, args.inits))
    print(f"wall time {time.perf_counter() - started:.0f} s; per-run figures: {args.out.with_suffix('.csv')}, "
          f"{args.out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
