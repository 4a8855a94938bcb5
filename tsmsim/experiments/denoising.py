"""How well the background-activity filter tells the simulator's noise from the scene's events.

The pixel model does not label its events, so the noise is found by a
second run: the same scene, seed and sensor with ``shot_noise_rate = 0``.
Shot noise does not move a pixel's reference and is drawn after the
thresholds, so that run's events are exactly the noisy run's other events
(leak included), less the few that a noise event's refractory period hid:
an event of the noisy run is noise when the quiet run has no event with the
same ``(x, y, p, t)``, bit for bit. (The leak of
:meth:`~tsmsim.sensor.SensorConfig.realistic`, 0.1 Hz, makes a static pixel's
first event only after 10 s, so in these short runs all noise is shot
noise.) A static scene's events are all noise.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from estimator import background_activity_mask
from estimator.denoise import DEFAULT_BAF_RADIUS_PX, DEFAULT_BAF_WINDOW_S
from tsmsim.events import Events
from tsmsim.experiments.cases import simulate_events
from tsmsim.scene import Scene
from tsmsim.sensor import SensorConfig

__all__ = ["DenoiseRow", "denoise_rows", "denoise_markdown", "noise_labels"]


def _tuples(events: Events) -> np.ndarray:
    """Each event's ``(x, y, p, t)`` as one 32-byte value, for exact set membership."""
    packed = np.empty(len(events), dtype=[("x", "<i8"), ("y", "<i8"), ("p", "<i8"), ("t", "<f8")])
    packed["x"], packed["y"], packed["p"], packed["t"] = events.x, events.y, events.p, events.t
    return packed.view("V32")


def noise_labels(events: Events, without_noise: Events) -> np.ndarray:
    """(N,) bool: True for the events of ``events`` that ``without_noise`` lacks (see module notes).

    Parameters
    ----------
    events : Events
        The noisy run.
    without_noise : Events
        The same run without shot noise (same scene, seed and other sensor parameters).
    """
    if events.shape != without_noise.shape:
        raise ValueError(f"the runs are of different sensors: {events.shape} and {without_noise.shape} (H, W)")
    return ~np.isin(_tuples(events), _tuples(without_noise))


@dataclass(frozen=True)
class DenoiseRow:
    """The filter on one scene's noisy run.

    Attributes
    ----------
    scene : str
        Scene name.
    window_s : float
        Support window of the filter, seconds.
    radius_px : int
        Neighbourhood radius, px.
    n_signal, n_noise : int
        Events of the scene and noise events in the run.
    signal_kept_pct : float
        Percentage of the scene's events the filter keeps (NaN without any).
    noise_removed_pct : float
        Percentage of the noise events it removes (NaN without any).
    """

    scene: str
    window_s: float
    radius_px: int
    n_signal: int
    n_noise: int
    signal_kept_pct: float
    noise_removed_pct: float


def _pct(selected: np.ndarray) -> float:
    return 100.0 * float(selected.mean()) if selected.size else float("nan")


def denoise_rows(scene: Scene, sensor: SensorConfig = SensorConfig.realistic(), *, t_end: float, seed: int = 0,
                 windows_s: tuple[float, ...] = (DEFAULT_BAF_WINDOW_S,),
                 radius_px: int = DEFAULT_BAF_RADIUS_PX) -> list[DenoiseRow]:
    """Signal kept and noise removed by the filter on ``scene``'s events from 0 to ``t_end`` s.

    Parameters
    ----------
    scene : Scene
        The scene.
    sensor : SensorConfig
        The noisy sensor (default :meth:`SensorConfig.realistic`), ``shot_noise_rate > 0``.
    t_end : float
        End of the run, seconds.
    seed : int
        Seed of both runs.
    windows_s : tuple of float
        Support windows of the filter to measure, seconds.
    radius_px : int
        Neighbourhood radius of the filter, px.

    Returns
    -------
    list of DenoiseRow
        One per window, in order.
    """
    if not sensor.shot_noise_rate > 0:
        raise ValueError(f"sensor.shot_noise_rate must be > 0 Hz to measure noise removal, "
                         f"got {sensor.shot_noise_rate}")
    events = simulate_events(scene, sensor, seed=seed, t_end=t_end)
    noise = noise_labels(events, simulate_events(scene, replace(sensor, shot_noise_rate=0.0), seed=seed, t_end=t_end))
    rows = []
    for window_s in windows_s:
        keep = background_activity_mask(events, events.shape, radius_px=radius_px, window_s=window_s)
        rows.append(DenoiseRow(scene.name, window_s, radius_px, int((~noise).sum()), int(noise.sum()),
                               _pct(keep[~noise]), _pct(~keep[noise])))
    return rows


def denoise_markdown(rows: list[DenoiseRow]) -> str:
    """The rows as a Markdown table."""
    lines = ["| scene | window ms | radius px | signal events | noise events | signal kept % | noise removed % |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    lines += [f"| {r.scene} | {1e3 * r.window_s:g} | {r.radius_px} | {r.n_signal} | {r.n_noise} | "
              f"{r.signal_kept_pct:.2f} | {r.noise_removed_pct:.2f} |" for r in rows]
    return "\n".join(lines)
