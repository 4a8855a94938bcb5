"""Flow pictures: the colour wheel codes direction by hue and magnitude by saturation."""

from __future__ import annotations

import colorsys

import numpy as np
import pytest

from estimator.vis import COLOR_WHEEL, color_wheel_legend, flow_to_color, quiver_plot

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


def test_masked_and_non_finite_pixels_are_black():
    flow = np.ones((2, 2, 2))
    flow[0, 0, 0] = np.nan
    mask = np.array([[True, True], [False, True]])
    image = flow_to_color(flow, mask=mask)
    assert np.all(image[0, 0] == 0) and np.all(image[1, 0] == 0)
    assert image[0, 1].max() > 0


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
     lambda: color_wheel_legend(0)],
    ids=["flow-shape", "mask-shape", "max-magnitude", "step", "legend-size"],
)
def test_bad_arguments_are_rejected(call):
    with pytest.raises(ValueError):
        call()
