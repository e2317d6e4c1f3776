"""Matplotlib map of the escort mission (``render_mode="rgb_array"`` or ``"human"``).

Drawn: each radar (triangle, coloured by band) with its *current* detection range against
the bomber (the closed curve: the range toward every bearing, jamming included) and a ring
for its unjammed range; "L" (located) and "B" (band known) marks and the estimated position
(x) of ranked radars with their slot number; the fire units' engagement ranges; the UAVs
(dead ones greyed) with their scan sectors and a line to the radar each one jams effectively
(dashed: jamming with no effect); the bomber and its waypoint; the release point, green
while safe.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from envs.escort import physics

if TYPE_CHECKING:
    from envs.escort.env import EscortEnv

_BAND_COLOURS = ("tab:orange", "tab:purple", "tab:brown")
_BEARINGS = np.radians(np.arange(0.0, 360.0, 3.0))


class EscortRenderer:
    """Draws an :class:`EscortEnv` with matplotlib (Agg canvas for arrays, a window for ``human``).

    :param env: the environment to draw
    :param size_inches: figure size
    :param dpi: resolution of the returned image
    """

    def __init__(self, env: EscortEnv, size_inches: float = 7.0, dpi: int = 100) -> None:
        import matplotlib

        self.env = env
        self.human = env.render_mode == "human"
        if not self.human:
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        self.plt = plt
        self.fig, self.ax = plt.subplots(figsize=(size_inches, size_inches), dpi=dpi)
        # tight_layout adjusts the current margins, so each frame starts from the same ones: a frame depends only
        # on the state drawn, not on the frames drawn before it.
        params = self.fig.subplotpars
        self._margins = {key: getattr(params, key) for key in ("left", "right", "bottom", "top", "wspace", "hspace")}
        if self.human:
            plt.ion()
            plt.show(block=False)

    def _detection_curve(self, radar: int) -> NDArray[np.float64]:
        """The radar's current bomber detection range toward every bearing of ``_BEARINGS`` (km)."""
        env, cfg = self.env, self.env.cfg
        base = env.radar_pos[radar]
        unit = np.stack([np.sin(_BEARINGS), np.cos(_BEARINGS)], axis=1)
        jam = np.zeros(len(_BEARINGS))
        jammers = np.flatnonzero(env.jam_effective[:, radar])
        for j in jammers:
            rel = env.uav_pos[j] - base
            dist = max(float(np.hypot(*rel)), 1e-2)
            theta = np.degrees(np.arccos(np.clip(unit @ (rel / dist), -1.0, 1.0)))
            gain = physics.antenna_gain(theta, cfg.radar_beamwidth_deg, env._g_t, cfg.sidelobe_k, cfg.smooth_gain)
            jam += env._c_jam * env.jam_power[j] * gain / dist**2
        reach = env.bomber_detection_range_km * (env._noise / (env._noise + jam)) ** 0.25
        return base[None, :] + unit * reach[:, None]

    def draw(self, human: bool = False) -> NDArray[np.uint8] | None:
        """Redraw the map.

        :param human: show it in a window instead of returning an array
        :return: ``(H, W, 3)`` ``uint8`` image, or ``None`` for ``human``
        """
        env, cfg, ax = self.env, self.env.cfg, self.ax
        ax.clear()
        half = cfg.map_half_size_km
        ax.set_xlim(-half, half)
        ax.set_ylim(-half, half)
        ax.set_aspect("equal")
        ax.set_xlabel("east (km)")
        ax.set_ylabel("north (km)")
        ax.set_title(f"t = {env.t} s   safe streak {env.safe_streak} s   UAVs alive {int(env.alive.sum())}/{env.n_agents}")
        ax.plot(0.0, 0.0, marker="*", color="k", markersize=12)
        for f, pos in enumerate(env.fire_pos):
            ax.add_patch(self.plt.Circle(pos, cfg.fire_range_km, fill=False, color="red", alpha=0.25, linestyle=":"))
            ready = env.fire_reload[f] <= 0
            ax.plot(*pos, marker="s", color="red" if ready else "salmon", markersize=7)
        slot_of = {int(r): s for s, r in enumerate(env.rank_order)}
        for r, pos in enumerate(env.radar_pos):
            colour = _BAND_COLOURS[int(env.radar_band[r])]
            ax.add_patch(self.plt.Circle(pos, env.bomber_detection_range_km, fill=False, color=colour, alpha=0.2))
            curve = self._detection_curve(r)
            ax.fill(curve[:, 0], curve[:, 1], color=colour, alpha=0.12)
            ax.plot(*pos, marker="^", color=colour, markersize=9, markeredgecolor="k" if env.covers[r] else colour)
            marks = ("L" if env.located[r] else "") + ("B" if env.band_known[r] else "")
            if marks:
                ax.annotate(marks, pos, textcoords="offset points", xytext=(6, 6), fontsize=8)
            if r in slot_of:
                est = env.estimate[r]
                ax.plot(*est, marker="x", color="k", markersize=6)
                ax.annotate(str(slot_of[r] + 1), est, textcoords="offset points", xytext=(-10, -10), fontsize=8)
        for i, pos in enumerate(env.uav_pos):
            if not env.alive[i]:
                ax.plot(*pos, marker="o", color="grey", markersize=5, alpha=0.5)
                continue
            if env.has_recon:
                centre = 90.0 - env.scan_dir[i]
                wedge = self._wedge(pos, env._scan_depth, centre - 0.5 * cfg.scan_width_deg, centre + 0.5 * cfg.scan_width_deg)
                ax.add_patch(wedge)
            target = int(env.jam_target[i])
            if target >= 0 and env.jam_power[i] > 0:
                style = "-" if env.jam_effective[i].any() else "--"
                ax.plot(*zip(pos, env.radar_pos[target]), color="tab:blue", linewidth=0.8, linestyle=style)
            ax.plot(*pos, marker="o", color="tab:red" if env.tracked[i] else "tab:blue", markersize=6)
        ax.plot(*env.bomber_waypoint, marker="+", color="k")
        ax.plot(*env.bomber_pos, marker="D", color="k", markersize=7)
        ax.plot(
            *env.release_point,
            marker="o",
            markersize=10,
            fillstyle="none",
            color="tab:green" if env.point_safe else "tab:red",
            markeredgewidth=2,
        )
        self.fig.subplots_adjust(**self._margins)
        self.fig.tight_layout()
        if human:
            self.fig.canvas.draw_idle()
            self.fig.canvas.flush_events()
            self.plt.pause(1.0 / env.metadata["render_fps"])
            return None
        self.fig.canvas.draw()
        image = np.asarray(self.fig.canvas.buffer_rgba())[..., :3]
        return image.copy()

    def _wedge(self, centre: NDArray[np.float64], radius: float, theta1: float, theta2: float) -> Any:
        from matplotlib.patches import Wedge

        return Wedge(tuple(centre), radius, theta1, theta2, color="tab:blue", alpha=0.06)

    def close(self) -> None:
        """Close the figure."""
        self.plt.close(self.fig)
