"""``tsmsim convert`` and ``tsmsim export-gt``: real samples through every format, ground truth for other tools."""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from tsmsim.cli import main
from tsmsim.io import EVENT_FORMATS, open_ground_truth, read_events
from tsmsim.io.flow import read_flo, read_mvsec_npz, write_flo

REAL = Path(__file__).parent / "data" / "real"


@pytest.fixture(scope="module")
def real() -> dict[str, object]:
    return {name: read_events(REAL / name) for name in ("dvs.es", "evt2.raw")}


@pytest.mark.thorough
@pytest.mark.parametrize("sample", ["dvs.es", "evt2.raw"])
def test_both_real_samples_convert_to_every_writable_format_and_back_equal(tmp_path, real, sample, capsys):
    original = real[sample]
    for name, spec in EVENT_FORMATS.items():
        out = tmp_path / f"{name}{spec.suffix}"
        assert main(["convert", str(REAL / sample), str(out), "--format", name]) == 0
        assert read_events(out) == original, name
    back = tmp_path / "back.es"  # and back again, streamed from a format tsmsim wrote
    assert main(["convert", str(tmp_path / "evt2.raw"), str(back)]) == 0
    assert read_events(back) == original
    assert "note:" not in capsys.readouterr().err  # microsecond times lose nothing


def test_convert_states_rounding_in_one_line_and_refuses_existing_output(tmp_path, capsys):
    source = tmp_path / "sim.txt"
    source.write_text("# tsmsim-events v1 width=4 height=3 columns: t[s] x y p; p: +1 ON, -1 OFF\n"
                      "0.0000014 1 2 +1\n0.5 3 0 -1\n")
    assert main(["convert", str(source), str(tmp_path / "out.aedat4")]) == 0
    err = capsys.readouterr().err
    notes = [line for line in err.splitlines() if "note:" in line]
    assert len(notes) == 1 and "1 of 2 event times were rounded to the nearest us" in notes[0]
    assert main(["convert", str(source), str(tmp_path / "out.aedat4")]) == 2
    assert "exists" in capsys.readouterr().err


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("sim") / "run.h5"
    assert main(["simulate", "rectangle", "-o", str(path), "--duration", "0.03"]) == 0
    return path


def reference_dsec(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """DSEC's published decoding: 16-bit RGB PNG, flow = (channel - 2**15) / 128, B = valid."""
    bgr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED).astype(np.float64)
    rgb = bgr[..., ::-1]
    return np.stack([(rgb[..., 0] - 2**15) / 128, (rgb[..., 1] - 2**15) / 128], axis=-1), rgb[..., 2] > 0


def reference_flo(path: Path) -> np.ndarray:
    """Middlebury's description: float 202021.25, int width, int height, then u, v floats row by row."""
    data = path.read_bytes()
    magic, width, height = struct.unpack("<fii", data[:12])
    assert magic == 202021.25
    values = struct.unpack(f"<{width * height * 2}f", data[12:])
    return np.array(values, np.float64).reshape(height, width, 2)


@pytest.mark.parametrize("fmt", ["dsec", "flo", "mvsec"])
def test_export_gt_matches_a_reference_decoder_of_each_format(tmp_path, simulated, fmt, capsys):
    out = tmp_path / fmt
    assert main(["export-gt", str(simulated), "--format", fmt, "--every", "0.01", "-o", str(out)]) == 0
    with open_ground_truth(simulated) as gt:
        intervals = gt.intervals
        maps = [gt.displacement(k) for k in range(len(intervals))]
    if fmt == "mvsec":
        with np.load(out / "flow_gt.npz") as archive:
            timestamps, fx, fy = archive["timestamps"], archive["x_flow_dist"], archive["y_flow_dist"]
        chosen = [int(np.flatnonzero(intervals[:, 0] == t)[0]) for t in timestamps]
        for k, (flow, valid) in zip(chosen, (maps[k] for k in chosen)):
            np.testing.assert_allclose(fx[chosen.index(k)][valid], flow[..., 0][valid], atol=1e-6)
            assert np.all(fx[chosen.index(k)][~valid] == 0)
        return
    lines = (out / "timestamps.txt").read_text().splitlines()[1:]
    starts = [int(line.split(",")[0]) for line in lines]
    assert np.all(np.diff(starts) >= 10_000 - 1)  # --every 0.01 s
    chosen = [int(np.argmin(np.abs(intervals[:, 0] * 1e6 - t))) for t in starts]
    for i, k in enumerate(chosen):
        flow, valid = maps[k]
        if fmt == "dsec":
            decoded, decoded_valid = reference_dsec(out / f"{i:06d}.png")
            np.testing.assert_array_equal(decoded_valid, valid)
            np.testing.assert_allclose(decoded[valid], flow[valid], atol=0.5 / 128 + 1e-6)
        else:
            decoded = reference_flo(out / f"{i:06d}.flo")
            np.testing.assert_array_equal(decoded[valid], flow[valid].astype(np.float32))
            assert np.all(np.abs(decoded[~valid]) > 1e9)


def test_flo_round_trip_and_damage_is_named(tmp_path):
    rng = np.random.default_rng(0)
    flow = rng.normal(0, 5, (7, 9, 2)).astype(np.float32)
    valid = rng.random((7, 9)) > 0.3
    path = write_flo(tmp_path / "f.flo", flow, valid)
    back, back_valid = read_flo(path)
    np.testing.assert_array_equal(back_valid, valid)
    np.testing.assert_array_equal(back[valid], flow[valid])
    path.write_bytes(path.read_bytes()[:-3])
    with pytest.raises(ValueError, match=r"f.flo: a 9x7 .flo file holds 516 bytes, this one 513"):
        read_flo(path)


def test_export_gt_of_an_events_only_file_is_refused(tmp_path, capsys):
    events_only = tmp_path / "e.es"
    assert main(["convert", str(REAL / "dvs.es"), str(events_only)]) == 0
    assert main(["export-gt", str(events_only), "--format", "flo", "-o", str(tmp_path / "o")]) == 2
    assert "holds no ground truth" in capsys.readouterr().err


def test_mvsec_round_trip(tmp_path, simulated):
    out = tmp_path / "m"
    assert main(["export-gt", str(simulated), "--format", "mvsec", "-o", str(out)]) == 0
    timestamps, flow = read_mvsec_npz(out / "flow_gt.npz")
    with open_ground_truth(simulated) as gt:
        np.testing.assert_array_equal(timestamps, gt.intervals[:, 0])
        first, valid = gt.displacement(0)
    np.testing.assert_allclose(flow[0][valid], first[valid], atol=1e-6)
