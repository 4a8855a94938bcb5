"""Real recordings (tests/data/real, vendored with their licence): read through faery, right size, count, span."""

from pathlib import Path

import numpy as np
import pytest

from tsmsim.io import EventFileWriter, read_events, read_ground_truth

REAL = Path(__file__).parent / "data" / "real"


@pytest.mark.parametrize(
    "name, size, count, span",
    [("dvs.es", (320, 240), 473_225, 0.999), ("evt2.raw", (640, 480), 521_252, 0.0959)],
)
def test_real_recording_matches_its_published_description(name, size, count, span):
    events = read_events(REAL / name)
    assert (events.width, events.height) == size
    assert len(events) == count
    assert events.t[-1] - events.t[0] == pytest.approx(span, abs=1e-3)
    events.validate()
    assert 0.2 < np.mean(events.p > 0) < 0.8
    assert read_ground_truth(REAL / name) is None


def test_the_recordings_travel_with_their_licence():
    readme = (REAL / "README.md").read_text()
    assert "MIT" in readme and "Permission is hereby granted" in readme
    assert {p.name for p in REAL.iterdir()} >= {"dvs.es", "evt2.raw", "README.md"}


def test_real_formats_are_written_too_and_a_sensor_they_cannot_hold_is_refused(tmp_path):
    with EventFileWriter(tmp_path / "out.es", width=320, height=240) as writer:
        writer.append(read_events(REAL / "dvs.es").between(0, 1e-3))
    assert read_events(tmp_path / "out.es").shape == (240, 320)
    with pytest.raises(ValueError, match="at most 2048 px a side, got 4096x16"):
        EventFileWriter(tmp_path / "big.raw", width=4096, height=16)
    assert [p.name for p in tmp_path.iterdir()] == ["out.es"]
