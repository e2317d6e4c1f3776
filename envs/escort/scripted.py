"""A scripted, observation-only escort policy: scout, cross-locate, rank, gather, jam.

:class:`ScriptedPolicy` maps the observations of the whole team to its actions; it reads
nothing of the env's state, only the scenario's constants (map size, speeds, the radars'
nominal ranges, which red knows as doctrine) and the observation layout. It is the evidence
that the mission can be done, and a reference row for comparison tables.

The plan, in three phases shared by the team:

1. **scout**: the UAVs fan out line abreast across red's axis and advance toward the target,
   sweeping their sectors over the forward +-60 degrees; a UAV that is warned (a radar
   detected it) backs off, and no UAV steps within ``clearance_km`` of a known radar it does
   not jam (a UAV jams the nearest known radar within 60 km for self-protection). The phase
   ends when every radar is ranked, or when at least three threats are known and no new
   radar has been ranked for ``settle_s`` after the advance, or at ``scout_max_s``.
2. **gather**: every UAV is given a threat (a ranked radar whose estimated distance to the
   release point is within the bomber's nominal detection range plus a margin), one each
   in ranking order, spare UAVs doubling up on the threats nearest to the point; all fly to
   one staging point behind the release point, clear of every known radar, jamming their
   threat on the way.
3. **ingress and hold**: once gathered (or, after ``gather_max_s``, with the UAVs already at
   the staging point if they can jam every threat), the stack flies to the release point as
   one: every member repeats the move of the stack's centre, so the group stays within half
   a kilometre. Every radar-to-point line passes through the point, so the stacked swarm is
   in the main lobe of each threat's own jammer all the way in and at the point itself: it
   protects itself and the bomber, whatever the error of the radars' position estimates.
   The UAVs jam at heavy intensity in the captured band and the bomber flies in.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from envs.escort.env import OWN_FEATURES, SLOT_FEATURES, EscortEnv

_EAST, _WEST, _SOUTH, _NORTH, _HOVER = 0, 1, 2, 3, 4
_LEFT, _RIGHT, _KEEP = 0, 1, 2
_MOVES = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, -1.0], [0.0, 1.0], [0.0, 0.0]])  # east, west, south, north, hover


class ScriptedPolicy:
    """Observation-only scripted policy for :class:`envs.escort.EscortEnv`.

    :param env: the env (only its constants and observation layout are read)
    :param spread_km: half-width of the scouting line abreast
    :param advance_km: how far the scouting line advances from the start toward the target
    :param clearance_km: distance kept from known radars that the UAV does not jam
    :param threat_margin_km: margin added to the bomber's nominal range when picking threats
    :param settle_s: seconds without a new ranked radar that end scouting after the advance
    :param scout_max_s: latest end of scouting
    :param gather_max_s: how long to wait for the whole swarm to gather before flying in with
        the UAVs already at the staging point (if they can jam every threat)
    :param ingress_deadline_s: fly in from the staging point with whoever is there by then
    :param sweep_deg: the scan sweeps over +- this angle around the advance direction
    """

    def __init__(
        self,
        env: EscortEnv,
        spread_km: float = 60.0,
        advance_km: float = 50.0,
        clearance_km: float = 52.0,
        threat_margin_km: float = 6.0,
        settle_s: float = 60.0,
        scout_max_s: float = 450.0,
        gather_max_s: float = 300.0,
        ingress_deadline_s: float = 700.0,
        sweep_deg: float = 60.0,
    ) -> None:
        base = env.unwrapped if hasattr(env, "unwrapped") else env
        if not isinstance(base, EscortEnv):
            raise TypeError(f"ScriptedPolicy needs an EscortEnv, got {type(base).__name__}")
        self.env = base
        cfg = base.cfg
        self.agents = list(base.possible_agents)
        self.nvec = base.nvec.copy()
        self.variant = base.variant
        self.has_recon = base.has_recon
        self.has_jam = base.has_jam
        self.n_radars = cfg.n_radars
        self.n_slots = base.n_slots
        self.layout = base.obs_layout
        self.diag = base.map_diagonal_km
        self.half = cfg.map_half_size_km
        self.speeds = np.asarray(cfg.uav_speeds_kms, dtype=np.float64)
        self.scan_width = cfg.scan_width_deg
        self.bomber_range = base.bomber_detection_range_km
        self.max_cycles = base.max_cycles
        self.spread_km = spread_km
        self.advance_km = advance_km
        self.clearance_km = clearance_km
        self.threat_margin_km = threat_margin_km
        self.settle_s = settle_s
        self.scout_max_s = scout_max_s
        self.gather_max_s = gather_max_s
        self.ingress_deadline_s = ingress_deadline_s
        self.sweep_deg = sweep_deg
        self.reset()

    def reset(self) -> None:
        """Forget the episode (called automatically when the observations show time 0)."""
        n = len(self.agents)
        self.phase = "scout" if self.has_recon and self.has_jam else ("gather" if self.has_jam else "scout")
        self.phase_start = 0
        self.last_new_rank = 0
        self.n_ranked = 0
        self.sweep_sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
        self.retreat = np.zeros(n, dtype=np.int64)
        self.stack = np.ones(n, dtype=bool)  # the UAVs that fly in together
        self._roles: NDArray[np.int64] | None = None
        self._roles_key: tuple[Any, ...] | None = None
        self.staging: NDArray[np.float64] | None = None

    # ------------------------------------------------------------------------------------------

    def _parse(self, observations: dict[str, NDArray[np.float32]]) -> dict[str, Any]:
        lay, diag = self.layout, self.diag
        obs = np.stack([np.asarray(observations[a], dtype=np.float64) for a in self.agents])
        alive = obs[:, lay["alive"]] > 0.5
        pos = obs[:, lay["position"]] * diag  # relative to the swarm's start centre
        slots = obs[:, lay["slots"]].reshape(len(self.agents), self.n_radars, SLOT_FEATURES)
        live = int(np.flatnonzero(alive)[0]) if alive.any() else 0
        ref = slots[live]
        occupied = ref[:, 3] > 0.5
        k = int(occupied.sum())
        radars = pos[live] + ref[:k, 0:1] * diag * ref[:k, 1:3]
        bands = np.argmax(ref[:k, 5:8], axis=1)
        release = pos[live] + obs[live, lay["release"]] * diag
        return {
            "alive": alive,
            "pos": pos,
            "k": k,
            "radars": radars,
            "bands": bands,
            "release": release,
            "warned": obs[:, lay["warned"]] > 0.5,
            "scan": np.degrees(np.arctan2(obs[:, lay["scan"].start], obs[:, lay["scan"].start + 1])),
            "time": round(float(obs[live, lay["time"]]) * self.max_cycles),
            "safe": obs[live, lay["safe"]] > 0.5,
        }

    def __call__(self, observations: dict[str, NDArray[np.float32]]) -> dict[str, NDArray[np.int64]]:
        """Choose every agent's action from the team's observations.

        :param observations: agent -> observation (as returned by ``reset``/``step``)
        :return: agent -> action in the env's ``MultiDiscrete``
        """
        o = self._parse(observations)
        if o["time"] == 0:
            self.reset()
        t = o["time"]
        n = len(self.agents)
        if o["k"] > self.n_ranked:
            self.last_new_rank = t
        self.n_ranked = o["k"]
        release = o["release"]
        forward = release / max(np.hypot(*release), 1e-9)  # from the start centre toward the point
        lateral = np.array([forward[1], -forward[0]])
        threats = self._threats(o)
        assignment = self._assign(o, threats)
        self._advance_phase(o, t, threats, forward)

        goals = np.empty((n, 2))
        protect = np.full(n, -1, dtype=np.int64)  # the known radar each UAV jams (slot index)
        if self.phase == "scout":
            offsets = np.linspace(-self.spread_km, self.spread_km, n) if n > 1 else np.zeros(1)
            progress = min(1.0, t * self.speeds[1] / max(self.advance_km, 1e-9))
            goals[:] = offsets[:, None] * lateral[None, :] + (progress * self.advance_km) * forward[None, :]
            protect = self._nearest_known(o)
        elif self.phase == "gather":
            goals[:] = self._staging_point(o, threats, forward)
            protect = assignment
        else:
            goals[:] = o["release"]
            protect = assignment
            # The stack moves as one: every member repeats the move of the stack's centre.
            members = np.flatnonzero(self.stack & o["alive"])
            centre = o["pos"][members].mean(axis=0) if members.size else o["release"]
            stack_move = self._steer_point(centre, o["release"], np.zeros((0, 2)))

        actions: dict[str, NDArray[np.int64]] = {}
        for i, agent in enumerate(self.agents):
            if not o["alive"][i]:
                actions[agent] = np.zeros(len(self.nvec), dtype=np.int64)
                continue
            if self.phase == "ingress" and self.stack[i]:
                direction, gear = stack_move
            elif self.phase == "ingress":
                direction, gear = _HOVER, 0  # stragglers stay out of the way
            else:
                direction, gear = self._steer(o, i, goals[i], protect[i], forward)
            parts = [direction, gear]
            if self.has_recon:
                parts.append(self._sweep(i, o["scan"][i], forward))
            if self.has_jam:
                parts += self._jam_action(protect[i], o)
            actions[agent] = np.asarray(parts, dtype=np.int64)
        return actions

    # ------------------------------------------------------------------------------------------

    def _threats(self, o: dict[str, Any]) -> NDArray[np.int64]:
        """Slots of the ranked radars that (by their estimates) cover the release point."""
        if not o["k"]:
            return np.zeros(0, dtype=np.int64)
        d = np.hypot(*(o["radars"] - o["release"]).T)
        return np.flatnonzero(d < self.bomber_range + self.threat_margin_km)

    def _assign(self, o: dict[str, Any], threats: NDArray[np.int64]) -> NDArray[np.int64]:
        """Slot each UAV jams: threats in ranking order, spares doubling up near the point.

        Recomputed only when the threat list or the set of live UAVs changes, so roles are stable.
        """
        eligible = o["alive"] & self.stack
        key = (tuple(int(x) for x in threats), tuple(bool(x) for x in eligible))
        if self._roles_key == key and self._roles is not None:
            return self._roles
        n = len(self.agents)
        out = np.full(n, -1, dtype=np.int64)
        alive = np.flatnonzero(eligible)
        if threats.size and alive.size:
            d_point = np.hypot(*(o["radars"][threats] - o["release"]).T)
            order = list(threats) + [threats[j] for j in np.argsort(d_point)] * n
            free = list(alive)
            for slot in order[: len(alive)]:
                station = self._station(o, int(slot))
                j = min(free, key=lambda i: float(np.hypot(*(o["pos"][i] - station))))
                out[j] = slot
                free.remove(j)
        self._roles, self._roles_key = out, key
        return out

    def _advance_phase(self, o: dict[str, Any], t: int, threats: NDArray[np.int64], forward: NDArray[np.float64]) -> None:
        if not self.has_jam:
            return
        if self.phase == "scout":
            advanced = t * self.speeds[1] >= self.advance_km
            everything = o["k"] >= self.n_radars
            settled = advanced and threats.size >= 3 and t - self.last_new_rank >= self.settle_s
            if everything or settled or t >= self.scout_max_s:
                self.phase, self.phase_start = "gather", t
        elif self.phase == "gather":
            staging = self._staging_point(o, threats, forward)
            d = np.hypot(*(o["pos"][o["alive"]] - staging).T)
            at_staging = (np.hypot(*(o["pos"] - staging).T) < 1.0) & o["alive"]
            enough = at_staging.sum() >= max(threats.size, 1)
            everyone = d.size and d.max() < 0.5
            late = t - self.phase_start >= self.gather_max_s or t >= self.ingress_deadline_s
            if everyone or (late and (enough or t >= self.ingress_deadline_s) and at_staging.any()):
                self.phase, self.phase_start = "ingress", t
                self.stack = at_staging

    def _station(self, o: dict[str, Any], slot: int) -> NDArray[np.float64]:
        """Jamming station of a radar's jammer: the release point itself.

        Every radar-to-point line passes through the point, so a swarm stacked there is on
        every threat's line at once: each radar sees all the UAVs, and the bomber, in the
        main lobe of its own jammer, whatever the error of its position estimate.
        """
        del slot
        return o["release"]

    def _staging_point(
        self, o: dict[str, Any], threats: NDArray[np.int64], forward: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The point behind the release point, nearest to it, clear of every known radar."""
        if self.staging is not None and self.phase != "scout":
            return self.staging
        lateral = np.array([forward[1], -forward[0]])
        back = np.arange(10.0, 90.0, 5.0)
        side = np.arange(-60.0, 61.0, 10.0)
        grid = o["release"][None, None, :] - back[:, None, None] * forward + side[None, :, None] * lateral
        grid = grid.reshape(-1, 2)
        if o["k"]:
            clear = np.hypot(*(grid[:, None, :] - o["radars"][None, :, :]).transpose(2, 0, 1)).min(axis=1)
        else:
            clear = np.full(len(grid), np.inf)
        # The safe point that the farthest UAV reaches soonest (then: nearest to the release point).
        alive_pos = o["pos"][o["alive"]]
        reach = np.hypot(*(grid[:, None, :] - alive_pos[None, :, :]).transpose(2, 0, 1)).max(axis=1) if len(alive_pos) else 0.0
        dist = reach + 0.5 * np.hypot(*(grid - o["release"]).T)
        ok = clear >= self.clearance_km
        pick = int(np.argmin(np.where(ok, dist, np.inf))) if ok.any() else int(np.argmax(clear))
        self.staging = grid[pick]
        return self.staging

    def _nearest_known(self, o: dict[str, Any]) -> NDArray[np.int64]:
        """While scouting, each UAV jams the nearest known radar within 60 km (self-protection)."""
        n = len(self.agents)
        if not o["k"]:
            return np.full(n, -1, dtype=np.int64)
        d = np.hypot(*(o["pos"][:, None, :] - o["radars"][None, :, :]).transpose(2, 0, 1))
        j = np.argmin(d, axis=1)
        return np.where(d[np.arange(n), j] < 60.0, j, -1)

    def _steer(
        self, o: dict[str, Any], i: int, goal: NDArray[np.float64], jammed: int, forward: NDArray[np.float64]
    ) -> tuple[int, int]:
        """Greedy axis-aligned step toward ``goal`` that keeps clear of un-jammed known radars."""
        pos = o["pos"][i]
        if self.phase in ("scout", "gather"):
            if o["warned"][i]:
                self.retreat[i] = 40
            if self.retreat[i] > 0:
                self.retreat[i] -= 1
                goal = pos - forward * 20.0
        others = np.ones(o["k"], dtype=bool)
        if jammed >= 0:
            others[jammed] = False
        return self._steer_point(pos, goal, o["radars"][others])

    def _steer_point(
        self, pos: NDArray[np.float64], goal: NDArray[np.float64], hazards: NDArray[np.float64]
    ) -> tuple[int, int]:
        """One axis-aligned step from ``pos`` toward ``goal`` keeping ``clearance_km`` from ``hazards``."""
        delta = goal - pos
        if float(np.abs(delta).max()) < self.speeds[0] and not hazards.size:
            return _HOVER, 0
        # Score the four axis moves (at the largest speed not overshooting that axis) and hovering:
        # distance left to the goal, plus a steep penalty for every km inside the clearance.
        along = np.abs(_MOVES @ delta)
        gear = np.maximum(np.searchsorted(self.speeds, along + 1e-9, side="right") - 1, 0)
        step = self.speeds[gear] * (np.arange(5) != _HOVER)
        nxt = pos[None, :] + _MOVES * step[:, None]
        score = np.hypot(*(goal[None, :] - nxt).T)
        if hazards.size:
            gap = np.hypot(*(hazards[None, :, :] - nxt[:, None, :]).transpose(2, 0, 1))
            score = score + 10.0 * np.maximum(self.clearance_km - gap, 0.0).sum(axis=1)
        best = int(np.argmin(score))
        return best, int(gear[best]) if best != _HOVER else 0

    def _sweep(self, i: int, scan_deg: float, forward: NDArray[np.float64]) -> int:
        """Rotate the sector back and forth across +- ``sweep_deg`` around the advance direction."""
        axis = np.degrees(np.arctan2(forward[0], forward[1]))
        off = (scan_deg - axis + 180.0) % 360.0 - 180.0
        if off + self.sweep_deg * 0.5 >= self.sweep_deg:
            self.sweep_sign[i] = -1.0
        elif off - self.sweep_deg * 0.5 <= -self.sweep_deg:
            self.sweep_sign[i] = 1.0
        return _RIGHT if self.sweep_sign[i] > 0 else _LEFT

    def _jam_action(self, slot: int, o: dict[str, Any]) -> list[int]:
        if self.variant == "paper":
            if slot < 0:
                return [0, 0, 0]
            return [int(slot), 3, int(o["bands"][slot])]
        return [0 if slot < 0 else 1 + 3 * int(slot) + 2]


def run_episode(env: EscortEnv, policy: Any, seed: int) -> dict[str, float]:
    """Play one episode with ``policy`` (a callable from observations to actions).

    :param env: the env
    :param policy: callable ``observations -> actions``
    :param seed: the episode's seed
    :return: the episode's metrics (``infos[agent]["episode_metrics"]`` of the last step)
    """
    obs, _ = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    infos: dict[str, dict[str, Any]] = {}
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs))
    return next(iter(infos.values()))["episode_metrics"]


__all__ = ["OWN_FEATURES", "ScriptedPolicy", "run_episode"]
