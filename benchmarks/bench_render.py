"""Throughput of the silhouette likelihood kernel against a plain OpenCV renderer.

Measures particle-view evaluations per second: for P particles, the counts |D & D^| and |D^|
against one observed mask (everything Eq. 3 needs), for the 15-part body40 and for the stick, at
640x480 and 1624x1224. The baseline, measured in the same run on the same particles, renders
each particle with OpenCV the plain way: project the same outline polygons, ``cv2.fillConvexPoly``
each part into a cleared mask, then ``cv2.countNonZero`` of the mask and of its AND with the
observation. The baseline is handed the projected polygons for free (its projection is vectorised
numpy over all particles, not timed), so the ratio is a lower bound of the kernel's advantage.

Rates are **per thread**: the kernel runs on one numba thread (``{case}_evals_per_s``), then on
two (``{case}_evals_per_s_2_threads``, and ``{case}_parallel_efficiency`` = the two-thread rate
over twice the one-thread rate; omitted on a one-core machine); the baseline is single-threaded.
``{case}_ratio_vs_opencv`` is the one-thread kernel rate over the baseline's, round by round.
For the body, the mask pyramid (:mod:`hoitrack_cli.render.pyramid`) levels 1 and 2 are timed on
one thread in the same rounds: ``body_{res}_level{k}_evals_per_s`` and ``..._speedup`` (over
level 0, round by round). ``object_8_views_...`` times the object filter's layer (500 stick
particles x 8 views of 640x480) as one call of ``overlap_counts_views`` against eight calls of
``overlap_counts``, on the default threads.

Usage::

    python benchmarks/bench_render.py [--particles 500] [--rounds 9] [--repeats 5]

Prints a table, then ``name: value`` lines (medians over rounds) for scripts, among them
``body_640x480_evals_per_s`` and ``body_640x480_ratio_vs_opencv``.
"""

from __future__ import annotations

import argparse
import platform
import time

import cv2
import numba
import numpy as np

from hoitrack_cli.core.camera import camera_looking_at
from hoitrack_cli.models.body import body_model, standing_pose
from hoitrack_cli.models.kinematic import clamp_to_limits, forward_kinematics
from hoitrack_cli.models.stick import stick_model
from hoitrack_cli.render.pyramid import MaskPyramid, level_camera
from hoitrack_cli.render.spans import (
    DEFAULT_RING_POINTS,
    ObservedMask,
    overlap_counts,
    overlap_counts_views,
    render_masks,
)

RESOLUTIONS = {"640x480": (640, 480), "1624x1224": (1624, 1224)}
# A 60-degree horizontal field of view, the camera 4 m from the subject at chest height.
FOV_DEG = 60.0
CAMERA_CENTER = np.array([3800.0, 1200.0, 1500.0])
TARGET = np.array([0.0, 0.0, 900.0])
SHIFT_BITS = 4
SUBPIXEL = 1 << SHIFT_BITS


def make_particles(model_name: str, n: int, rng: np.random.Generator):
    """Particle part transforms (P, R, 4, 4), cones (R, 4) and a reference pose's transforms."""
    if model_name == "body":
        model = body_model()
        base = standing_pose(model)
        noise = np.zeros((n, model.n_params))
        noise[:, :3] = rng.normal(0.0, 30.0, (n, 3))
        noise[:, 3:] = rng.normal(0.0, 0.15, (n, model.n_params - 3))
    else:
        model = stick_model()
        base = np.array([0.0, 300.0, 1000.0, 0.3, np.pi / 2 - 0.2, 0.0])
        noise = np.concatenate([rng.normal(0.0, 20.0, (n, 3)), rng.normal(0.0, 0.05, (n, 3))], axis=1)
    params = clamp_to_limits(model, base + noise)
    rendered = model.rendered
    # Contiguous, as the tracker hands them over (one array per layer, scored in every view).
    transforms = np.ascontiguousarray(forward_kinematics(model, params)[:, rendered])
    reference = np.ascontiguousarray(forward_kinematics(model, base[None])[:, rendered])
    return transforms, model.cones[rendered], reference


