"""Frames per second of the whole tracking pipeline at the paper's settings on the sample data.

The pipeline of ``hoitrack track`` (:func:`hoitrack_cli.pipeline.run_plan`): per frame, read
the masks, the stick APF on 8 object views (500 particles, 10 layers), the human APF on one view
(100 particles, 10 layers) with contact constraints, Eq. 7 on every view, one results row with
its checkpoint. Measured on ``sample_data/walk_stick`` (406x306), frames ``[0, --frames)``, with
the command's threading policy (:mod:`hoitrack_cli.core.threads`, applied before NumPy and numba
start; a variable set in the environment is kept). ``--config configs/walk_stick_rig.yaml`` times
the 8-view human mode instead (the human on every view, with refinement); the first line says
which settings ran.

Figures (medians over ``--rounds``; rounds alternate the configurations so that a noisy,
shared machine slows each of them alike):

- ``track_frames_per_s``: the paper's tracker (object context, ``compare: false``), numba
  threads as configured (all cores by default), as ``hoitrack track`` runs it: the next
  frame's object filter on a worker thread while this frame's human filter runs
  (:class:`hoitrack_cli.pipeline._FramesAhead`; none on one thread);
- ``sequential_frames_per_s``: the same, frame after frame on one Python thread
  (``run_plan(lookahead=False)``), and ``lookahead_gain``, the ratio of the two;
- ``single_thread_frames_per_s``: the same on one numba thread (no worker), in the same rounds;
- ``ratio_vs_single_thread`` and ``parallel_efficiency`` (the ratio / the thread count);
- ``compare_frames_per_s``: ``compare: true`` (the baseline run in the same file, what the
  shipped configs do), default threads, with the worker;
- the stage breakdown of the ``sequential`` and the ``single_thread`` runs (one Python thread:
  the wrappers below attribute time to one stage at a time; the ``track`` and ``compare`` runs,
  whose stages overlap, are timed whole, without the wrappers), seconds per frame: the
  object filter, the human filter, inside the human filter the forward kinematics (every call,
  those of the contact proposals included) and the contact proposals (Eq. 4-6), the kernel's share (time inside
  the compiled overlap kernel that ``silhouette_errors`` calls, per outer stage), Eq. 7 (the
  estimates on every view), the HDF5 writes (row and checkpoint), and the rest (mask reading
  and decoding, Python between the stages);
- ``human_overhead_ratio``: the human stage's time per particle-view evaluation over the
  kernel's own time per evaluation in that stage (1.0 = nothing but the kernel).
- with ``--pyramid K [K ...]``: ``pyramidK_frames_per_s``, the ``sequential`` case with
  ``STAGE.pyramid_level=K`` for each stage of ``--pyramid-stages`` (default: object and human;
  coarse to fine, :mod:`hoitrack_cli.render.pyramid`), in the same rounds, its ratio to
  ``sequential_frames_per_s`` and its stage breakdown.

``--set KEY=VALUE`` (repeatable) overrides the config of every case, as ``hoitrack track --set``.

The stages are timed by wrapping the functions below for the timed runs only (time.perf_counter
around each call, or with ``--cpu`` the main thread's CPU clock, time.thread_time: on a loaded
machine the single-thread figures then compare between runs, while the default-thread ones miss
the workers' share; no code of the library changes). A wrapped name that no longer exists is
an error, not a silent zero. ``--no-stages`` times the runs without the wrappers.

Usage::

    python benchmarks/bench_track.py [--frames 20] [--rounds 3] [--config configs/walk_stick.yaml] [--capture DIR] [--threads N]
                                     [--cpu] [--no-stages] [--set KEY=VALUE ...] [--pyramid K [K ...]]
                                     [--pyramid-stages object human]
"""

from __future__ import annotations

from hoitrack_cli.core.threads import apply_thread_policy

THREAD_POLICY = apply_thread_policy()  # before numba is imported, as the CLI does

import argparse  # noqa: E402
import os  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numba  # noqa: E402

from hoitrack_cli import pipeline  # noqa: E402
from hoitrack_cli.io.config import load_config  # noqa: E402
from hoitrack_cli.io.results.runs import ResultsWriter  # noqa: E402
from hoitrack_cli.models import kinematic  # noqa: E402
from hoitrack_cli.render import spans  # noqa: E402
from hoitrack_cli.tracking import contact, tracker  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OUTER = ("object", "human", "eq7")
STAGES = ("object", "human", "kinematics", "contact", "kernel_object", "kernel_human", "eq7", "kernel_eq7",
          "hdf5", "other")


