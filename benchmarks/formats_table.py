"""Print the table of docs/formats.md by running the round trips: ``python benchmarks/formats_table.py``.

Every event format is written from the same simulated-like events (float
times) and from both real samples of ``tests/data/real``, read back and
compared to the original at the format's time resolution; the table says
what each round trip gave.
"""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

import numpy as np

from tsmsim import Events
from tsmsim.io import EVENT_FORMATS, LossyFormatWarning, read_events, write_events

REAL = Path(__file__).resolve().parent.parent / "tests" / "data" / "real"


def _synthetic() -> Events:
    rng = np.random.default_rng(0)
    n = 20_000
    return Events(rng.integers(0, 346, n), rng.integers(0, 260, n), np.sort(rng.uniform(0, 2, n)),
                  rng.choice([-1, 1], n), width=346, height=260)


def _round_trip(folder: Path, events: Events, name: str) -> tuple[bool, float]:
    """Whether ``events`` read back equal (at the format's resolution) and the largest time error in s."""
    path = folder / f"rt{EVENT_FORMATS[name].suffix}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LossyFormatWarning)
        write_events(path, events, format=name)
    back = read_events(path)
    expected_t = events.t if EVENT_FORMATS[name].time_resolution != "1 us" else np.rint(events.t * 1e6) / 1e6
    equal = (back.shape == events.shape and np.array_equal(back.t, expected_t)
             and all(np.array_equal(getattr(back, f), getattr(events, f)) for f in ("x", "y", "p")))
    return equal, float(np.max(np.abs(back.t - events.t))) if len(events) else 0.0


def formats_table() -> str:
    """The markdown table: format, suffix, read/write, time resolution, what is lost, measured round trips."""
    sources = {"simulated": _synthetic(), **{p.name: read_events(p) for p in sorted(REAL.glob("*.*"))
                                              if p.suffix != ".md"}}
    rows = ["| format | `--format` | suffix | read | write | time resolution | round trip (simulated / "
            + " / ".join(n for n in sources if n != "simulated") + ") | largest time error | what is lost |",
            "|---|---|---|---|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as folder:
        for name, spec in EVENT_FORMATS.items():
            results = [_round_trip(Path(folder), events, name) for events in sources.values()]
            verdict = " / ".join("equal" if ok else "DIFFERS" for ok, _ in results)
            error = results[0][1]
            rows.append(f"| {spec.title} | `{name}` | `{spec.suffix}` | yes | yes | {spec.time_resolution} | "
                        f"{verdict} | {error * 1e9:.0f} ns | {spec.loses or 'nothing'} |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(formats_table())