def outline_polygons(camera, transforms, cones, ring_points):
    """Projected, hulled ring points of every part of every particle: a list (P) of lists (R) of polygons."""
    angles = 2.0 * np.pi * np.arange(ring_points) / ring_points
    circle = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (K, 2)
    polygons = []
    local = []
    for z0, z1, r0, r1 in cones:
        ends = [np.column_stack([r * circle, np.full(ring_points, z)]) for z, r in ((z0, r0), (z1, r1))]
        local.append(np.concatenate(ends))  # (2K, 3)
    local = np.stack(local)  # (R, 2K, 3)
    world = np.einsum("prij,rkj->prki", transforms[..., :3, :3], local) + transforms[:, :, None, :3, 3]
    pixels, _ = camera.project(world)  # (P, R, 2K, 2)
    # Sub-pixel vertices (4 fractional bits, cv2's ``shift``) so the baseline is not penalised
    # by rounding; fillConvexPoly still paints every pixel the outline touches.
    for particle in pixels:
        polygons.append([cv2.convexHull(np.round(part * SUBPIXEL).astype(np.int32)) for part in particle])
    return polygons


def opencv_counts(shape, polygons, observed_u8):
    """The baseline: fill each part, AND with the observation, count. Returns (inter, area)."""
    mask = np.zeros(shape, dtype=np.uint8)
    inter = np.empty(len(polygons), dtype=np.int64)
    area = np.empty(len(polygons), dtype=np.int64)
    for p, parts in enumerate(polygons):
        mask[:] = 0
        for polygon in parts:
            cv2.fillConvexPoly(mask, polygon, 255, cv2.LINE_8, SHIFT_BITS)
        area[p] = cv2.countNonZero(mask)
        inter[p] = cv2.countNonZero(cv2.bitwise_and(mask, observed_u8))
    return inter, area


