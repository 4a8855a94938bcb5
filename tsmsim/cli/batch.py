"""The ``batch`` verb: simulate a sweep of runs into a dataset folder, in parallel and resumable."""

from __future__ import annotations

import argparse

from tsmsim.cli._common import positive

__all__ = ["add_commands", "add_executor_options"]


def add_commands(sub) -> None:
    """Register ``batch``."""
    p = sub.add_parser(
        "batch", help="simulate a sweep of scenes, textures, motions, sensors and seeds into a dataset",
        description="Simulate every run of a sweep file (docs/batch.md) into DIR/<name>.h5, each file written "
                    "atomically, and keep DIR/manifest.json: every file with its parameters, event count, time "
                    "span, renders, wall time and SHA-256. Run it again to resume: finished runs (file and "
                    "manifest record agree, SHA-256 included) are skipped, any other is simulated again.")
    p.add_argument("sweep", help="sweep file (TOML); scene paths in it are relative to its folder")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="the dataset's folder (created if missing)")
    p.add_argument("--dry-run", action="store_true",
                   help="validate the sweep and list its runs, finished or to run, without simulating")
    add_executor_options(p, default_all_cpus=True)
    p.set_defaults(func=_cmd_batch)


def add_executor_options(p: argparse.ArgumentParser, *, default_all_cpus: bool) -> None:
    """``--workers`` and ``--scheduler``: where :func:`tsmsim.executor.run_tasks` runs the verb's tasks.

    ``default_all_cpus``: ``--workers`` defaults to one process per CPU (else to 1, this process).
    """
    from tsmsim.executor import default_workers

    g = p.add_argument_group("executor")
    default = f"one per CPU, here {default_workers()}" if default_all_cpus else "1"
    g.add_argument("--workers", type=positive(int), default=None if default_all_cpus else 1,
                   help=f"local worker processes (default {default}); 1 runs in this process, with numba on "
                        "every CPU; each of N > 1 workers runs numba on CPUs // N threads")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on this Dask distributed scheduler instead, e.g. tcp://host:8786 (default: none, "
                        "local workers); needs pip install 'tsmsim[dask]' and tsmsim on its workers")


def _cmd_batch(args) -> int:
    from tqdm import tqdm

    from tsmsim.batch import finished_runs, load_sweep, run_sweep

    sweep = load_sweep(args.sweep)
    if args.dry_run:
        finished = finished_runs(sweep, args.output)
        width = max(len(run.file) for run in sweep.runs)
        for run in sweep.runs:
            state = "finished" if run.name in finished else "to run"
            print(f"{run.file:{width}s}  {state:8s}  {run.origin}")
        print(f"sweep {sweep.name}: {len(sweep.runs)} runs, {len(finished)} finished, "
              f"{len(sweep.runs) - len(finished)} to run (dry run: nothing simulated)")
        return 0
    with tqdm(total=len(sweep.runs), desc=f"batch {sweep.name}", unit="run", disable=None, leave=False,
              dynamic_ncols=True) as bar:
        def update(done: int, total: int) -> None:
            bar.update(done - bar.n)

        s = run_sweep(sweep, args.output, workers=args.workers, scheduler=args.scheduler, progress=update)
    rate = f"{s.runs_per_second:.2f} runs/s" if s.n_done else "nothing to run"
    print(f"batch {s.sweep}: {s.n_done} runs done, {s.n_skipped} skipped (finished before) of {s.n_runs}; "
          f"{s.n_events:,} events in {s.seconds:.1f} s ({rate}); manifest {s.manifest}")
    return 0
