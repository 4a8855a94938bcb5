"""Pictures of simulated data: event frames, flow colour images, previews.

Flow colours come from :func:`estimator.vis.flow_to_color` (one colour wheel
for the whole project). Images are ``(H, W, 3)`` uint8 RGB; :func:`save_png`
writes one atomically.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tsmsim.events import Events
from tsmsim.io import AtomicTarget

__all__ = ["event_frame", "intensity_strip", "preview_image", "save_png", "write_preview"]

_ON = np.array([40, 90, 255], np.float64)  # blue: brighter
_OFF = np.array([255, 60, 40], np.float64)  # red: darker


def event_frame(events: Events, t_start: float, t_end: float) -> np.ndarray:
    """Events of ``(t_start, t_end]`` drawn on white: ON blue, OFF red.

    A pixel's colour saturates with its event count (3 events: full colour).
    """
    sel = events.between(t_start, t_end)
    h, w = events.shape
    flat = sel.y.astype(np.int64) * w + sel.x.astype(np.int64)
    on = np.bincount(flat[sel.p > 0], minlength=h * w).astype(np.float64)
    off = np.bincount(flat[sel.p < 0], minlength=h * w).astype(np.float64)
    on = np.clip(on / 3.0, 0, 1).reshape(h, w, 1)
    off = np.clip(off / 3.0, 0, 1).reshape(h, w, 1)
    img = 255.0 * (1 - on - off).clip(0, 1) + on * _ON + off * _OFF
    return np.clip(img, 0, 255).astype(np.uint8)


def intensity_strip(scene, times, supersampling: int = 1) -> np.ndarray:
    """The scene rendered at each of ``times``, side by side, as grey RGB."""
    from tsmsim.render import make_renderer

    renderer = make_renderer(scene, supersampling)
    frames = [np.clip(renderer.render(float(t)), 0, 1) for t in times]
    grey = (255 * np.hstack(frames)).astype(np.uint8)
    return np.repeat(grey[..., None], 3, axis=2)


def preview_image(events: Events, t_start: float, t_end: float, velocity: np.ndarray | None = None,
                  velocity_mask: np.ndarray | None = None, strip: np.ndarray | None = None) -> np.ndarray:
    """Event frame, flow colour image (if given) and intensity strip (if given), stacked.

    ``velocity`` is ``(H, W, 2)`` px/s, coloured by :func:`estimator.vis.flow_to_color`;
    pixels outside ``velocity_mask`` are grey (no ground truth there).
    """
    from estimator.vis import flow_to_color

    top = [event_frame(events, t_start, t_end)]
    if velocity is not None:
        top.append(flow_to_color(velocity, mask=velocity_mask))
    rows = [np.hstack(top)]
    if strip is not None:
        width = rows[0].shape[1]
        scale = width / strip.shape[1]
        import cv2

        rows.append(cv2.resize(strip, (width, max(1, round(strip.shape[0] * scale))), interpolation=cv2.INTER_AREA))
    return np.vstack(rows)


def save_png(path: str | Path, image: np.ndarray) -> Path:
    """Write an RGB (or grey) uint8 image as PNG, atomically."""
    import cv2

    image = np.asarray(image)
    bgr = image[..., ::-1] if image.ndim == 3 else image
    ok, data = cv2.imencode(".png", np.ascontiguousarray(bgr))
    if not ok:
        raise ValueError(f"cannot encode an image of shape {image.shape} as PNG")
    target = AtomicTarget(path)
    try:
        target.temp.write_bytes(data.tobytes())
        return target.commit()
    except BaseException:
        target.discard()
        raise


def write_preview(events_path: str | Path, output: str | Path, *, t0: float | None = None,
                  dt: float = 0.005) -> Path:
    """Write the preview PNG of an event file; return its path.

    The event frame of ``(t0, t0 + dt]`` (``t0`` in s, default the middle of
    the recording), the ground-truth velocity at the stored time nearest
    ``t0`` (read alone, not the whole ground truth) and, when the file
    stores its scene, the scene rendered at five times.
    """
    from tsmsim.io import describe_events, open_ground_truth, read_events
    from tsmsim.stored import stored_scene

    if t0 is None:
        summary = describe_events(events_path)
        t0 = (summary.t_first + summary.t_last) / 2 if summary.n_events else 0.0
    events = read_events(events_path, between=(t0, t0 + dt))
    velocity = mask = None
    ground_truth = open_ground_truth(events_path)
    if ground_truth is not None:
        with ground_truth:
            if len(ground_truth.times):
                velocity, mask = ground_truth.velocity(ground_truth.nearest_velocity_index(t0))
    scene = stored_scene(events_path)
    strip = intensity_strip(scene, np.linspace(0.0, scene.duration, 5)) if scene is not None else None
    return save_png(output, preview_image(events, t0, t0 + dt, velocity, mask, strip))
