"""Small simulated scenes for the time-surface tests: tsmsim scenes at test size, events as plain arrays.

Every scene here moves by a constant flow (px per dt) over the paper's window at
``T0 = 0.1`` s (``tau = 50`` ms, ``dt = 5`` ms), so the truth is that flow. The
simulation starts at :data:`SIM_START`, shortly before the window, so it is cheap;
each pixel's threshold levels are set there.
"""

from __future__ import annotations

import tomllib

import numba
import numpy as np

from estimator import Window
from estimator.representation import EventArrays
from tsmsim.events import Events
from tsmsim.scene import catalogue_toml, scene_from_dict
from tsmsim.simulate import simulate_chunks

T0 = 0.1
WINDOW = Window(T0)
SIM_START = 0.04
"""Seconds: the simulation starts here, 10 ms before the window."""
DURATION = 0.11


def _velocity(flow) -> list[float]:
    return [float(c) / WINDOW.dt for c in flow]


def catalogue_scene(name: str, shape: tuple[int, int] = (72, 96)) -> dict:
    """A catalogue scene with a smaller camera (its texture and motion unchanged)."""
    data = tomllib.loads(catalogue_toml(name))
    data["camera"] = {"height": shape[0], "width": shape[1]}
    data["duration"] = DURATION
    return data


def plane(texture: dict, flow, shape: tuple[int, int] = (72, 96), border: str | None = None) -> dict:
    """A textured background translating at ``flow`` px per dt."""
    background = {"texture": texture, "motion": {"kind": "affine", "velocity": _velocity(flow)}}
    if border is not None:
        background["border"] = border
    return {"name": "plane", "duration": DURATION, "camera": {"height": shape[0], "width": shape[1]},
            "background": background}


def sprite(texture: dict, size, flow, centre_at_t0, shape: tuple[int, int], angle: float = 0.0) -> dict:
    """A ``size`` (w, h) texture over a uniform ground, centred at ``centre_at_t0`` at ``T0``, turned by
    ``angle`` (rad, x towards y) and translating at ``flow`` px per dt."""
    velocity = np.array(_velocity(flow))
    origin = np.asarray(centre_at_t0, dtype=float) - velocity * T0 - np.asarray(size, dtype=float) / 2
    motion = {"kind": "affine", "velocity": velocity.tolist()}
    if angle:
        motion["angle"] = {"times": [0.0, DURATION], "values": [angle, angle]}
    return {"name": "sprite", "duration": DURATION, "camera": {"height": shape[0], "width": shape[1]},
            "background": {"texture": {"kind": "uniform", "width": 8, "height": 8, "value": 0.3}},
            "foreground": [{"origin": origin.tolist(), "texture": texture, "motion": motion}]}


def simulate_window(scene: dict, seed: int = 0, start: float = SIM_START) -> tuple[EventArrays, tuple[int, int]]:
    """Noise-free events of ``scene`` from ``start`` (s) to the end of :data:`WINDOW`, and the image shape.

    Rendered on one numba thread: these frames are small, and on a busy machine a parallel launch
    per render costs more than the render.
    """
    built = scene_from_dict(scene)
    h, w = built.shape
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        chunks = list(simulate_chunks(built, t_start=start, t_end=WINDOW.end + 1e-4, seed=seed))
    finally:
        numba.set_num_threads(threads)
    events = Events.concatenate(chunks, width=w, height=h)
    return EventArrays(events.x.astype(np.int64), events.y.astype(np.int64), np.asarray(events.t, np.float64),
                       events.p.astype(np.int8)), (h, w)


def event_pixels(events: EventArrays, shape: tuple[int, int], window: Window = WINDOW) -> np.ndarray:
    """(H, W) bool: pixels with an event in the window."""
    inside = window.contains(events.t)
    mask = np.zeros(shape, bool)
    mask[events.y[inside], events.x[inside]] = True
    return mask