def rate(fn, n_evals: int, repeats: int) -> float:
    """Evaluations per second of ``fn`` (``n_evals`` per call), the median of ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return n_evals / float(np.median(times))


def with_threads(n_threads: int, fn):
    """``fn`` run on ``n_threads`` numba threads (the setting restored after)."""
    def run():
        previous = numba.get_num_threads()
        numba.set_num_threads(n_threads)
        try:
            return fn()
        finally:
            numba.set_num_threads(previous)
    return run


def measure_case(camera, model_name, n_particles, rounds, repeats, rng, levels=()):
    """Kernel and baseline rates of one case, alternated round by round.

    The machine is shared and noisy: alternating the kernel (one thread, two threads, pyramid
    levels) and the baseline in rounds exposes all to the same disturbances, and the per-round
    ratios are much steadier than the rates alone. Returns a dict of medians over rounds, and
    the median relative difference of the rendered areas against the baseline's.
    """
    transforms, cones, reference = make_particles(model_name, n_particles, rng)
    observed_mask = render_masks(camera, reference, cones)[0]
    observed_mask = cv2.dilate(observed_mask.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    observed = ObservedMask.from_mask(observed_mask)
    pyramid = MaskPyramid.from_mask(observed_mask, n_levels=max(levels, default=0) + 1)
    polygons = outline_polygons(camera, transforms, cones, DEFAULT_RING_POINTS)
    observed_u8 = observed_mask.astype(np.uint8) * 255
    n_base = min(n_particles, 100)  # the baseline is slow; a subset gives its rate
    two_threads = numba.config.NUMBA_NUM_THREADS >= 2

    def kernel():
        return overlap_counts(camera, transforms, cones, observed)

    def baseline():
        return opencv_counts(observed_mask.shape, polygons[:n_base], observed_u8)

    timed = {"1": with_threads(1, kernel)}
    if two_threads:
        timed["2"] = with_threads(2, kernel)
    for k in levels:
        coarse, mask_k = level_camera(camera, k), pyramid.level(k)
        timed[f"level{k}"] = with_threads(1, lambda coarse=coarse, mask_k=mask_k: overlap_counts(
            coarse, transforms, cones, mask_k))
    for fn in timed.values():
        fn()  # compiles the kernel on a first run without a cache
    rates = {name: [] for name in timed}
    base_rates = []
    for _ in range(rounds):
        for name, fn in timed.items():
            rates[name].append(rate(fn, n_particles, repeats))
        base_rates.append(rate(baseline, n_base, 1))
    one, base = np.array(rates["1"]), np.array(base_rates)
    figures = {"evals_per_s": float(np.median(one)), "opencv_evals_per_s": float(np.median(base)),
               "ratio_vs_opencv": float(np.median(one / base))}
    if two_threads:
        figures["evals_per_s_2_threads"] = float(np.median(rates["2"]))
        figures["parallel_efficiency"] = float(np.median(np.array(rates["2"]) / (2.0 * one)))
    for k in levels:
        figures[f"level{k}_evals_per_s"] = float(np.median(rates[f"level{k}"]))
        figures[f"level{k}_speedup"] = float(np.median(np.array(rates[f"level{k}"]) / one))
    # Agreement check: both renderers must see about the same silhouettes.
    _, area_k = overlap_counts(camera, transforms[:n_base], cones, observed)
    _, area_b = baseline()
    figures["area_rel_diff_vs_opencv"] = float(np.median(np.abs(area_k - area_b) / np.maximum(area_b, 1)))
    return figures, cones.shape[0]


def measure_views(camera, n_particles, n_views, rounds, repeats, rng):
    """One call for all views against one call per view: medians of the rates (evals/s) and their ratio."""
    transforms, cones, reference = make_particles("stick", n_particles, rng)
    observed = [ObservedMask.from_mask(render_masks(camera, reference, cones)[0])] * n_views
    cameras = [camera] * n_views

    def one_call():
        return overlap_counts_views(cameras, transforms, cones, observed)

    def per_view():
        return [overlap_counts(c, transforms, cones, o) for c, o in zip(cameras, observed)]

    one_call(), per_view()
    fused, separate = [], []
    for _ in range(rounds):
        fused.append(rate(one_call, n_particles * n_views, repeats))
        separate.append(rate(per_view, n_particles * n_views, repeats))
    return {"one_call_evals_per_s": float(np.median(fused)), "per_view_calls_evals_per_s": float(np.median(separate)),
            "one_call_speedup": float(np.median(np.array(fused) / np.array(separate)))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--particles", type=int, default=500, help="particles per call (the paper's object filter: 500)")
    parser.add_argument("--rounds", type=int, default=9, help="alternating kernel/baseline rounds (medians are reported)")
    parser.add_argument("--repeats", type=int, default=5, help="kernel calls per round")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)

    figures = {}
    rows = []
    for res_name, size in RESOLUTIONS.items():
        focal = size[0] / (2.0 * np.tan(np.deg2rad(FOV_DEG) / 2.0))
        camera = camera_looking_at("bench", size, focal, CAMERA_CENTER, TARGET, dist=(-0.08, 0.02, 0.0, 0.0, 0.0))
        for model_name in ("body", "stick"):
            case, parts = measure_case(camera, model_name, args.particles, args.rounds, args.repeats, rng,
                                       levels=(1, 2) if model_name == "body" else ())
            key = f"{model_name}_{res_name}"
            figures.update({f"{key}_{name}": value for name, value in case.items()})
            rows.append((key, parts, case))
        if res_name == "640x480":
            views = measure_views(camera, args.particles, 8, args.rounds, args.repeats, rng)
            figures.update({f"object_8_views_{name}": value for name, value in views.items()})

    print(f"# bench_render: {platform.processor() or platform.machine()}, numba threads {numba.get_num_threads()} "
          f"(layer {numba.config.THREADING_LAYER}), P={args.particles}, ring_points={DEFAULT_RING_POINTS}, "
          f"medians of {args.rounds} rounds; kernel rates per thread")
    print(f"{'case':<18}{'parts':>6}{'1 thread/s':>12}{'2 threads/s':>13}{'effic.':>8}{'opencv/s':>10}"
          f"{'ratio':>7}{'area diff':>10}{'level 1':>9}{'level 2':>9}")
    for key, parts, case in rows:
        two = case.get("evals_per_s_2_threads", float("nan"))
        effic = case.get("parallel_efficiency", float("nan"))
        levels = "".join(f"{case[f'level{k}_speedup']:>8.2f}x" if f"level{k}_speedup" in case else f"{'':>9}"
                         for k in (1, 2))
        print(f"{key:<18}{parts:>6}{case['evals_per_s']:>12,.0f}{two:>13,.0f}{effic:>8.2f}"
              f"{case['opencv_evals_per_s']:>10,.0f}{case['ratio_vs_opencv']:>7.1f}"
              f"{case['area_rel_diff_vs_opencv']:>9.1%}{levels}")
    print(f"object layer, 8 views x {args.particles} sticks at 640x480: one call "
          f"{figures['object_8_views_one_call_evals_per_s']:,.0f} evals/s, one call per view "
          f"{figures['object_8_views_per_view_calls_evals_per_s']:,.0f} ({figures['object_8_views_one_call_speedup']:.2f}x)")
    print()
    figures["numba_threads"] = numba.get_num_threads()
    figures["particles_per_call"] = args.particles
    for name, value in figures.items():
        print(f"{name}: {value:.6g}" if isinstance(value, float) else f"{name}: {value}")


if __name__ == "__main__":
    main()
