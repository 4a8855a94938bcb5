"""DSEC flow PNGs: 16-bit RGB, R = x, G = y, B = valid, flow = (code - 2**15) / 128 px, by an independent decoder."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tsmsim.io import OutputError
from tsmsim.io.flow import read_dsec_png, write_dsec_png

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _paeth(a: int, b: int, c: int) -> int:
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    return a if pa <= pb and pa <= pc else b if pb <= pc else c


def decode_png_rgb16(data: bytes) -> np.ndarray:
    """(H, W, 3) uint16 in the file's channel order (R, G, B), from the PNG specification alone.

    A reference reader that shares nothing with the writer (no OpenCV): chunks,
    zlib, the five row filters and big-endian samples. 16-bit RGB, non-interlaced only.
    """
    assert data[:8] == PNG_SIGNATURE
    position, idat, header = 8, b"", None
    while position < len(data):
        length, kind = struct.unpack(">I4s", data[position:position + 8])
        body = data[position + 8:position + 8 + length]
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        position += 12 + length
    width, height, depth, colour, _, _, interlace = header
    assert (depth, colour, interlace) == (16, 2, 0), "16-bit RGB, not interlaced"
    raw = zlib.decompress(idat)
    bpp, stride = 6, width * 6
    rows, previous = [], bytearray(stride)
    for y in range(height):
        start = y * (stride + 1)
        kind, line = raw[start], bytearray(raw[start + 1:start + 1 + stride])
        for i in range(stride):
            left = line[i - bpp] if i >= bpp else 0
            up = previous[i]
            upper_left = previous[i - bpp] if i >= bpp else 0
            predictor = (0, left, up, (left + up) // 2, _paeth(left, up, upper_left))[kind]
            line[i] = (line[i] + predictor) & 0xFF
        rows.append(bytes(line))
        previous = line
    return np.frombuffer(b"".join(rows), dtype=">u2").reshape(height, width, 3).astype(np.uint16)


def dsec_decode(path) -> tuple[np.ndarray, np.ndarray]:
    """DSEC's published rule by hand: valid = B == 1, flow = (channel - 2**15) / 128 for R (x) and G (y)."""
    codes = decode_png_rgb16(path.read_bytes()).astype(np.float64)
    return np.stack([(codes[..., 0] - 2**15) / 128, (codes[..., 1] - 2**15) / 128], axis=-1), codes[..., 2] == 1


def test_a_known_flow_reads_back_through_the_reference_decoder_in_rgb_order(tmp_path):
    flow = np.zeros((2, 3, 2))
    flow[0, 0] = (1.5, -2.25)  # x, y
    flow[1, 2] = (-256.0, 255.9921875)  # the representable extremes
    valid = np.array([[True, False, True], [False, True, True]])
    path = write_dsec_png(tmp_path / "f.png", flow, valid)
    codes = decode_png_rgb16(path.read_bytes())
    assert codes[0, 0].tolist() == [2**15 + 192, 2**15 - 288, 1]  # R = x, G = y, B = valid
    assert codes[1, 2].tolist() == [0, 2**16 - 1, 1]
    assert codes[0, 1].tolist() == [2**15, 2**15, 0]
    decoded, decoded_valid = dsec_decode(path)
    np.testing.assert_array_equal(decoded, flow)
    np.testing.assert_array_equal(decoded_valid, valid)


@given(data=st.data())
def test_flow_round_trips_to_the_nearest_128th_of_a_pixel(tmp_path_factory, data):
    height, width = data.draw(st.integers(1, 9)), data.draw(st.integers(1, 9))
    flow = data.draw(arrays(np.float64, (height, width, 2), elements=st.floats(-256.0, 255.99)))
    valid = data.draw(arrays(bool, (height, width)))
    path = write_dsec_png(tmp_path_factory.mktemp("png") / "f.png", flow, valid)
    read, read_valid = read_dsec_png(path)
    assert read.dtype == np.float64 and read.shape == flow.shape
    assert np.abs(read - flow).max() <= 0.5 / 128 + 1e-12
    np.testing.assert_array_equal(read_valid, valid)
    reference, reference_valid = dsec_decode(path)
    np.testing.assert_array_equal(read, reference)
    np.testing.assert_array_equal(read_valid, reference_valid)


def test_a_non_finite_flow_is_written_as_zero_where_invalid_and_refused_where_valid(tmp_path):
    flow = np.full((2, 2, 2), np.nan)
    flow[0, 0] = (1.0, 2.0)
    valid = np.array([[True, False], [False, False]])
    read, _ = read_dsec_png(write_dsec_png(tmp_path / "f.png", flow, valid))
    assert read[0, 0].tolist() == [1.0, 2.0] and np.all(read[1] == 0)
    with pytest.raises(ValueError, match=r"flow x = nan at valid pixel \(x=1, y=0\)"):
        write_dsec_png(tmp_path / "g.png", flow, np.array([[True, True], [False, False]]))


@pytest.mark.parametrize("value", [256.0, -256.01, 1e9])
def test_a_flow_beyond_the_png_range_is_refused_naming_value_and_pixel(tmp_path, value):
    flow = np.zeros((3, 4, 2))
    flow[2, 1, 0] = value
    with pytest.raises(ValueError, match=rf"flow x = {value!r} px at pixel \(x=1, y=2\) is outside"):
        write_dsec_png(tmp_path / "f.png", flow, np.zeros((3, 4), bool))
    assert not list(tmp_path.iterdir())


def test_bad_shapes_and_suffixes_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r"\(H, W, 2\) px, got shape \(3, 4, 3\)"):
        write_dsec_png(tmp_path / "f.png", np.zeros((3, 4, 3)), np.zeros((3, 4), bool))
    with pytest.raises(ValueError, match="valid must be a bool array of shape"):
        write_dsec_png(tmp_path / "f.png", np.zeros((3, 4, 2)), np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"got '\.jpg'"):
        write_dsec_png(tmp_path / "f.jpg", np.zeros((3, 4, 2)), np.zeros((3, 4), bool))
    with pytest.raises(OutputError, match="does not exist"):
        write_dsec_png(tmp_path / "no" / "f.png", np.zeros((3, 4, 2)), np.zeros((3, 4), bool))
    assert not list(tmp_path.iterdir())


def test_files_that_are_not_dsec_flow_maps_are_refused_naming_them(tmp_path):
    import cv2

    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="empty"):
        read_dsec_png(empty)
    text = tmp_path / "text.png"
    text.write_text("not a png")
    with pytest.raises(ValueError, match=f"{text} is not a readable PNG"):
        read_dsec_png(text)
    colour = tmp_path / "colour.png"
    cv2.imwrite(str(colour), np.zeros((2, 2, 3), np.uint8))
    with pytest.raises(ValueError, match="expected a 16-bit PNG with 3 channels, got 8-bit with 3"):
        read_dsec_png(colour)
    marks = tmp_path / "marks.png"
    cv2.imwrite(str(marks), np.full((2, 2, 3), 7, np.uint16))  # B, the validity, = 7
    with pytest.raises(ValueError, match=r"validity channel must be 0 or 1, got 7 at pixel \(x=0, y=0\)"):
        read_dsec_png(marks)
    with pytest.raises(FileNotFoundError):
        read_dsec_png(tmp_path / "missing.png")
