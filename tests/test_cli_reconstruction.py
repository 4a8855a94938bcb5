"""``tsmsim estimate --method reconstruction``: the flow file keeps the log intensity, --png shows it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from estimator import Window, estimate_flow
from tsmsim.cli import main
from tsmsim.events import Events
from tsmsim.io import write_events
from tsmsim.io.flow import read_flow
from tsmsim.testing.analytic import rectangle_events

pytestmark = pytest.mark.usefixtures("one_numba_thread")

SHAPE = (40, 56)
WINDOW = Window(0.1)


@pytest.fixture(scope="module")
def events_file(tmp_path_factory):
    ev = rectangle_events(SHAPE, (200.0, 100.0), 0.0, 0.12, corner=(8, 6), size=(16, 12))
    path = tmp_path_factory.mktemp("rec") / "rect.h5"
    write_events(path, Events(*ev, width=SHAPE[1], height=SHAPE[0]))
    return path


def test_estimate_writes_flow_and_intensity_and_draws_both(events_file, tmp_path, capsys):
    out, png, png_flow = tmp_path / "f.npz", tmp_path / "f.png", tmp_path / "g.png"
    assert main(["estimate", str(events_file), "--t0", "0.1", "--method", "reconstruction", "-o", str(out),
                 "--png", str(png)]) == 0
    saved = read_flow(out)
    assert saved.method == "reconstruction" and saved.intensity.shape == SHAPE
    from tsmsim.io import read_events

    direct = estimate_flow(read_events(events_file, between=(WINDOW.start, WINDOW.end)), SHAPE, WINDOW,
                           "reconstruction")
    np.testing.assert_array_equal(saved.flow, direct.flow)
    np.testing.assert_array_equal(saved.intensity, direct.intensity)
    assert main(["estimate", str(events_file), "--t0", "0.1", "-o", str(tmp_path / "s.npz"), "--png",
                 str(png_flow)]) == 0
    assert read_flow(tmp_path / "s.npz").intensity is None
    both, flow_only = cv2.imread(str(png)), cv2.imread(str(png_flow))
    assert both.shape[1] == flow_only.shape[1] + 4 + SHAPE[1]  # the intensity panel to the right
    panel = both[:SHAPE[0], -SHAPE[1]:]
    assert np.all(panel[..., 0] == panel[..., 1]) and panel.std() > 10  # grey, not flat


def test_slices_reach_back_and_apply_to_reconstruction_only(events_file, tmp_path, capsys):
    out = tmp_path / "k.npz"
    assert main(["estimate", str(events_file), "--t0", "0.1", "--method", "reconstruction", "--slices", "16",
                 "-o", str(out)]) == 0
    info = read_flow(out).info
    assert info["n_slices"] == 16 and info["n_slice_events"] > info["n_events"]
    capsys.readouterr()
    assert main(["estimate", str(events_file), "--t0", "0.1", "--slices", "16", "-o", str(tmp_path / "x.npz")]) == 2
    assert "--slices 16 applies to reconstruction only" in capsys.readouterr().err


def test_slices_are_refused_for_sequences(events_file, tmp_path, capsys):
    assert main(["estimate", str(events_file), "--every", "0.01", "--method", "reconstruction", "--slices", "16",
                 "-o", str(tmp_path / "s.h5")]) == 2
    assert "applies to one window (--t0)" in capsys.readouterr().err


def test_a_flow_sequence_runs_reconstruction_window_by_window(events_file, tmp_path):
    from tsmsim.io import read_events, read_flow_sequence

    out = tmp_path / "seq.h5"
    assert main(["estimate", str(events_file), "--every", "0.03", "--method", "reconstruction", "-o", str(out)]) == 0
    sequence = read_flow_sequence(out)
    assert sequence.method == "reconstruction" and len(sequence.t0) >= 2
    first = estimate_flow(read_events(events_file), SHAPE, Window(float(sequence.t0[0])), "reconstruction")
    np.testing.assert_array_equal(sequence.window(0).flow, first.flow.astype(np.float32))  # stored as float32


CHAIN_TIMES = [0.06 + 0.005 * i for i in range(10)]
"""Two chains of WARM_CHAIN = 8 windows: 8 and 2."""


def test_a_sequence_warm_starts_each_chain(events_file):
    """Windows of one chain start from the one before (the solver says so), the first of each chain cold;
    each warm window equals its estimate_flow with the previous state."""
    from tsmsim.evaluation import WARM_CHAIN, estimate_sequence

    times = CHAIN_TIMES
    assert len(times) == WARM_CHAIN + 2
    one = list(estimate_sequence(events_file, times, method="reconstruction", workers=1))
    assert [f.info["warm_start"] for f in one] == [i % WARM_CHAIN != 0 for i in range(len(times))]
    from tsmsim.io import read_events

    state = None
    for t0, flow in zip(times[:3], one[:3]):
        window = Window(t0)
        direct = estimate_flow(read_events(events_file, between=(window.start, window.end)), SHAPE, window,
                               "reconstruction", warm_start=state)
        np.testing.assert_array_equal(flow.flow, direct.flow)
        state = direct.state


@pytest.mark.thorough
def test_warm_started_chains_give_the_same_flows_on_any_number_of_workers(events_file):
    from tsmsim.evaluation import estimate_sequence

    one = list(estimate_sequence(events_file, CHAIN_TIMES, method="reconstruction", workers=1))
    two = list(estimate_sequence(events_file, CHAIN_TIMES, method="reconstruction", workers=2))
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a.flow, b.flow)
        np.testing.assert_array_equal(a.intensity, b.intensity)


def test_a_warm_start_is_refused_by_a_method_that_takes_none(events_file):
    from tsmsim.io import read_events

    events = read_events(events_file, between=(WINDOW.start, WINDOW.end))
    state = estimate_flow(events, SHAPE, WINDOW, "reconstruction").state
    with pytest.raises(ValueError, match="method 'variance' \\(dense=True\\) takes no warm_start"):
        estimate_flow(events, SHAPE, WINDOW, "variance", warm_start=state)
