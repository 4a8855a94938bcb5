"""How the two losses see a moving plane: an interactive marimo notebook.

Open it in a browser with ``.venv/bin/marimo edit docs/notebook.py`` (or
``marimo run`` for the app view without code); ``python docs/notebook.py``
runs every cell once, headless. The camera is 240 x 180 px unless the
environment variable ``TSMSIM_NOTEBOOK_SIZE`` says otherwise (``"WxH"``,
e.g. ``80x60``). The views are computed by
:mod:`tsmsim.experiments.notebook_views`.
"""

import marimo

__generated_with = "0.26.0"
app = marimo.App(width="full", app_title="tsmsim: loss behaviour")


@app.cell
def _():
    import os

    import marimo as mo
    import numpy as np

    from tsmsim.experiments import notebook_views as nv

    shape = nv.scene_size(os.environ)
    return mo, np, nv, shape


@app.cell
def _(mo, shape):
    mo.md(f"""
    # How surface matching and the variance see a moving plane

    A textured plane translates at a constant flow in front of a {shape[1]} x {shape[0]} px event
    camera. The window holds the events of `(t0 - tau, t0 + dt]`; flows are in **px per dt**.

    - **Surface matching** (Nagata, Sekikawa, Aoki 2021) compares the time surface `S` at `t0`
      with `S'` at `t0 + dt`: at the true flow `u`, `S'(x + u) = S(x)`.
    - **Variance** (contrast maximisation) warps every event to `t0` along `u` and rewards a
      sharp image of warped events (its loss is minus the variance).

    Both landscapes below come with the path of one plain optimiser from zero flow:
    gradient descent along the gradient's direction, the step halved until the loss falls
    (`notebook_views.descent_path`). At zero flow every event of the variance sits on a pixel
    centre, a kink of its bilinear votes, so its first gradient is one-sided.

    Things to try: the sharp `checkerboard` against `checkerboard_blurred`; `bars`, whose
    motion along the bars no loss can see; a slow speed; noise; the `paper` variant (undefined
    pixels masked) against the filled ones; where each descent from zero ends.
    """)
    return


@app.cell
def _(mo, nv):
    texture = mo.ui.dropdown(options=list(nv.TEXTURE_NAMES), value="brick", label="texture")
    speed = mo.ui.slider(0.0, 2.5, step=0.1, value=1.0, label="speed [px per dt]", show_value=True)
    direction = mo.ui.slider(-180, 180, step=5, value=30, label="direction [deg, x towards y (down)]",
                             show_value=True)
    tau_ms = mo.ui.slider(15, 100, step=5, value=50, label="tau [ms]", show_value=True)
    dt_ms = mo.ui.slider(1.0, 10.0, step=0.5, value=5.0, label="dt [ms]", show_value=True)
    threshold = mo.ui.slider(0.1, 0.5, step=0.05, value=0.2, label="contrast threshold C+ = C- [log]",
                             show_value=True)
    shot_noise = mo.ui.slider(0.0, 20.0, step=0.5, value=0.0, label="shot noise [Hz per px]", show_value=True)
    mismatch = mo.ui.slider(0.0, 0.06, step=0.005, value=0.0, label="threshold mismatch [log, std]",
                            show_value=True)
    variant = mo.ui.dropdown(options=list(nv.LOSS_VARIANTS), value="filled_gaussian",
                             label="surface-matching variant")
    warp_u = mo.ui.slider(-3.0, 3.0, step=0.05, value=0.0, label="chosen u [px per dt]", show_value=True)
    warp_v = mo.ui.slider(-3.0, 3.0, step=0.05, value=0.0, label="chosen v [px per dt]", show_value=True)
    mo.hstack([
        mo.vstack([mo.md("**scene**"), texture, speed, direction]),
        mo.vstack([mo.md("**window**"), tau_ms, dt_ms]),
        mo.vstack([mo.md("**sensor**"), threshold, shot_noise, mismatch]),
        mo.vstack([mo.md("**loss and chosen flow**"), variant, warp_u, warp_v]),
    ], justify="start", gap=2)
    return (direction, dt_ms, mismatch, shot_noise, speed, tau_ms, texture, threshold, variant, warp_u,
            warp_v)