class StageClock:
    """Adds up the time (``clock``) of the pipeline's stages while active (a context manager).

    ``seconds[stage]`` and ``evaluations[outer stage]`` (particle-view evaluations the kernel
    did inside it). Outer stages (object, human, eq7) are exclusive of each other; kinematics,
    contact and the kernel are counted inside the outer stage running them.
    """

    def __init__(self, clock=time.perf_counter) -> None:
        self.clock = clock
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self.evaluations = dict.fromkeys(OUTER, 0)
        self._outer: list[str] = []
        self._patches: list[tuple[object, str, object]] = []

    def __enter__(self) -> "StageClock":
        self._wrap(tracker.ObjectFilter, "step", self._timed("object", outer=True))
        self._wrap(tracker.HumanFilter, "step", self._timed("human", outer=True))
        self._wrap(pipeline, "view_errors", self._timed("eq7", outer=True))
        self._wrap(contact.ConstrainedProposal, "__call__", self._timed("contact"))
        self._wrap(contact.ConstrainedProposal, "start_frame", self._timed("contact"))
        self._wrap(ResultsWriter, "append", self._timed("hdf5"))
        self._wrap(spans, "_overlap_kernel", self._kernel)
        self._wrap_everywhere(spans, "overlap_counts_views", self._counted)
        for name in ("forward_kinematics", "chain_kinematics"):
            self._wrap_everywhere(kinematic, name, self._timed("kinematics"))
        return self

    def __exit__(self, *exc) -> None:
        for owner, name, original in reversed(self._patches):
            setattr(owner, name, original)
        self._patches.clear()

    def _wrap(self, owner, name: str, make) -> None:
        original = getattr(owner, name, None)
        if original is None:
            raise AttributeError(f"bench_track: {owner!r} has no {name!r} to time; update StageClock")
        self._patches.append((owner, name, original))
        setattr(owner, name, make(original))

    def _wrap_everywhere(self, home, name: str, make) -> None:
        """Wrap ``home.name`` in every hoitrack_cli module that imported it by name."""
        original = getattr(home, name, None)
        if original is None:
            raise AttributeError(f"bench_track: {home.__name__} has no {name!r} to time; update StageClock")
        bound = [m for key, m in list(sys.modules.items())
                 if key.startswith("hoitrack_cli") and getattr(m, name, None) is original]
        for module in bound:
            self._wrap(module, name, make)

    def _timed(self, stage: str, outer: bool = False):
        def make(original):
            def timed(*args, **kwargs):
                if outer:
                    self._outer.append(stage)
                start = self.clock()
                try:
                    return original(*args, **kwargs)
                finally:
                    self.seconds[stage] += self.clock() - start
                    if outer:
                        self._outer.pop()
            return timed
        return make

    def _kernel(self, original):
        """The compiled kernel's own time, per outer stage."""
        def timed(*args):
            start = self.clock()
            try:
                return original(*args)
            finally:
                if self._outer:
                    self.seconds[f"kernel_{self._outer[-1]}"] += self.clock() - start
        return timed

    def _counted(self, original):
        """Particle-view evaluations (the (P, C) counts' size), per outer stage."""
        def counted(*args, **kwargs):
            inter, area = original(*args, **kwargs)
            if self._outer:
                self.evaluations[self._outer[-1]] += inter.size
            return inter, area
        return counted


def bench_plan(config: Path, capture: Path | None, frames: int, compare: bool, out: Path,
               extra: tuple[str, ...] = ()) -> pipeline.RunPlan:
    """The run of ``config`` over frames ``[0, frames)`` (``capture``: another capture folder)."""
    overrides = [*([f"capture={capture}"] if capture is not None else []), f"frames.stop={frames}",
                 f"compare={'true' if compare else 'false'}", f"output={out}", *extra]
    return pipeline.plan_run(load_config(config, overrides))


