"""Flow pictures: the colour wheel codes direction by hue and magnitude by saturation."""

from __future__ import annotations

import colorsys

import numpy as np
import pytest

from estimator.vis import (
    COLOR_WHEEL, LEGEND_NO_DATA_NOTE, NO_DATA_COLOR, color_wheel_legend, flow_image_with_legend, flow_to_color,
    quiver_plot,
)

N_DIRECTIONS = 8


def _hue_saturation(rgb: np.ndarray) -> tuple[float, float]:
    h, s, _ = colorsys.rgb_to_hsv(*(rgb.astype(float) / 255))
    return h, s


def _directions(n: int, magnitude: float = 1.0) -> np.ndarray:
    angles = 2 * np.pi * np.arange(n) / n
    return magnitude * np.stack([np.cos(angles), np.sin(angles)], axis=-1)[None]


def test_zero_flow_is_white():
    image = flow_to_color(np.zeros((3, 4, 2)))
    assert image.dtype == np.uint8 and image.shape == (3, 4, 3)
    assert np.all(image == 255)


def test_directions_map_to_distinct_hues_in_wheel_order():
    image = flow_to_color(_directions(N_DIRECTIONS), max_magnitude=1.0)
    hues = np.array([_hue_saturation(image[0, k])[0] for k in range(N_DIRECTIONS)])
    gaps = np.diff(np.unwrap(2 * np.pi * hues)) / (2 * np.pi)
    # every step of 45 degrees turns the hue the same way, by a clearly visible amount
    assert np.all(np.sign(gaps) == np.sign(gaps[0]))
    assert np.all(np.abs(gaps) > 0.03)
    assert abs(gaps.sum()) < 1.0  # once round the wheel, not more


def test_saturation_grows_with_magnitude_and_hue_stays():
    magnitudes = np.array([0.0, 0.25, 0.5, 1.0])
    flow = np.stack([magnitudes * np.cos(0.7), magnitudes * np.sin(0.7)], axis=-1)[None]
    image = flow_to_color(flow, max_magnitude=1.0)
    hs = [_hue_saturation(image[0, k]) for k in range(magnitudes.size)]
    saturations = [s for _, s in hs]
    assert saturations[0] == 0.0
    assert all(b > a for a, b in zip(saturations, saturations[1:]))
    assert max(h for h, _ in hs[1:]) - min(h for h, _ in hs[1:]) < 0.02


def test_flows_beyond_max_magnitude_are_darker():
    flow = np.array([[[1.0, 0.0], [3.0, 0.0]]])
    image = flow_to_color(flow, max_magnitude=1.0).astype(int)
    assert image[0, 1].max() < image[0, 0].max()


def test_pixels_without_data_are_neutral_grey_whatever_their_flow():
    flow = np.ones((2, 2, 2))
    flow[0, 0, 0] = np.nan
    flow[1, 0] = [5.0, -3.0]  # a flow TV filled in: not drawn
    mask = np.array([[True, True], [False, True]])
    image = flow_to_color(flow, mask=mask)
    assert NO_DATA_COLOR == (128, 128, 128)
    np.testing.assert_array_equal(image[0, 0], NO_DATA_COLOR)
    np.testing.assert_array_equal(image[1, 0], NO_DATA_COLOR)
    np.testing.assert_array_equal(image[0, 1], image[1, 1])  # the same flow (1, 1) with data
    assert len(set(image[0, 1].tolist())) > 1  # a colour, not grey


def test_no_wheel_colour_is_the_no_data_grey():
    # Grey has three equal channels; every wheel colour but white (zero flow) has unequal ones.
    angles = np.linspace(-np.pi, np.pi, 721)
    for radius in (0.01, 0.5, 1.0, 3.0):
        flow = radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)[None]
        image = flow_to_color(flow, max_magnitude=1.0).astype(int)
        assert np.all(image.max(axis=-1) - image.min(axis=-1) > 0)


def test_the_scale_is_set_by_the_pixels_with_data_only():
    flow = np.zeros((1, 2, 2))
    flow[0, 0] = [1.0, 0.0]
    flow[0, 1] = [100.0, 0.0]  # no data: must not wash out the colour of the pixel with data
    image = flow_to_color(flow, mask=np.array([[True, False]]))
    np.testing.assert_array_equal(image[0, 0], flow_to_color(flow[:, :1], max_magnitude=1.0)[0, 0])


def test_color_is_scale_invariant_with_matching_max_magnitude():
    flow = _directions(N_DIRECTIONS, 0.6)
    np.testing.assert_array_equal(flow_to_color(flow, 1.0), flow_to_color(10 * flow, 10.0))


