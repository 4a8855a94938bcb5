"""The Reconstruction baseline against surface matching and the variance: accuracy, intensity and speed.

Run::

    .venv/bin/python benchmarks/bench_reconstruction.py accuracy [--scenes S ...] [--noise none realistic]
    .venv/bin/python benchmarks/bench_reconstruction.py speed [--scene brick] [--slices 11 32]
    .venv/bin/python benchmarks/bench_reconstruction.py convergence [--scene brick]

``accuracy`` prints one Markdown row per case: the dense AEE and outlier percentages (above 0.5
and 3 px per dt) of the three dense methods at their defaults, scored on the case's mask
(:mod:`tsmsim.experiments.cases`), and the log-intensity errors of Reconstruction
(:func:`tsmsim.experiments.accuracy.intensity_errors`, over the pixels with an event in its
slices). ``speed`` times one window at the scene's size for each slice count; ``convergence``
prints the energy and AEE against the outer warps and the iterations per warp. Times are CPU
seconds of this process (``time.process_time``) and wall seconds.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from estimator import estimate_flow, evaluate_flow
from estimator.solvers import ReconstructionParams, reconstruction_flow
from estimator.solvers.reconstruction import _slicing
from tsmsim.experiments.accuracy import intensity_errors
from tsmsim.experiments.cases import simulate_cases
from tsmsim.experiments.scene_sets import CATALOGUE_ORDER

METHODS = ("surface_matching", "variance", "reconstruction")


def _timed(fn):
    cpu, wall = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.process_time() - cpu, time.perf_counter() - wall


def _slice_mask(case, params: ReconstructionParams) -> np.ndarray:
    _, _, start = _slicing(case.window, params)
    ev = case.events
    keep = (ev.t > start) & (ev.t <= case.window.end)
    mask = np.zeros(ev.shape, bool)
    mask[ev.y[keep], ev.x[keep]] = True
    return mask


def accuracy(scenes, noise, out) -> None:
    print("| scene | noise | " + " | ".join(f"{m} AEE | >0.5 % | >3 %" for m in METHODS)
          + " | recon s CPU | L temporal RMS (zero) | L image RMS (flat) |", flush=True)
    print("|---|---|" + "---:|" * (3 * len(METHODS) + 3), flush=True)
    records = []
    own = {}
    if any(name.startswith("own_") for name in scenes):
        from tsmsim.experiments.scene_sets import scene_set

        own = {scene.name: scene for scene in scene_set("own")}
    for scene in (own.get(name, name) for name in scenes):
        for case in simulate_cases(scene, tuple(noise)):
            row = {"scene": case.scene, "noise": case.noise}
            cells = []
            state = None
            for method in METHODS:
                if method == "reconstruction":  # the solver itself, for its slices; the same flow as estimate_flow's
                    result, cpu, wall = _timed(lambda: reconstruction_flow(case.events, case.events.shape,
                                                                           case.window))
                    state = result.state
                else:
                    result, cpu, wall = _timed(lambda: estimate_flow(case.events, case.events.shape, case.window,
                                                                     method))
                m = evaluate_flow(result.flow, case.truth, case.mask)
                row[method] = {"aee": m.aee, "out_0_5": m.outlier_pct_0_5px, "out_3": m.outlier_pct_3px,
                               "cpu_s": cpu, "wall_s": wall}
                cells.append(f"{m.aee:.3f} | {m.outlier_pct_0_5px:.1f} | {m.outlier_pct_3px:.1f}")
            err = intensity_errors(scene, state, mask=_slice_mask(case, ReconstructionParams()))
            row["intensity"] = err.__dict__
            records.append(row)
            print(f"| {case.scene} | {case.noise} | " + " | ".join(cells)
                  + f" | {row['reconstruction']['cpu_s']:.1f} | {err.temporal_rms:.3f} ({err.temporal_rms_zero:.3f})"
                  f" | {err.image_rms:.3f} ({err.image_rms_zero:.3f}) |", flush=True)
    if out:
        with open(out, "w", encoding="utf-8") as handle:
            json.dump(records, handle, indent=1)


def speed(scene: str, slices) -> None:
    case = simulate_cases(scene, ("none",))[0]
    reconstruction_flow(case.events, case.events.shape, case.window, ReconstructionParams(n_warps=1, n_iterations=1))
    h, w = case.events.shape
    print(f"{scene}: {w} x {h} px, {len(case.events)} events up to {case.window.end} s")
    print("| K | iterations | CPU s per iteration, finest level (coarser) | kernel CPU s | window CPU s | "
          "window wall s | AEE |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for k in slices:
        params = ReconstructionParams(n_slices=None if k == 0 else k)
        result, cpu, wall = _timed(lambda: reconstruction_flow(case.events, case.events.shape, case.window, params))
        aee = evaluate_flow(result.flow, case.truth, case.mask).aee
        per = result.info["iteration_cpu_s"]
        coarser = ", ".join(f"{p:.4f}" for p in per[1:])
        print(f"| {result.info['n_slices']} | {result.info['total_iterations']} | {per[0]:.4f} ({coarser}) | "
              f"{result.info['kernel_cpu_s']:.1f} | {cpu:.1f} | {wall:.1f} | {aee:.3f} |", flush=True)


def convergence(scene: str) -> None:
    case = simulate_cases(scene, ("none",))[0]
    print(f"{scene}: energy and AEE against the warps and the iterations per warp (K = default)")
    print("| warps per level | iterations per warp | total (3 levels) | final energy | AEE | >0.5 % | CPU s |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for warps, iters in ((3, 40), (5, 40), (10, 20), (10, 40), (10, 80), (20, 40)):
        params = ReconstructionParams(n_warps=warps, n_iterations=iters)
        result, cpu, _ = _timed(lambda: reconstruction_flow(case.events, case.events.shape, case.window, params))
        m = evaluate_flow(result.flow, case.truth, case.mask)
        print(f"| {warps} | {iters} | {result.info['total_iterations']} | {result.info['energies'][-1]:.1f} | "
              f"{m.aee:.3f} | {m.outlier_pct_0_5px:.1f} | {cpu:.1f} |", flush=True)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="what", required=True)
    p = sub.add_parser("accuracy")
    p.add_argument("--scenes", nargs="+", default=list(CATALOGUE_ORDER),
                   help="catalogue names or names of the own set (own_...)")
    p.add_argument("--noise", nargs="+", default=["none", "realistic"])
    p.add_argument("--json", default=None, help="also write the rows as JSON here")
    p = sub.add_parser("speed")
    p.add_argument("--scene", default="brick")
    p.add_argument("--slices", nargs="+", type=int, default=[0, 32], help="slice counts (0: the default)")
    p = sub.add_parser("convergence")
    p.add_argument("--scene", default="brick")
    args = parser.parse_args(argv)
    if args.what == "accuracy":
        accuracy(args.scenes, args.noise, args.json)
    elif args.what == "speed":
        speed(args.scene, args.slices)
    else:
        convergence(args.scene)


if __name__ == "__main__":
    main(sys.argv[1:])