def run_once(config: Path, capture: Path | None, frames: int, compare: bool, out: Path, threads: int, timed: bool,
             clock=time.perf_counter, extra: tuple[str, ...] = (), lookahead: bool = True
             ) -> tuple[float, dict[str, float], dict[str, float]]:
    """Seconds per frame of one run, its stage seconds per frame and evaluations per frame
    (``extra``: more ``KEY=VALUE`` config overrides; ``lookahead``: :func:`pipeline.run_plan`'s)."""
    plan = bench_plan(config, capture, frames, compare, out, extra)
    numba.set_num_threads(threads)
    stage_clock = StageClock(clock)
    if timed:
        stage_clock.__enter__()
    try:
        start = clock()
        pipeline.run_plan(plan, overwrite=True, lookahead=lookahead)
        seconds = clock() - start
    finally:
        stage_clock.__exit__(None, None, None)
    stages = {k: v / frames for k, v in stage_clock.seconds.items()}
    stages["other"] = seconds / frames - sum(stages[k] for k in ("object", "human", "eq7", "hdf5"))
    return seconds / frames, stages, {k: v / frames for k, v in stage_clock.evaluations.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--config", type=Path, default=REPO / "configs" / "walk_stick.yaml",
                        help="the run config (default: walk_stick at the paper's settings; "
                             "configs/walk_stick_rig.yaml: the 8-view human mode)")
    parser.add_argument("--capture", type=Path, default=None, help="another capture folder for the config")
    parser.add_argument("--threads", type=int, default=numba.config.NUMBA_NUM_THREADS)
    parser.add_argument("--no-stages", action="store_true", help="time the runs without the stage wrappers")
    parser.add_argument("--cpu", action="store_true",
                        help="the main thread's CPU time (time.thread_time) instead of wall time: for comparing "
                             "the single-thread figures on a loaded machine (the default-thread ones then miss "
                             "the workers' share)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a config override for every case (repeatable)")
    parser.add_argument("--pyramid", type=int, nargs="+", default=[], metavar="K",
                        help="also time the sequential case with each stage's pyramid_level=K")
    parser.add_argument("--pyramid-stages", nargs="+", choices=("object", "human"), default=["object", "human"])
    args = parser.parse_args()
    capture = None if args.capture is None else args.capture.resolve()
    config = args.config.resolve()
    clock = time.thread_time if args.cpu else time.perf_counter

    base = tuple(args.set)
    # (compare, threads, overrides, lookahead); the stage wrappers time the one-Python-thread cases only
    cases = {"track": (False, args.threads, base, True), "sequential": (False, args.threads, base, False),
             "single_thread": (False, 1, base, False), "compare": (True, args.threads, base, True)}
    for level in args.pyramid:
        cases[f"pyramid{level}"] = (False, args.threads, base + tuple(
            f"{stage}.pyramid_level={level}" for stage in args.pyramid_stages), False)
    per_frame = {name: [] for name in cases}
    stages = {name: {k: [] for k in STAGES} for name in cases}
    evaluations: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.h5"
        for extra in dict.fromkeys(case[2] for case in cases.values()):  # load the numba caches
            run_once(config, capture, min(2, args.frames), False, out, args.threads, False, extra=extra)
        for _ in range(args.rounds):
            for name, (compare, threads, extra, lookahead) in cases.items():
                timed = not args.no_stages and not lookahead
                seconds, stage, evaluations[name] = run_once(config, capture, args.frames, compare, out, threads,
                                                             timed, clock, extra, lookahead)
                per_frame[name].append(seconds)
                for key in STAGES:
                    stages[name][key].append(stage[key])
    numba.set_num_threads(args.threads)

    fps = {name: 1.0 / statistics.median(values) for name, values in per_frame.items()}
    ratio = fps["track"] / fps["single_thread"]
    env = {k: os.environ.get(k) for k in ("NUMBA_THREADING_LAYER", "OMP_WAIT_POLICY", "NUMBA_NUM_THREADS",
                                          "OPENBLAS_NUM_THREADS")}
    print(f"# {platform.processor() or platform.machine()}, numba {numba.__version__}, layer "
          f"{numba.threading_layer()}, threads {args.threads}, env {env} (set by the policy: {THREAD_POLICY}); "
          f"{'main-thread CPU' if args.cpu else 'wall'} time; "
          f"load average {os.getloadavg()[0]:.2f}")
    plan = bench_plan(config, capture, args.frames, False, Path(tempfile.gettempdir()) / "bench_plan.h5", base)
    cfg = plan.config
    print(f"# {config.name} on {plan.capture.root.name}, frames [0, {args.frames}), {args.rounds} rounds (medians); "
          f"object {len(plan.object_views)} views x {cfg.object.particles} particles x {cfg.object.layers} layers; "
          f"human {len(plan.human_views)} view(s) x {cfg.human.particles} particles x {cfg.human.layers} layers, "
          f"refine {cfg.human.refine.steps} steps")
    print(f"track_frames_per_s: {fps['track']:.3f}")
    print(f"sequential_frames_per_s: {fps['sequential']:.3f}")
    print(f"lookahead_gain: {fps['track'] / fps['sequential']:.3f}")
    print(f"single_thread_frames_per_s: {fps['single_thread']:.3f}")
    print(f"ratio_vs_single_thread: {ratio:.3f}")
    print(f"parallel_efficiency: {ratio / args.threads:.3f}")
    print(f"compare_frames_per_s: {fps['compare']:.3f}")
    pyramids = [name for name in cases if name.startswith("pyramid")]
    if base:
        print(f"# every case with --set {' '.join(base)}")
    for name in pyramids:
        print(f"# {name}: the sequential case with {' '.join(cases[name][2][len(base):])}")
        print(f"{name}_frames_per_s: {fps[name]:.3f}")
        print(f"{name}_vs_sequential_ratio: {fps[name] / fps['sequential']:.3f}")
    if args.no_stages:
        return
    for name in ("sequential", "single_thread", *pyramids):
        median = {k: statistics.median(v) for k, v in stages[name].items()}
        print(f"# stages, {name} runs, s per frame (kernel and kinematics/contact are inside their outer stage)")
        for key in STAGES:
            print(f"{name}.{key}_s_per_frame: {median[key]:.4f}")
        human_evals = evaluations[name]["human"]
        print(f"{name}.human_evaluations_per_frame: {human_evals:.0f}")
        if median["kernel_human"] > 0:
            print(f"{name}.human_us_per_evaluation: {1e6 * median['human'] / human_evals:.1f}")
            print(f"{name}.kernel_human_us_per_evaluation: {1e6 * median['kernel_human'] / human_evals:.1f}")
            print(f"{name}.human_overhead_ratio: {median['human'] / median['kernel_human']:.2f}")


if __name__ == "__main__":
    main()
