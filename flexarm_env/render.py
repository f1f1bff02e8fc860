"""Drawing of the arm for ``render_mode="rgb_array"``, deflection magnified."""

from __future__ import annotations

import numpy as np

from flexarm_env.params import LinkParams


def beam_shape(theta_m: float, theta_t: float, length: float, magnify: float, points: int = 40) -> np.ndarray:
    """Points ``(x, y)`` (m) of the beam: a cantilever with a tip load, deflection × ``magnify``.

    The base leaves at angle ``θm``; the tip lies at angle ``θm + magnify (θt − θm)`` seen from
    the base, along the static deflection curve ``w(s) ∝ (3 s² l − s³) / (2 l³)``.
    """
    s = np.linspace(0.0, length, points)
    tip_offset = magnify * (theta_t - theta_m) * length
    w = tip_offset * (3 * s**2 * length - s**3) / (2 * length**3)
    c, n = np.array([np.cos(theta_m), np.sin(theta_m)]), np.array([-np.sin(theta_m), np.cos(theta_m)])
    return s[:, None] * c + w[:, None] * n


def draw_arm(
    theta_m: float,
    theta_t: float,
    theta_ref: float,
    mass: float,
    link: LinkParams,
    magnify: float = 20.0,
    size: int = 320,
) -> np.ndarray:
    """RGB image ``(size, size, 3)`` uint8 of the arm, the reference direction and the payload."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size / 80, size / 80), dpi=80)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    r = 1.25 * link.length
    ax.set_xlim(-r, r)
    ax.set_ylim(-r, r)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.plot([-r, r], [0, 0], color="0.85", lw=1)
    ax.plot([0, link.length * np.cos(theta_ref)], [0, link.length * np.sin(theta_ref)], "--", color="0.6", lw=1)
    xy = beam_shape(theta_m, theta_t, link.length, magnify)
    ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=3)
    ax.plot(xy[-1, 0], xy[-1, 1], "o", color="tab:red", ms=4 + 3 * mass)
    ax.plot(0, 0, "s", color="k", ms=8)
    ax.text(-r * 0.95, -r * 0.9, f"m = {mass:.2f} kg, deflection x{magnify:g}", fontsize=8)
    canvas.draw()
    image = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    return image