def test_legend_is_a_disc_of_the_wheel_on_white():
    legend = color_wheel_legend(65)
    assert legend.shape == (65, 65, 3) and legend.dtype == np.uint8
    assert np.all(legend[32, 32] == 255)  # centre: zero flow
    assert np.all(legend[0, 0] == 255)  # corner: outside the disc
    # the rim pixel on the right is the fully saturated colour of a flow pointing right
    np.testing.assert_array_equal(legend[32, 64], flow_to_color(np.array([[[1.0, 0.0]]]), 1.0)[0, 0])
    assert COLOR_WHEEL.shape == (55, 3)


def _text_pixels(panel: np.ndarray) -> np.ndarray:
    """Dark, uncoloured pixels: the legend's black text."""
    rgb = panel.astype(int)
    return (rgb.max(axis=-1) < 100) & (rgb.max(axis=-1) - rgb.min(axis=-1) < 30)


@pytest.mark.parametrize("shape", [(260, 346), (40, 30), (5, 4)])
def test_flow_image_with_legend_shows_the_flow_the_wheel_and_the_no_data_note(shape):
    h, w = shape
    ys, xs = np.mgrid[0:h, 0:w]
    flow = np.stack([xs - w / 2, ys - h / 2], axis=-1) / max(h, w)
    mask = np.ones(shape, bool)
    mask[:, : w // 2] = False
    image = flow_image_with_legend(flow, mask)
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert image.shape[0] >= h and image.shape[1] > w
    np.testing.assert_array_equal(image[:h, :w], flow_to_color(flow, mask=mask))
    assert np.all(image[h:, :w] == 255)
    legend = image[:, w:]
    saturated = (legend.astype(int).max(axis=-1) - legend.astype(int).min(axis=-1)) > 200
    assert saturated.sum() >= 4  # the wheel's rim
    assert np.all(legend == NO_DATA_COLOR, axis=-1).sum() >= 4  # the swatch beside the note
    assert _text_pixels(legend).sum() > 20  # the lines of text
    assert LEGEND_NO_DATA_NOTE == "grey: no data"


def test_legend_text_lies_under_the_wheel_as_wide_as_its_lines():
    import cv2

    flow = np.zeros((90, 120, 2))
    flow[..., 0] = 2.0
    image = flow_image_with_legend(flow, unit="px/dt")
    legend = image[:, 120:]
    written = _text_pixels(legend)
    rows = np.flatnonzero(written.any(axis=1))
    assert rows.size and rows.min() > legend.shape[1] // 2  # under the wheel
    (width, _), _ = cv2.getTextSize("rim: 2 px/dt", cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
    assert np.flatnonzero(written.any(axis=0)).max() >= width // 2


def test_flow_image_with_legend_rim_follows_max_magnitude():
    flow = np.zeros((60, 80, 2))
    flow[..., 0] = 1.0
    half = flow_image_with_legend(flow, max_magnitude=2.0)
    np.testing.assert_array_equal(half[:60, :80], flow_to_color(flow, max_magnitude=2.0))
    assert not np.array_equal(half, flow_image_with_legend(flow))


def test_quiver_plot_draws_one_arrow_per_grid_point_in_the_mask():
    flow = np.zeros((20, 30, 2))
    flow[..., 0] = 1.0
    mask = np.ones((20, 30), bool)
    mask[:, :15] = False
    ax = quiver_plot(flow, step=5, mask=mask)
    (quiver,) = ax.collections
    assert quiver.N == 4 * 3  # rows 2, 7, 12, 17; columns 17, 22, 27
    assert len(ax.images) == 1
    ax.figure.canvas.draw()  # renders with Agg, no display


@pytest.mark.parametrize(
    "call",
    [lambda: flow_to_color(np.zeros((3, 4))), lambda: flow_to_color(np.zeros((3, 4, 2)), mask=np.ones((4, 3), bool)),
     lambda: flow_to_color(np.zeros((3, 4, 2)), max_magnitude=0.0), lambda: quiver_plot(np.zeros((3, 4, 2)), 0),
     lambda: color_wheel_legend(0), lambda: flow_image_with_legend(np.zeros((3, 4, 2)), np.ones((3, 4))),
     lambda: flow_image_with_legend(np.zeros((3, 4, 2)), max_magnitude=-1.0)],
    ids=["flow-shape", "mask-shape", "max-magnitude", "step", "legend-size", "legend-mask-dtype", "legend-rim"],
)
def test_bad_arguments_are_rejected(call):
    with pytest.raises(ValueError):
        call()