@app.cell
def _(direction, dt_ms, mismatch, nv, shape, shot_noise, speed, tau_ms, texture, threshold):
    plane = nv.simulate_plane(texture.value, speed.value, direction.value, tau=tau_ms.value * 1e-3,
                              dt=dt_ms.value * 1e-3, threshold=threshold.value, shot_noise_rate=shot_noise.value,
                              threshold_mismatch=mismatch.value, shape=shape)
    return (plane,)


@app.cell
def _(np, warp_u, warp_v):
    chosen = np.array([warp_u.value, warp_v.value])
    return (chosen,)


@app.cell
def _(mo, nv, plane):
    mo.vstack([mo.md(f"## The events\n\nTrue flow ({plane.true_flow[0]:.2f}, {plane.true_flow[1]:.2f}) px per "
                     "dt; blue ON, red OFF; the centre of the image, where each edge sweeps a sheet."),
               nv.event_cloud_figure(plane)])
    return


@app.cell
def _(chosen, mo, nv, plane, variant):
    _images = nv.surface_images(nv.surface_views(plane, variant.value, chosen))
    _shown = [mo.image(_rgb, caption=_caption, width=max(240, _rgb.shape[1]), style={"image-rendering": "pixelated"})
              for _caption, _rgb in _images]
    mo.vstack([mo.md("## Time surfaces\n\nAt the true flow the residual is white where the identity holds; "
                     "grey: undefined (masked variants)."),
               mo.hstack(_shown[:3], justify="start"), mo.hstack(_shown[3:], justify="start")])
    return


@app.cell
def _(chosen, mo, nv, plane):
    _images = nv.warped_image_captions(nv.warped_images(plane, chosen), chosen)
    mo.vstack([mo.md("## Image of warped events\n\nSharpest (highest variance) at the true flow."),
               mo.hstack([mo.image(_rgb, caption=_caption, width=max(240, _rgb.shape[1]),
                                   style={"image-rendering": "pixelated"}) for _caption, _rgb in _images],
                         justify="start")])
    return


@app.cell
def _(nv):
    grid = nv.landscape_grid()
    return (grid,)


@app.cell
def _(grid, nv, plane, variant):
    matching_loss = nv.make_notebook_loss("surface_matching", plane, variant.value)
    matching = (f"surface matching, {variant.value!r}", nv.landscape(matching_loss, grid),
                nv.descent_path(matching_loss, bound=grid[-1]))
    return (matching,)


@app.cell
def _(grid, nv, plane):
    variance_loss = nv.make_notebook_loss("variance", plane)
    variance = ("variance (minus)", nv.landscape(variance_loss, grid), nv.descent_path(variance_loss, bound=grid[-1]))
    return (variance,)


@app.cell
def _(chosen, grid, matching, mo, nv, plane, variance):
    _ends = ", ".join(f"{name.split(',')[0]} ends at ({path.flows[-1][0]:.2f}, {path.flows[-1][1]:.2f})"
                      for name, _, path in (matching, variance))
    mo.vstack([mo.md("## Loss landscapes\n\nEach scaled to 0 (dark) .. 1 (bright) over the grid; + the truth, "
                     "x the chosen flow, cyan the path of normalised gradient descent from zero "
                     f"(`descent_path`): {_ends} px per dt. The variance warps at most "
                     f"{nv.VARIANCE_EVENT_BUDGET:,} of the window's events (1 in k), to redraw within a second."),
               nv.landscapes_figure(grid, [matching, variance], plane.true_flow, chosen)])
    return


if __name__ == "__main__":
    app.run()
