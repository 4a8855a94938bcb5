"""The ``tsmsim`` command line: parsing and printing only; the library does the work.

One module per group of verbs:

* :mod:`tsmsim.cli.simulation`: ``scenes``, ``simulate``, ``preview``, ``info``;
* :mod:`tsmsim.cli.estimation`: ``estimate``, ``evaluate``, ``demo``;
* :mod:`tsmsim.cli.regress`: ``regress record``, ``regress check``;
* :mod:`tsmsim.cli.teaching`: ``landscape``, ``study`` (the paper's figures and table);
* :mod:`tsmsim.cli.report`: ``report`` (the measured results, ``docs/results.md``);
* :mod:`tsmsim.cli.batch`: ``batch`` (sweeps of simulations into a dataset, ``docs/batch.md``);
* :mod:`tsmsim.cli.formats`: ``convert``, ``export-gt`` (other formats, ``docs/formats.md``).

Every verb has ``--help``. Bad input ends in one line on stderr and exit
status 2, never a traceback; SIGTERM and SIGINT remove the partial output
files of the run.
"""

from __future__ import annotations

import argparse
import os
import sys

from tsmsim.cli import batch, estimation, formats, regress, report, simulation, teaching

__all__ = ["build_parser", "main", "run"]

EXIT_USAGE = 2
"""Exit status of a run refused for its input (argparse's own for bad options)."""

EXIT_BROKEN_PIPE = 128 + 13
"""Exit status when the reader of stdout goes away (128 + SIGPIPE, as the shell reports it)."""


def build_parser() -> argparse.ArgumentParser:
    """The parser of every verb."""
    parser = argparse.ArgumentParser(
        prog="tsmsim", description="Event-camera simulator with exact ground-truth flow, and flow estimation.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    simulation.add_commands(sub)
    estimation.add_commands(sub)
    regress.add_commands(sub)
    teaching.add_commands(sub)
    report.add_commands(sub)
    batch.add_commands(sub)
    formats.add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one verb; return its exit status (0 on success, 2 for refused input)."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:
        # The reader went away (`tsmsim info f.h5 | head`): say so once, and keep the
        # interpreter's final flush of stdout from failing again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        print(f"tsmsim {args.command}: stdout was closed early (broken pipe)", file=sys.stderr)
        return EXIT_BROKEN_PIPE
    except (ValueError, OSError) as err:
        print(f"tsmsim {args.command}: error: {_one_line(err)}", file=sys.stderr)
        return EXIT_USAGE


def _one_line(err: BaseException) -> str:
    text = str(err) or type(err).__name__
    if isinstance(err, OSError) and err.filename is not None and err.strerror:
        text = f"{err.filename}: {err.strerror}"
    return " ".join(text.split())


def run() -> None:
    """The console script: partial files are removed on SIGTERM and SIGINT."""
    from tsmsim.io import cleanup_on_signals

    cleanup_on_signals()
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    run()
