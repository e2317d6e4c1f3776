"""EscortEnv: the UAV-swarm electronic-warfare escort mission of the MA2DBT paper.

A native PettingZoo ``ParallelEnv``. Red's reconnaissance-and-jamming UAVs (the agents) must
find blue's surveillance radars, cross-locate them, learn their bands, and jam those that
cover the release point until a scripted bomber can fly in and release; blue's fire units
shoot any UAV a radar tracks. Sources: Gao et al., "A Sequential Decision Algorithm of
Reinforcement Learning for Composite Action Space" (IEEE Access), section II, eqs. 1-10 and
Table 1; the first author's thesis, chapter 3 (action lists, observation, reward eq. 3-13)
and Table 6-2 (metrics); ``docs/escort_env.md`` (defaults and fixes: the "spec" below, as in
:mod:`envs.escort.config`).

=====================  ==========================================================
Import                 ``from envs.escort import parallel_env``
Agents                 ``uav_0`` ... ``uav_{n-1}`` (``n_agents=6`` by default, any n >= 1)
Action space           ``MultiDiscrete([5, 3, 3, 7, 4, 3])`` (variant ``"paper"``, level ``"full"``)
Observation space      ``Box(-1, 1, (101,), float32)`` with 7 radars
State space            ``Box(-1, 1, (6 * 16 + 7 * 13 + 2 * 3 + 8 + 1,), float32)`` = ``(202,)``
Parallel API           yes; ``state()`` for centralised critics
Render modes           ``"rgb_array"`` (matplotlib map), ``"human"``
Gymnasium id           ``EscortEnv-v0`` (team view, see :mod:`envs`)
Compiled step          ``fast=None`` (default): the step compiled in C when a C compiler is
                       found (:mod:`envs.escort.fast_step`, same trajectories), else numpy;
                       ``fast=False``: numpy; ``fast=True``: compiled or ``RuntimeError``
=====================  ==========================================================

Map and time
------------
Flat 2-D map in km, target of the mission at the origin, ``x`` east and ``y`` north, bearings
clockwise from north. One step is one second; an episode ends when the bomber releases
(success), when every UAV is destroyed, or after ``max_cycles = 1000`` steps (thesis'
episode length; truncation). Red comes from the south: the release point lies
``release_distance_km = 35`` south of the target, the swarm starts line abreast
``start_distance_km = 120`` south of it, the bomber holds ``bomber_hold_distance_km = 20``
behind the release point.

Blue: ``n_radars = 7`` omnidirectional surveillance radars at uniform bearings and radii of
20-80 km around the target (spec), no two closer than 10 km, each with a seeded band
(low/mid/high); ``n_fire_units = 2`` fire units uniform within 10 km of the target. A layout
is drawn from the seed until it satisfies ``min_covering_radars <= (radars that see the
bomber at the release point unjammed) <= max_covering_radars`` (3 and 4: the paper's "at
least three", "about three to four") and keeps every radar ``start_clearance_km = 45`` from
every UAV start; after ``max_layout_tries = 200`` failures ``reset`` raises ``ValueError``.

Agents' actions
---------------
Variant ``"paper"`` (paper section II, thesis 3.2.3), six sub-actions per UAV:

=================  =========================================================================
flight direction   0 east, 1 west, 2 south, 3 north, 4 hover
flight speed       0 low, 1 mid, 2 high = ``uav_speeds_kms = (0.1, 0.2, 0.3)`` km/s
scan rotation      0 left, 1 right, 2 keep; the sector turns by its own width (30 degrees)
jam target         slot 1-7 of the current threat ranking (a slot with no radar: no effect)
jam intensity      0 none, 1 light, 2 medium, 3 heavy = ``jam_powers_w = (0, 5, 15, 40)`` W
jam band           0 low, 1 mid, 2 high; a band other than the radar's has no effect
=================  =========================================================================

Variant ``"reduced"`` (thesis 3.2.3, 990 options): flight direction, flight speed, scan
rotation, and one jam sub-action of ``1 + 3 * 7 = 22`` options: 0 = no jamming, ``1 + 3 s + i``
= slot ``s`` (0-based) at intensity light/medium/heavy (``i`` = 0, 1, 2), the band set by rule to
the target's captured band.

Levels (thesis 6.3.2, the "complexity grows" experiment, per-agent sizes for ``"reduced"``):

==========  ============================================================  ==================
``level``   task                                                          reduced / paper
==========  ============================================================  ==================
``recon``   reconnaissance only: flight, speed, scan; no jamming. Ends    ``[5,3,3]`` = 45
            with success once every radar that covers the release point
            is located and band-known.
``jam3``    jamming against 3 radars: the top 3 of the true threat        ``[5,3,10]`` = 150
            ranking are known (position and band) at reset, no scan, no   ``[5,3,3,4,3]``
            reconnaissance; the other radars are there but unknown.
``jam6``    the same with the top 6 known                                 ``[5,3,19]`` = 285
                                                                          ``[5,3,6,4,3]``
``full``    the whole mission                                             ``[5,3,3,22]`` = 990
                                                                          ``[5,3,3,7,4,3]``
==========  ============================================================  ==================

Action masks: ``infos[agent]["action_mask"]`` is Gymnasium's form for ``MultiDiscrete``, a tuple
of ``int8`` arrays, one per sub-action (1 = the option can have an effect), so
``action_space(agent).sample(mask=infos[agent]["action_mask"])`` draws a valid action; the team view
concatenates them into sb3-contrib's flat mask (``envs/masks.py``). A
flight direction that would leave the map, and a jam-target slot (or reduced jam option)
naming no ranked radar, are masked. With no radar ranked, slot 1 stays valid (a no-op) so no
sub-action's mask is all zero. A destroyed UAV's mask allows only option 0 of each
sub-action. Actions outside the space, of the wrong shape, or non-integral raise
``ValueError``; a missing or unknown agent key raises ``KeyError``.

Models
------
Reconnaissance (paper eqs. 1-6): a radar inside a UAV's sector (``scan_width_deg = 30``,
depth ``min(scan_depth_km = 120, radar horizon 4.12 (sqrt(h_uav) + sqrt(h_radar)))``) is
captured with probability ``q = recon_probability = 0.3`` per step, so the first capture is
geometric (eq. 4, mean ``1/q``, eq. 5). Each capture is one reconnaissance result: the UAV's
position and the radar's bearing plus N(0, 2 degrees) noise, shared by the team. A radar's band
is known after ``captures_for_band = 3`` captures (**spec fix**: the paper's "more than three"
is the thesis' "three or more"). A new result and any stored result of the same radar (the
last ``recon_buffer = 32``) cross-locate it when their bearing lines meet ahead of both
observers at 25-155 degrees; the radar's position estimate is the running mean of all such
fixes (a choice: the paper says only that two results locate a radar).

Threat ranking (thesis 3.2.1) of the located-and-band-known radars: first by the share of
the release area (a disc of ``release_area_radius_km = 3``) inside the radar's nominal
unjammed bomber range around its *estimated* position, then by the estimated distance to the
release point (nearer = more threatening). The order is recomputed only when a radar joins
the ranking, so a slot keeps naming the same radar while estimates refine.

Radar detection under jamming (eqs. 7-10): per pulse ``S = P_s / (N + sum_j J_j)`` with
``P_s = P_t G_t^2 lambda^2 sigma / ((4 pi)^3 R^4 L_s)``, ``N = k T_0 B F`` and
``J_j = P_j G_j G(theta_j) lambda^2 gamma_j / ((4 pi)^2 R_j^2 L_j) min(1, df_r / df_j)`` (eq. 9 when
``J >> N``); ``G(theta)`` is eq. 10 as written (``smooth_gain=True``: the smooth main lobe) with
``theta_j`` the angle at the radar between the target and jammer ``j``; ``P_d`` is eq. 7 with the
exact threshold ``Y_0 = gammainccinv(n_0, P_fa)``, clipped at ``P_fa``. The env evaluates eq. 7
through a table of :func:`envs.escort.physics.detection_probability` over S in 0.01 dB steps,
built once (interpolation error < 1e-6, tested). A jammer is a directional spot jammer: it
affects only the radar it targets, and only in that radar's band.

Defaults (spec): S band 3 GHz, ``P_t`` 100 kW, ``G_t`` 33 dBi, ``theta_0.5`` 2 degrees, ``df_r``
1 MHz, ``n_0`` 17, ``k`` 0.06, ``P_fa`` 1e-6; jammer ``G_j`` 10 dBi, ``gamma_j`` 0.5, ``df_j`` 10 MHz;
UAV 0.05 m^2. Calibrated: noise figure 5 dB and system loss 4 dB put the spec's 10 m^2 bomber
at 128 km (P_d = 0.5) and the UAV at 34 km, and one 15 W jammer 30 km out shrinks the 10 m^2
bomber's range to 7.6/15/24/34/48 km at 0/2/5/10/20 degrees off the line, the spec's figures.
The bomber is low-observable, ``bomber_rcs_m2 = 0.5``: seen at 60.7 km unjammed (range ~ sigma^1/4),
and one 15 W jammer 30 km out shrinks that to 3.6/7.2/11/16/23 km at 0/2/5/10/20 degrees off the line.

UAV losses: a UAV is *detected* by a radar in a step with probability ``P_d`` (eq. 7, with all
jamming of that radar), unless it jams that radar effectively (right band): a jamming UAV is
never burned through in the main lobe, so being detected by another radar is what exposes
it (the spec's first option). Fire guidance needs a track: ``track_confirm_looks = 3``
consecutive detections by one radar (calibrated: with independent looks every second,
Swerling I's long tail would let a radar find a UAV loitering at 1.5 times its detection
range within seconds: P_d is still 0.14 per look at 45 km. With three looks the mean wait for
a track, ``1/p + 1/p^2 + 1/p^3``, is 7.5 minutes at 45 km and 14 s at 34 km). A ready fire
unit launches at the nearest tracked live UAV within ``fire_range_km = 90`` (kill probability
0.5, then ``fire_reload_s = 10`` of reload; the missile's flight time is ignored).

Bomber (NPC, never engaged): flies toward the release point at 0.3 km/s while the point is
safe, back toward its waypoint while it is not, and releases when it is at the point and the
point has been safe for ``release_safe_time_s = 10`` consecutive steps. "Safe" (spec) = no
radar detects the bomber at the release point with ``P_d >= 0.5``.

Calibration (the spec's four requirements, each pinned by a test)
------------------------------------------------------------------
(a) With the bomber seen at 60.7 km, radars uniform in bearing and in radius over 20-80 km and
the release point 35 km south of the target, about half of the raw layouts have 3 or 4
radars covering the point (the simulated shares: ``docs/escort_env.md``, Calibration); the
rest, and any layout with a radar within 45 km of a UAV start, are redrawn, so every episode
has 3 or 4 covering radars (checked over 200 seeds with an independent eq. 7 evaluation).
(b) The swarm starts 120 km out, so a 120 km scan reaches the covering radars after a ~50 km
advance, a few hundred of the 1000 steps; the scripted policy completes most of its episodes
(its rate on the tuning seeds: ``docs/escort_env.md``; on the evaluation seeds:
``docs/results/escort_env.md``). (c) Only in-band jamming of the radar a
jammer targets has any effect, and the point is safe only when every covering radar is
jammed below it, so a swarm that never jams, or jams out of band, can never make it safe
(tested by stacking the swarm at the point: right band safe, wrong band or no jamming
unsafe, 60 seeds). (d) A fire range of 90 km from within 10 km of the target reaches every
radar's airspace, so a UAV flying at a radar without jamming it is tracked and shot (20
seeds, within 150 s of coming within 51 km of a radar).

Observation
-----------
Per agent, ``float32`` in [-1, 1]; distances and positions divided by the map diagonal ``D``
(424 km); bearings as (sin, cos); a destroyed UAV sees zeros. Layout (7 radars, 101 values):

==========  ==================================================================================
0-1         own position relative to the swarm's start centre / D
2-3         scan direction (sin, cos)
4-5         heading (sin, cos); (0, 0) when hovering
6           speed / top speed
7           alive flag
8           warned: some radar detected this UAV this step (radar warning receiver)
9           own jam intensity / heavy
10-86       7 threat-ranking slots x 11, zeros when empty: distance / D, bearing (sin, cos),
            located flag, band-known flag, band one-hot (3), current jam effect on that radar
            (the fractional reduction of its bomber detection range toward the release point),
            estimated coverage of the release area, "I am jamming this slot" flag
87-89       release point relative to the UAV (dx, dy) / D, distance / D
90-98       bomber relative to the UAV (dx, dy) / D, phase one-hot (holding, ingress, at the
            point, released), release point safe flag, safe streak / 10 (capped at 1),
            elapsed time / max_cycles
99          captured some radar this step
100         share of the radars located and band-known
==========  ==================================================================================

``state()`` (global, for centralised critics): per UAV position / D, scan (sin, cos), alive,
speed, jam power, tracked, warned, effective jam target one-hot (7); per radar true position,
band one-hot, covers-the-point flag, located, band-known, ranked, capture progress, jam
effect, ``P_d`` of the bomber at the point, estimate error / D; per fire unit position and
reload; bomber position, phase one-hot, safe flag, streak; elapsed time.

Reward
------
One team reward, the same for every agent (thesis 3.2.3), per step:

* approach (thesis eq. 3-13, reconstructed): per live UAV, with ``d`` its distance to the
  nearest radar and ``d_j = jam_range_km = 75``: ``reward_closing = 0.01`` per km closed while
  ``d > d_j``; ``reward_hold = 0.001`` per step in the holding band ``0.6 d_j <= d <= d_j``; below it
  ``reward_hold * d / (0.6 d_j)`` (no reward for diving under the radars). Retreats cost nothing, so a UAV
  flying to and fro beyond ``d_j`` collects closing reward without getting anywhere;
  ``closing_potential=True`` pays instead the decrease of ``max(d, d_j)`` (negative for a retreat:
  potential-based shaping, which no loop can farm);
* reconnaissance: ``reward_recon = +1`` per radar newly located and band-known;
* jamming: ``reward_jam = 0.01`` times the summed detection-range reduction of the radars that
  cover the release point, plus ``reward_safe = 0.05`` per step while the point is safe;
* loss: ``-reward_loss = -2`` per UAV destroyed;
* success: ``reward_success = +10`` on release (level ``recon``: on locating every covering
  radar). Not in the thesis: the episode ends at release, and without it the per-step safe
  reward would make completing the mission a loss of future reward.
* blinding (not in the thesis, off by default): ``reward_blind = 0`` per step times the number of
  covering radars that do not see the bomber at the release point (``P_d < safe_pd``); when all
  of them are blind the point is safe.

The reward is the weighted sum of these terms, computed in one place for the numpy and the compiled
step (``envs/escort/reward.py``).

Metrics
-------
At the episode's last step every agent's info holds ``episode_metrics`` (paper Table 1,
thesis Table 6-2): ``located_radars`` (located and band-known) and ``located_fraction``
(``/ n_radars``), ``recon_results``, ``scout_efficiency`` (share of results used in at least
one cross-location fix), ``recon_cooperation`` (share of fixes whose two results come from
different UAVs), ``blue_guided_fire`` (launches), ``jamming_efficiency`` (mean over steps and
radars of the detection-range reduction toward the release point), ``jamming_cooperation``
(share of (radar, step) pairs jammed effectively by at least one UAV that are jammed by two
or more), ``access_time`` (longest run of consecutive safe steps), ``completion``
(``min(1, access_time / 10)``), ``success`` (0/1), ``uav_losses``, and ``episode_length``.
Not in the paper, to see how far jamming gets toward a safe point: ``covering_radars`` (the
layout's radars that see the bomber at the release point unjammed), ``blinded_radars`` (mean
over steps of how many of them jamming keeps from seeing it there, ``P_d < safe_pd``) and
``max_blinded`` (the most at once; the point is safe at a step exactly when all
``covering_radars`` are blind). ``decision_time`` is the evaluator's to measure.

Deliberate deviations from the paper / spec
-------------------------------------------
* ``fire_range_km = 90`` instead of "about 40": radars lie up to 80 km from the target and a
  UAV diving at any of them must be engageable (calibration (d)).
* ``track_confirm_looks = 3`` consecutive detections before fire guidance (see above).
* Level ``jam6`` has ``1 + 3 * 6 = 19`` jam options (285 per agent) where the thesis reports
  330 (= 5 * 3 * 22, seven slots); six slots keep the levels consistent with ``jam3``'s 150.
* The map edge stops a UAV (the flight mask marks it); it is a wall, not an input clamp.
* A position estimate is clipped to the map (red knows the theatre's extent).
"""

from __future__ import annotations

import functools
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from envs.escort import fast_step, physics
from envs.escort.config import EscortConfig
from envs.escort.reward import TERMS, team_reward, weights
from envs.masks import mask_slices

#: Level name -> number of pre-known radars (``None``: none, reconnaissance on).
LEVELS: dict[str, int | None] = {"recon": None, "jam3": 3, "jam6": 6, "full": None}
#: Action-space variants.
VARIANTS: tuple[str, ...] = ("paper", "reduced")

# Unit vectors of the flight directions east, west, south, north, hover.
_DIRECTIONS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, -1.0], [0.0, 1.0], [0.0, 0.0]])
_HOVER = 4
_ROTATION = np.array([-1.0, 1.0, 0.0])  # left, right, keep (in sector widths)
_PHASE_HOLD, _PHASE_INGRESS, _PHASE_AT_POINT, _PHASE_RELEASED = 0, 1, 2, 3

OWN_FEATURES = 10
SLOT_FEATURES = 11
TAIL_FEATURES = 3 + 9 + 2
RADAR_STATE_FEATURES = 13
FIRE_STATE_FEATURES = 3
BOMBER_STATE_FEATURES = 8


class EscortEnv(ParallelEnv):
    """The escort mission as a PettingZoo ParallelEnv (see the module docstring for the page).

    :param n_agents: number of UAVs (agents ``uav_0`` ...), >= 1
    :param level: ``"recon"``, ``"jam3"``, ``"jam6"`` or ``"full"`` (the thesis' four complexity levels)
    :param variant: ``"paper"`` (six sub-actions) or ``"reduced"`` (the thesis' 4-sub-action set)
    :param max_cycles: episode length in steps (truncation)
    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    :param config: a whole :class:`EscortConfig`; keyword arguments override its fields
    :param fast: the step's implementation: ``None`` (default) the compiled step of :mod:`envs.escort.fast_step`
        when it can be built (a C compiler is found; else numpy, with one warning), ``False`` the numpy step,
        ``True`` the compiled step or ``RuntimeError``. Both give the same trajectories; in the compiled one the
        state arrays (``uav_pos``, ``alive``, ...) are updated in place, so copy one to keep a snapshot
    :param scenario: any field of :class:`EscortConfig` (every number of the scenario)
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "escort_v0",
        "render_modes": ["rgb_array", "human"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        n_agents: int = 6,
        level: str = "full",
        variant: str = "paper",
        max_cycles: int = 1000,
        render_mode: str | None = None,
        config: EscortConfig | None = None,
        fast: bool | None = None,
        **scenario: Any,
    ) -> None:
        if level not in LEVELS:
            raise ValueError(f"unknown level {level!r}; choose one of {sorted(LEVELS)}")
        if variant not in VARIANTS:
            raise ValueError(f"unknown variant {variant!r}; choose one of {list(VARIANTS)}")
        if not isinstance(n_agents, (int, np.integer)) or n_agents < 1:
            raise ValueError(f"n_agents must be an integer >= 1, got {n_agents!r}")
        if max_cycles < 1:
            raise ValueError(f"max_cycles must be >= 1, got {max_cycles!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; choose one of {self.metadata['render_modes']}")
        unknown = sorted(set(scenario) - set(EscortConfig.field_names()))
        if unknown:
            raise TypeError(f"unknown scenario argument(s) {unknown}; valid: {list(EscortConfig.field_names())}")
        base = config if config is not None else EscortConfig()
        cfg = EscortConfig(**{**{name: getattr(base, name) for name in EscortConfig.field_names()}, **scenario})
        cfg.validate()
        known = LEVELS[level]
        if known is not None and known > cfg.n_radars:
            raise ValueError(f"level {level!r} needs at least {known} radars, the scenario has {cfg.n_radars}")

        self.cfg = cfg
        self.level = level
        self.variant = variant
        self.max_cycles = int(max_cycles)
        self.render_mode = render_mode
        self.n_agents = int(n_agents)
        self.possible_agents = [f"uav_{i}" for i in range(self.n_agents)]
        self.agents: list[str] = []

        self.has_recon = known is None
        self.has_jam = level != "recon"
        self.known_radars = 0 if known is None else known
        self.n_slots = cfg.n_radars if known is None else known
        nvec = [5, 3]
        if self.has_recon:
            nvec.append(3)
        if self.has_jam:
            nvec += [self.n_slots, 4, 3] if variant == "paper" else [1 + 3 * self.n_slots]
        self.nvec = np.array(nvec, dtype=np.int64)
        self._offsets = np.concatenate([[0], np.cumsum(self.nvec)])
        self._mask_slices = mask_slices(self.nvec)  # one slice of the flat mask per sub-action
        self._col_scan = 2 if self.has_recon else -1
        self._col_jam = 3 if self.has_recon else 2

        r, n = cfg.n_radars, self.n_agents
        self.obs_dim = OWN_FEATURES + SLOT_FEATURES * r + TAIL_FEATURES
        self.state_dim = (
            n * (9 + r) + RADAR_STATE_FEATURES * r + FIRE_STATE_FEATURES * cfg.n_fire_units + BOMBER_STATE_FEATURES + 1
        )
        self._obs_spaces = {a: gymnasium.spaces.Box(-1.0, 1.0, (self.obs_dim,), np.float32) for a in self.possible_agents}
        self._act_spaces = {a: gymnasium.spaces.MultiDiscrete(self.nvec) for a in self.possible_agents}
        self.observation_spaces = self._obs_spaces
        self.action_spaces = self._act_spaces
        self.state_space = gymnasium.spaces.Box(-1.0, 1.0, (self.state_dim,), np.float32)

        self._setup_physics()
        self.np_random, self._seed = seeding.np_random(None)
        self._seeded = False
        self._renderer: Any = None
        self._fast: fast_step.FastStep | None = None
        if fast is not False:
            lib = fast_step.load_library()
            if lib is None and fast:
                raise RuntimeError(f"fast=True: the compiled step could not be built ({fast_step.load_error()})")
            if lib is not None:
                self._fast = fast_step.FastStep(self, lib)

    @property
    def fast(self) -> bool:
        """Whether this env steps with the compiled kernel (see the ``fast`` argument)."""
        return self._fast is not None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_fast"] = self._fast is not None  # the kernel's address table is rebuilt on unpickling
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if "_st_buf" in state:
            self._bind_state_views()
        lib = fast_step.load_library() if state["_fast"] else None
        self._fast = fast_step.FastStep(self, lib) if lib is not None else None
        if self._fast is not None and hasattr(self, "uav_pos"):
            self._fast.bind()

    # ------------------------------------------------------------------------------------------
    # spaces
    # ------------------------------------------------------------------------------------------

    @functools.cache  # noqa: B019 - the spaces live as long as the env
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """Observation space of ``agent`` (the same object on every call).

        :param agent: an agent name
        :return: the agent's ``Box``
        """
        return self._obs_spaces[agent]

    @functools.cache  # noqa: B019 - the spaces live as long as the env
    def action_space(self, agent: str) -> gymnasium.spaces.MultiDiscrete:
        """Action space of ``agent`` (the same object on every call).

        :param agent: an agent name
        :return: the agent's ``MultiDiscrete``
        """
        return self._act_spaces[agent]

    # ------------------------------------------------------------------------------------------
    # constants derived from the configuration
    # ------------------------------------------------------------------------------------------

    def _setup_physics(self) -> None:
        cfg = self.cfg
        lam = cfg.wavelength_m
        g_t = float(physics.db_to_linear(cfg.radar_gain_dbi))
        self._g_t = g_t
        self._noise = float(physics.noise_power(cfg.radar_bandwidth_hz, physics.db_to_linear(cfg.noise_figure_db)))
        # Radar equation and jamming equation with ranges in km (factors 1e12 and 1e6).
        self._c_signal = float(
            physics.radar_signal_power(cfg.radar_peak_power_w, g_t, lam, 1.0, 1e3, physics.db_to_linear(cfg.system_loss_db))
        )
        self._c_jam = float(
            physics.jammer_power_at_radar(
                1.0,
                physics.db_to_linear(cfg.jammer_gain_dbi),
                1.0,
                lam,
                cfg.jammer_polarisation,
                1e3,
                cfg.radar_bandwidth_hz,
                cfg.jammer_bandwidth_hz,
                physics.db_to_linear(cfg.jammer_loss_db),
            )
        )
        self._inv_noise = 1.0 / self._noise
        self._threshold = float(physics.detection_threshold(cfg.pfa, cfg.n_pulses))
        # Eq. 7 as a table over S in dB (P_d depends on S alone once n_0 and Y_0 are fixed).
        self._table_db = np.arange(-40.0, 70.0 + 1e-9, 0.01)
        self._table_pd = physics.detection_probability(
            physics.db_to_linear(self._table_db), cfg.n_pulses, self._threshold, cfg.pfa
        )
        self._s_safe = physics.required_sjr(cfg.safe_pd, cfg.n_pulses, self._threshold)
        self._bomber_range = float((self._c_signal * cfg.bomber_rcs_m2 / (self._s_safe * self._noise)) ** 0.25)
        self._uav_range = float((self._c_signal * cfg.uav_rcs_m2 / (self._s_safe * self._noise)) ** 0.25)
        horizon = float(physics.radar_horizon_km(cfg.uav_height_m, cfg.radar_height_m))
        self._scan_depth = min(cfg.scan_depth_km, horizon)
        self._map_diag = 2.0 * np.sqrt(2.0) * cfg.map_half_size_km
        b = np.radians(cfg.release_bearing_deg)
        unit = np.array([np.sin(b), np.cos(b)])
        self.release_point = cfg.release_distance_km * unit
        self.bomber_waypoint = (cfg.release_distance_km + cfg.bomber_hold_distance_km) * unit
        self.start_centre = cfg.start_distance_km * unit
        across = np.array([unit[1], -unit[0]])
        offsets = (np.arange(self.n_agents) - 0.5 * (self.n_agents - 1)) * cfg.start_spacing_km
        self.start_positions = self.start_centre[None, :] + offsets[:, None] * across[None, :]
        self._jam_power_max = max(cfg.jam_powers_w)
        self._jam_powers = np.asarray(cfg.jam_powers_w, dtype=np.float64)
        self._speeds = np.asarray(cfg.uav_speeds_kms, dtype=np.float64)
        sigma = np.concatenate([[cfg.bomber_rcs_m2, cfg.bomber_rcs_m2], np.full(self.n_agents, cfg.uav_rcs_m2)])
        self._signal_unit = self._c_signal * sigma[None, :]
        self._targets = np.zeros((self.n_agents + 2, 2))
        self._targets[0] = self.release_point
        self._speed_table = np.zeros((5, 3))
        self._speed_table[:4] = self._speeds[None, :]
        self._move_table = _DIRECTIONS[:, None, :] * self._speed_table[:, :, None]
        self._rot_table = _ROTATION * cfg.scan_width_deg
        self._cos_half_width = float(np.cos(np.radians(0.5 * cfg.scan_width_deg)))
        self._cos_cross = (
            float(np.cos(np.radians(cfg.cross_min_angle_deg))),
            float(np.cos(np.radians(cfg.cross_max_angle_deg))),
        )
        self._bearing_noise = float(np.radians(cfg.bearing_noise_deg))
        events = self.n_agents * cfg.n_radars
        self._upper = np.triu(np.ones((events, events), dtype=bool), 1)
        self._lower = np.tri(events, events, -1, dtype=bool)
        self._radar_ids = np.arange(cfg.n_radars)
        self._nvec_unsigned = self.nvec.astype(np.uint64)
        self._inv_top_speed = 1.0 / self._speeds[-1]
        self._reward_weights = weights(cfg)
        self._reward_terms = np.zeros(len(TERMS))
        self._inv_top_power = 1.0 / self._jam_power_max
        self._obs_buf = np.zeros((self.n_agents, self.obs_dim))
        self._obs_slots = self._obs_buf[:, OWN_FEATURES : OWN_FEATURES + SLOT_FEATURES * cfg.n_radars].reshape(
            self.n_agents, cfg.n_radars, SLOT_FEATURES
        )
        assert np.shares_memory(self._obs_slots, self._obs_buf)
        self._tail = OWN_FEATURES + SLOT_FEATURES * cfg.n_radars
        self._tail_points = np.stack([self.release_point, self.bomber_waypoint])  # row 1 follows the bomber
        self._shared = np.zeros(9)
        c = self._tail
        #: Where each feature sits in an observation (see the module docstring).
        self.obs_layout: dict[str, int | slice] = {
            "position": slice(0, 2),
            "scan": slice(2, 4),
            "heading": slice(4, 6),
            "speed": 6,
            "alive": 7,
            "warned": 8,
            "jam_power": 9,
            "slots": slice(OWN_FEATURES, c),
            "release": slice(c, c + 2),
            "release_distance": c + 2,
            "bomber": slice(c + 3, c + 5),
            "phase": slice(c + 5, c + 9),
            "safe": c + 9,
            "streak": c + 10,
            "time": c + 11,
            "captured": c + 12,
            "located_share": c + 13,
        }

    def pd_from_sjr(self, sjr: NDArray[np.float64]) -> NDArray[np.float64]:
        """Eq. 7 through the env's table (see the module docstring).

        :param sjr: per-pulse signal to noise-plus-jamming ratios (linear)
        :return: detection probabilities, clipped at ``P_fa``
        """
        with np.errstate(divide="ignore"):
            s_db = 10.0 * np.log10(sjr)
        return np.interp(s_db, self._table_db, self._table_pd)

    def _pd_positive(self, sjr: NDArray[np.float64]) -> NDArray[np.float64]:
        # pd_from_sjr for strictly positive ratios (the env's own: the signal is never zero), without the errstate.
        return np.interp(10.0 * np.log10(sjr), self._table_db, self._table_pd)

    @property
    def bomber_detection_range_km(self) -> float:
        """Unjammed range at which a radar sees the bomber with ``P_d = safe_pd``."""
        return self._bomber_range

    @property
    def map_diagonal_km(self) -> float:
        """The map's diagonal, the unit of the observations' distances and positions."""
        return float(self._map_diag)

    @property
    def uav_detection_range_km(self) -> float:
        """Unjammed range at which a radar sees a UAV with ``P_d = safe_pd``."""
        return self._uav_range

    # ------------------------------------------------------------------------------------------
    # reset
    # ------------------------------------------------------------------------------------------

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, dict[str, Any]]]:
        """Start an episode on a fresh layout.

        :param seed: seeds the env's generator (layouts, detections, noise); ``None`` continues it
        :param options: unused (accepted for the API)
        :return: observations and infos (each with ``action_mask``)
        :raises ValueError: if no layout drawn from the seed satisfies the scenario's constraints
        """
        if seed is not None or not self._seeded:
            self.np_random, self._seed = seeding.np_random(seed)
            self._seeded = True
        self._draw_layout(seed)
        cfg, n, r = self.cfg, self.n_agents, self.cfg.n_radars
        self.agents = list(self.possible_agents)
        self.t = 0
        self.uav_pos = self.start_positions.copy()
        self.alive = np.ones(n, dtype=bool)
        self._all_alive = True
        self._any_alive = True
        b = np.radians(cfg.release_bearing_deg)
        self.scan_dir = np.full(n, np.mod(np.degrees(np.arctan2(-np.sin(b), -np.cos(b))), 360.0))
        scan = np.radians(self.scan_dir)
        self._scan_u = np.stack([np.sin(scan), np.cos(scan)], axis=1)
        self.heading = np.full(n, _HOVER, dtype=np.int64)
        self.speed = np.zeros(n)
        self._no_target = np.full(n, -1, dtype=np.int64)
        self._no_power = np.zeros(n)
        self._no_jamming = np.zeros((n, r), dtype=bool)
        self._no_capture = np.zeros(n, dtype=bool)
        self._zero_radars = np.zeros(r)
        self._clear_jamming()
        self.fire_reload = np.zeros(cfg.n_fire_units)
        self._reloading = False
        self.bomber_pos = self.bomber_waypoint.copy()
        self.bomber_phase = _PHASE_HOLD
        self.safe_streak = 0
        self.max_streak = 0
        self.point_safe = False
        self.track_streak = np.zeros((r, n), dtype=np.int64)
        self.tracked = np.zeros(n, dtype=bool)
        self.warned = np.zeros(n, dtype=bool)
        self.captured_now = self._no_capture
        self._at_edge = False
        # Reconnaissance memory: a ring of the last ``recon_buffer`` results per radar.
        k = cfg.recon_buffer
        self.captures = np.zeros(r, dtype=np.int64)
        self._buf_pos = np.zeros((r, k, 2))
        self._buf_u = np.zeros((r, k, 2))
        self._buf_uav = np.zeros((r, k), dtype=np.int64)
        self._buf_used = np.zeros((r, k), dtype=bool)
        self._buf_valid = np.zeros((r, k), dtype=bool)
        self._buf_next = np.zeros(r, dtype=np.int64)
        self._fix_sum = np.zeros((r, 2))
        self._fix_count = np.zeros(r, dtype=np.int64)
        self.estimate = np.zeros((r, 2))
        self.located = np.zeros(r, dtype=bool)
        self.band_known = np.zeros(r, dtype=bool)
        self.ranked = np.zeros(r, dtype=bool)
        self.rank_order = np.zeros(0, dtype=np.int64)
        self._rank_lookup = np.full(self.n_slots + 1, -1, dtype=np.int64)
        self._slot_template = np.zeros((r, SLOT_FEATURES))
        self.coverage = np.zeros(r)
        self._est_to_point = np.zeros(r)
        self._mask_dirty = True
        # Episode counters.
        self._m = {
            "recon_results": 0,
            "results_used": 0,
            "fixes": 0,
            "fixes_cooperative": 0,
            "blue_guided_fire": 0,
            "jam_effect_sum": 0.0,
            "jammed_radar_steps": 0,
            "cooperative_jam_steps": 0,
            "uav_losses": 0,
            "success": 0,
            "blinded_radar_steps": 0,
            "max_blinded": 0,
        }
        if self.known_radars:
            true_cov = physics.disc_coverage_fraction(self._radar_to_point, self._bomber_range, cfg.release_area_radius_km)
            order = np.lexsort((self._radar_to_point, -true_cov))[: self.known_radars]
            self.located[order] = True
            self.band_known[order] = True
            self.captures[order] = cfg.captures_for_band
            self.estimate[order] = self.radar_pos[order]
            self._update_ranking()
        self._init_state_buffer()
        _, _, dist_u = self._radar_picture()
        self._nearest = dist_u.min(axis=0)
        if self._fast is not None:
            self._fast.bind()  # the compiled step takes over the state (same values, its own buffers)
        obs = self._observations()
        masks = self._action_masks()
        infos = {a: {"action_mask": self._split_mask(mk), "alive": True} for a, mk in zip(self.agents, masks)}
        return obs, infos

    def _draw_layout(self, seed: int | None) -> None:
        cfg, rng = self.cfg, self.np_random
        r = cfg.n_radars
        for _ in range(cfg.max_layout_tries):
            ang = rng.uniform(0.0, 2.0 * np.pi, r)
            rad = rng.uniform(cfg.radar_min_radius_km, cfg.radar_max_radius_km, r)
            pos = np.stack([rad * np.sin(ang), rad * np.cos(ang)], axis=1)
            bands = rng.integers(0, 3, r)
            fu_ang = rng.uniform(0.0, 2.0 * np.pi, cfg.n_fire_units)
            fu_rad = cfg.fire_unit_radius_km * np.sqrt(rng.uniform(0.0, 1.0, cfg.n_fire_units))
            fu = np.stack([fu_rad * np.sin(fu_ang), fu_rad * np.cos(fu_ang)], axis=1)
            sep = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1)) + np.eye(r) * 1e9
            to_point = np.hypot(*(pos - self.release_point).T)
            covering = int(np.sum(to_point < self._bomber_range))
            to_start = np.hypot(*(pos[:, None, :] - self.start_positions[None, :, :]).transpose(2, 0, 1))
            if (
                sep.min() >= cfg.radar_min_separation_km
                and cfg.min_covering_radars <= covering <= cfg.max_covering_radars
                and to_start.min() >= cfg.start_clearance_km
            ):
                self.radar_pos = pos
                self._radar_pos_col = pos[:, None, :]
                self.radar_band = bands.astype(np.int64)
                self.fire_pos = fu
                self._radar_to_point = to_point
                self.covers = to_point < self._bomber_range
                self._band_ext = np.append(self.radar_band, -1)
                return
        raise ValueError(
            f"no layout satisfies the scenario after {cfg.max_layout_tries} tries (seed={seed!r}): need "
            f"{cfg.min_covering_radars}..{cfg.max_covering_radars} of {r} radars within the bomber's detection range "
            f"({self._bomber_range:.1f} km) of the release point, radars >= {cfg.radar_min_separation_km} km apart and "
            f">= {cfg.start_clearance_km} km from every UAV start"
        )

    # ------------------------------------------------------------------------------------------
    # step
    # ------------------------------------------------------------------------------------------

    def _parse_actions(self, actions: dict[str, Any]) -> NDArray[np.int64]:
        agents = self.agents
        if not agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        try:
            rows = [actions[a] for a in agents]
        except KeyError:
            missing = [a for a in agents if a not in actions]
            raise KeyError(f"actions must name every agent of {agents}; missing {missing}") from None
        if len(actions) != len(agents):
            extra = [a for a in actions if a not in agents]
            raise KeyError(f"actions name unknown agents {extra}; expected exactly {agents}")
        k = self.nvec.size
        try:
            arr = np.asarray(rows)
        except ValueError as err:  # ragged rows
            raise ValueError(f"every action must have shape ({k},) for MultiDiscrete({self.nvec.tolist()})") from err
        if arr.shape != (self.n_agents, k):
            raise ValueError(
                f"every action must have shape ({k},) for MultiDiscrete({self.nvec.tolist()}); "
                f"got {arr.shape[1:] or 'scalars'}"
            )
        if arr.dtype != np.int64:
            if arr.dtype.kind not in "iuf" or (
                arr.dtype.kind == "f" and not (np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)))
            ):
                raise ValueError(f"actions must be integers, got dtype {arr.dtype}: {arr.tolist()}")
            arr = arr.astype(np.int64)
        # One unsigned comparison catches both negative and too-large entries.
        if np.count_nonzero(arr.view(np.uint64) >= self._nvec_unsigned):
            i, j = np.argwhere((arr < 0) | (arr >= self.nvec))[0]
            raise ValueError(
                f"action of {agents[i]} is outside MultiDiscrete({self.nvec.tolist()}): sub-action {j} = {arr[i, j]}"
            )
        return arr

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]]:
        """Advance one second.

        :param actions: one action per agent in ``self.agents`` (dead UAVs' actions are ignored)
        :return: observations, rewards (the team reward for everyone), terminations, truncations, infos
        :raises KeyError: if the agents named do not match ``self.agents``
        :raises ValueError: if an action is outside its space or of the wrong shape
        """
        act = self._parse_actions(actions)
        if self._fast is not None:
            reward, terminated, truncated = self._fast.step(act)
            obs = dict(zip(self.possible_agents, self._fast.obs.copy()))
            masks = self._fast.mask.copy()
        else:
            obs, masks, reward, terminated, truncated = self._step_numpy(act)
        agents = self.agents
        rewards = dict.fromkeys(agents, reward)
        terms = dict.fromkeys(agents, terminated)
        truncs = dict.fromkeys(agents, truncated)
        infos = {
            a: {"action_mask": self._split_mask(mk), "alive": live} for a, mk, live in zip(agents, masks, self.alive.tolist())
        }
        if terminated or truncated:
            metrics = self.episode_metrics()
            for a in agents:
                infos[a]["episode_metrics"] = dict(metrics)
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terms, truncs, infos

    def _step_numpy(
        self, act: NDArray[np.int64]
    ) -> tuple[dict[str, NDArray[np.float32]], NDArray[np.int8], float, bool, bool]:
        """The step after the action checks, in numpy (the reference of the compiled step).

        :param act: the checked actions ``(n, len(nvec))``
        :return: observations, action masks ``(n, sum(nvec))``, team reward, terminated, truncated
        """
        cfg = self.cfg
        r, n = cfg.n_radars, self.n_agents
        all_alive = self._all_alive
        self.t += 1

        # Flight and scan.
        direction = act[:, 0] if all_alive else np.where(self.alive, act[:, 0], _HOVER)
        gear = act[:, 1]
        self.heading = direction
        self.speed = self._speed_table[direction, gear]
        pos = self.uav_pos + self._move_table[direction, gear]
        half = cfg.map_half_size_km
        self._at_edge = bool(pos.max() >= half or pos.min() <= -half)
        if self._at_edge:
            np.clip(pos, -half, half, out=pos)
        self.uav_pos = pos
        if self.has_recon:
            rot = act[:, self._col_scan] if all_alive else np.where(self.alive, act[:, self._col_scan], 2)
            self.scan_dir = np.mod(self.scan_dir + self._rot_table[rot], 360.0)
            scan = np.radians(self.scan_dir)
            np.sin(scan, out=self._scan_u[:, 0])
            np.cos(scan, out=self._scan_u[:, 1])

        # Jamming orders, radar picture (eqs. 7-10), looks and fire.
        if self.has_jam:
            self._decode_jamming(act)
        u = self.np_random.random(2 * r * n + cfg.n_fire_units)
        pd_uav, rel_u, dist_u = self._radar_picture()
        self.safe_streak = self.safe_streak + 1 if self.point_safe else 0
        if self.safe_streak > self.max_streak:
            self.max_streak = self.safe_streak
        killed = self._looks_and_fire(pd_uav, u)
        n_killed = int(np.count_nonzero(killed)) if killed is not None else 0

        # Reconnaissance (eqs. 1-6) and cross-location.
        newly_ranked = 0
        if self.has_recon:
            newly_ranked = self._reconnaissance(u[r * n : 2 * r * n].reshape(r, n), rel_u, dist_u)

        # Bomber.
        self._move_bomber()
        success = False
        if self.level == "recon":
            success = bool(self.ranked[self.covers].all())
        elif self.bomber_phase == _PHASE_AT_POINT and self.safe_streak >= cfg.release_safe_time_s:
            self.bomber_phase = _PHASE_RELEASED
            success = True

        # Metrics of the step.
        m = self._m
        jam = 0.0
        if self._any_jamming:
            m["jam_effect_sum"] += float(np.add.reduce(self.jam_effect) / r)  # = jam_effect.mean(), without its wrapper
            per_radar = self.jam_effective.sum(axis=0)
            m["jammed_radar_steps"] += int(np.count_nonzero(per_radar))
            m["cooperative_jam_steps"] += int(np.count_nonzero(per_radar >= 2))
            jam = float(self.jam_effect[self.covers].sum())
        m["uav_losses"] += n_killed
        m["success"] = int(success)
        blind = int(np.count_nonzero(self.pd_point[self.covers] < cfg.safe_pd))
        m["blinded_radar_steps"] += blind
        m["max_blinded"] = max(m["max_blinded"], blind)

        # Team reward: this step's terms (reward.TERMS order), weighed in envs/escort/reward.py, as the compiled
        # step's terms are (fast_step.c measures them too; tests/test_escort_fast.py compares them term by term).
        nearest = np.minimum.reduce(dist_u, axis=0)
        closing_km, hold = self._approach_terms(nearest, self._nearest)
        self._nearest = nearest
        terms = self._reward_terms
        terms[:] = (closing_km, hold, jam, newly_ranked, self.point_safe, n_killed, success, blind)
        reward = team_reward(terms, self._reward_weights)

        terminated = success or not self._any_alive
        truncated = (not terminated) and self.t >= self.max_cycles
        return self._observations(), self._action_masks(), reward, terminated, truncated

    def _clear_jamming(self) -> None:
        """No UAV jams: the jamming orders and their effects are the shared all-empty arrays."""
        self.jam_target = self._no_target
        self.jam_power = self._no_power
        self.jam_band = self._no_target
        self.jam_effective = self._no_jamming
        self._jam_any_row = self._no_capture
        self._any_jamming = False

    def _decode_jamming(self, act: NDArray[np.int64]) -> None:
        c = self._col_jam
        if self.variant == "paper":
            slot, level, band = act[:, c], act[:, c + 1], act[:, c + 2]
        else:
            code = act[:, c]
            slot = (code - 1) // 3
            level = (code - 1) % 3 + 1
            level = level * (code > 0)
            band = None
        valid = (level > 0) & (self._rank_lookup[slot] >= 0)
        if not self._all_alive:
            valid &= self.alive
        if not np.count_nonzero(valid):
            self._clear_jamming()
            return
        target = np.where(valid, self._rank_lookup[slot], -1)
        true_band = self._band_ext[target]  # -1 for no target
        if band is None:
            band = true_band
        self.jam_target = target
        self.jam_power = self._jam_powers[level] * valid
        self.jam_band = band
        eff = valid & (band == true_band)
        self.jam_effective = eff[:, None] & (target[:, None] == self._radar_ids[None, :])
        self._any_jamming = bool(np.count_nonzero(eff))
        self._jam_any_row = eff

    def _radar_picture(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Eqs. 7-10 for every radar against the release point, the bomber and every UAV.

        Sets ``pd_point``, ``pd_bomber``, ``point_safe`` and ``jam_effect``.

        :return: ``(r, n)`` detection probabilities of the UAVs, radar-to-UAV vectors ``(r, n, 2)``
            and distances ``(r, n)`` (km)
        """
        cfg = self.cfg
        targets = self._targets
        targets[1] = self.bomber_pos
        targets[2:] = self.uav_pos
        rt = targets[None, :, :] - self._radar_pos_col  # (r, m, 2)
        dt = np.maximum(np.hypot(rt[..., 0], rt[..., 1]), 1e-2)  # (r, m)
        dt2 = dt * dt
        signal = self._signal_unit / (dt2 * dt2)
        if self._any_jamming:
            eff = self.jam_effective
            active = np.flatnonzero(self.jam_power * self._jam_any_row)
            rj = rt[:, 2 + active, :]  # (r, a, 2) radar -> jammer
            dj = dt[:, 2 + active]
            cos = np.einsum("rmk,rak->rma", rt, rj) / (dt[:, :, None] * dj[:, None, :])
            theta = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
            gain = physics.antenna_gain(theta, cfg.radar_beamwidth_deg, self._g_t, cfg.sidelobe_k, cfg.smooth_gain)
            weight = eff[active].T * (self._c_jam * self.jam_power[active]) / dj**2  # (r, a)
            total = self._noise + np.einsum("rma,ra->rm", gain, weight)
            pd = self._pd_positive(signal / total)
            self.jam_effect = 1.0 - (self._noise / total[:, 0]) ** 0.25
        else:
            pd = self._pd_positive(signal * self._inv_noise)
            self.jam_effect = self._zero_radars
        self.pd_point = pd[:, 0]
        self.pd_bomber = pd[:, 1]
        self.point_safe = not np.count_nonzero(self.pd_point >= cfg.safe_pd)
        return pd[:, 2:], rt[:, 2:, :], dt[:, 2:]

    def _looks_and_fire(self, pd_uav: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.bool_] | None:
        """The radars' looks at the UAVs, tracks, and blue's fire.

        :param pd_uav: ``(r, n)`` detection probabilities of the UAVs
        :param u: uniforms: ``r * n`` for the looks, ``r * n`` for reconnaissance, one per fire unit
        :return: which UAVs were destroyed this step (``None``: none)
        """
        cfg = self.cfg
        rn = cfg.n_radars * self.n_agents
        look = u[:rn].reshape(pd_uav.shape) < pd_uav
        if not self._all_alive:
            look &= self.alive[None, :]
        if self._any_jamming:
            look &= ~self.jam_effective.T
        self.track_streak = (self.track_streak + 1) * look
        self.tracked = (self.track_streak >= cfg.track_confirm_looks).any(axis=0)
        self.warned = look.any(axis=0)
        if self._reloading:
            self.fire_reload = np.maximum(self.fire_reload - 1.0, 0.0)
            self._reloading = bool(np.count_nonzero(self.fire_reload))
        if not cfg.n_fire_units or not np.count_nonzero(self.tracked):
            return None
        fu = self.fire_pos
        d = np.hypot(self.uav_pos[None, :, 0] - fu[:, None, 0], self.uav_pos[None, :, 1] - fu[:, None, 1])  # (f, n)
        cand = self.tracked[None, :] & (d <= cfg.fire_range_km)
        shoot = (self.fire_reload <= 0.0) & cand.any(axis=1)
        if not np.count_nonzero(shoot):
            return None
        choice = np.argmin(np.where(cand, d, np.inf), axis=1)
        hit = shoot & (u[2 * rn :] < cfg.fire_kill_probability)
        killed = np.zeros(self.n_agents, dtype=bool)
        killed[choice[hit]] = True
        self.fire_reload = np.where(shoot, cfg.fire_reload_s, self.fire_reload)
        self._reloading = True
        self._m["blue_guided_fire"] += int(np.count_nonzero(shoot))
        if np.count_nonzero(killed):
            self.alive = self.alive & ~killed
            self._all_alive = bool(self.alive.all())
            self._any_alive = bool(self.alive.any())
            self.track_streak = self.track_streak * self.alive[None, :]
            self.tracked = self.tracked & self.alive
            self.jam_effective = self.jam_effective & self.alive[:, None]
            self.jam_power = self.jam_power * self.alive
            self.jam_target = np.where(self.alive, self.jam_target, -1)
            self._jam_any_row = self._jam_any_row & self.alive
            self._any_jamming = bool(np.count_nonzero(self._jam_any_row))
            self._mask_dirty = True
        return killed

    def _reconnaissance(self, u: NDArray[np.float64], rel_u: NDArray[np.float64], dist_u: NDArray[np.float64]) -> int:
        """Captures, band knowledge, cross-location, threat ranking.

        :param u: ``(r, n)`` uniforms for the captures
        :param rel_u: ``(r, n, 2)`` radar-to-UAV vectors (km)
        :param dist_u: ``(r, n)`` radar-UAV distances (km)
        :return: number of radars newly located and band-known
        """
        cfg = self.cfg
        su = self._scan_u
        # In the sector: the UAV-to-radar vector (-rel_u) within half the width of the scan direction.
        # -(a . s) >= c d  <=>  a . s <= -(c d) (negation is exact)
        along = rel_u[..., 0] * su[:, 0] + rel_u[..., 1] * su[:, 1]
        cap = (dist_u <= self._scan_depth) & (along <= -(self._cos_half_width * dist_u)) & (u < cfg.recon_probability)
        if not self._all_alive:
            cap &= self.alive[None, :]
        if not np.count_nonzero(cap):
            self.captured_now = self._no_capture
            return 0
        ri, ui = np.nonzero(cap)
        e = ri.size
        self.captured_now = cap.any(axis=0)
        self._m["recon_results"] += e
        r = cfg.n_radars
        self.captures += np.bincount(ri, minlength=r)
        obs_pos = self.uav_pos[ui]
        true = -rel_u[ri, ui]
        brg = np.arctan2(true[:, 0], true[:, 1]) + self.np_random.normal(0.0, self._bearing_noise, e)
        obs_u = np.empty((e, 2))
        np.sin(brg, out=obs_u[:, 0])
        np.cos(brg, out=obs_u[:, 1])
        lo, hi = self._cos_cross
        # New results against the stored ones of the same radar.
        pts_s, ok_s = physics.cross_locate_units(
            obs_pos[:, None, :], obs_u[:, None, :], self._buf_pos[ri], self._buf_u[ri], lo, hi
        )
        ok_s &= self._buf_valid[ri]
        n_fix = ok_s.sum(axis=1)
        sum_x = np.where(ok_s, pts_s[..., 0], 0.0).sum(axis=1)
        sum_y = np.where(ok_s, pts_s[..., 1], 0.0).sum(axis=1)
        coop = int(np.count_nonzero(ok_s & (self._buf_uav[ri] != ui[:, None])))
        used_new = ok_s.any(axis=1)
        newly_used = ok_s & ~self._buf_used[ri]
        # New results against each other (same radar, each pair once).
        if e > 1:
            same = (ri[:, None] == ri[None, :]) & self._upper[:e, :e]
            if np.count_nonzero(same):
                pts_n, ok_n = physics.cross_locate_units(
                    obs_pos[:, None, :], obs_u[:, None, :], obs_pos[None], obs_u[None], lo, hi
                )
                ok_n &= same
                n_fix = n_fix + ok_n.sum(axis=1)
                sum_x = sum_x + np.where(ok_n, pts_n[..., 0], 0.0).sum(axis=1)
                sum_y = sum_y + np.where(ok_n, pts_n[..., 1], 0.0).sum(axis=1)
                coop += int(np.count_nonzero(ok_n & (ui[:, None] != ui[None, :])))
                used_new = used_new | ok_n.any(axis=1) | ok_n.any(axis=0)
        total = int(n_fix.sum())
        if total:
            self._fix_count += np.bincount(ri, n_fix, minlength=r).astype(np.int64)
            self._fix_sum[:, 0] += np.bincount(ri, sum_x, minlength=r)
            self._fix_sum[:, 1] += np.bincount(ri, sum_y, minlength=r)
            self._m["fixes"] += total
            self._m["fixes_cooperative"] += coop
            # Stored results used for the first time (a result may pair with several new ones).
            rows, cols = np.nonzero(newly_used)
            if rows.size:
                flat = np.unique(ri[rows] * cfg.recon_buffer + cols)
                self._buf_used.reshape(-1)[flat] = True
                self._m["results_used"] += int(flat.size)
            self._m["results_used"] += int(np.count_nonzero(used_new))
        # Store the new results in each radar's ring.
        if e > 1:
            order = np.sum((ri[:, None] == ri[None, :]) & self._lower[:e, :e], axis=1)
        else:
            order = 0
        slot = (self._buf_next[ri] + order) % cfg.recon_buffer
        self._buf_pos[ri, slot] = obs_pos
        self._buf_u[ri, slot] = obs_u
        self._buf_uav[ri, slot] = ui
        self._buf_used[ri, slot] = used_new
        self._buf_valid[ri, slot] = True
        self._buf_next += np.bincount(ri, minlength=r)
        # Knowledge.
        if total:
            fixed = self._fix_count > 0
            half = cfg.map_half_size_km
            self.estimate = np.where(
                fixed[:, None], np.clip(self._fix_sum / np.maximum(self._fix_count, 1)[:, None], -half, half), 0.0
            )
            self.located = fixed
        self.band_known = self.captures >= cfg.captures_for_band
        ranked = self.located & self.band_known
        newly = int(np.count_nonzero(ranked & ~self.ranked))
        if newly:
            self._update_ranking()
        elif total and np.count_nonzero(self.ranked):
            self._update_coverage()
        return newly

    def _update_coverage(self) -> None:
        d = np.hypot(*(self.estimate - self.release_point).T)
        cov = physics.disc_coverage_fraction(d, self._bomber_range, self.cfg.release_area_radius_km)
        self.coverage = np.where(self.ranked, cov, 0.0)
        self._est_to_point = d
        k = len(self.rank_order)
        self._slot_template[:k, 9] = self.coverage[self.rank_order]

    def _update_ranking(self) -> None:
        self.ranked = self.located & self.band_known
        d = np.hypot(*(self.estimate - self.release_point).T)
        cov = physics.disc_coverage_fraction(d, self._bomber_range, self.cfg.release_area_radius_km)
        idx = np.flatnonzero(self.ranked)
        self.rank_order = idx[np.lexsort((d[idx], -cov[idx]))]
        k = len(self.rank_order)
        self._rank_lookup = np.full(self.n_slots + 1, -1, dtype=np.int64)
        self._rank_lookup[:k] = self.rank_order
        template = np.zeros((self.cfg.n_radars, SLOT_FEATURES))
        template[:k, 3:5] = 1.0
        template[np.arange(k), 5 + self.radar_band[self.rank_order]] = 1.0
        self._slot_template = template
        self._mask_dirty = True
        self._update_coverage()

    def _move_bomber(self) -> None:
        if self.bomber_phase == _PHASE_RELEASED:
            return
        goal = self.release_point if self.point_safe else self.bomber_waypoint
        dx, dy = goal[0] - self.bomber_pos[0], goal[1] - self.bomber_pos[1]
        dist = float(np.hypot(dx, dy))
        step = self.cfg.bomber_speed_kms
        if dist <= step:
            self.bomber_pos = goal.copy()
        else:
            self.bomber_pos = self.bomber_pos + np.array([dx, dy]) * (step / dist)
        if self.point_safe and dist <= step:
            self.bomber_phase = _PHASE_AT_POINT
        else:
            self.bomber_phase = _PHASE_INGRESS if self.point_safe else _PHASE_HOLD

    def _approach_terms(self, nearest: NDArray[np.float64], previous: NDArray[np.float64]) -> tuple[float, float]:
        """The approach terms of the reward (thesis eq. 3-13; ``closing_km`` and ``hold`` of :mod:`envs.escort.reward`).

        :param nearest: each UAV's distance to its nearest radar after the step (km)
        :param previous: the same before the step
        :return: km closed by the live UAVs beyond ``d_j`` (``closing_potential``: the decrease of ``max(d, d_j)``, negative
            for a retreat), and the holding-band credit of those within it
        """
        dj = self.cfg.jam_range_km
        far = nearest > dj
        if self.cfg.closing_potential:  # the change of the potential max(d, d_j): a retreat pays back its approach
            closing = np.maximum(previous, dj) - np.maximum(nearest, dj)
        else:
            closing = np.where(far, np.maximum(previous - nearest, 0.0), 0.0)
        hold = np.where(far, 0.0, np.minimum(nearest * (1.0 / (0.6 * dj)), 1.0))
        if not self._all_alive:
            closing = closing * self.alive
            hold = hold * self.alive
        return float(closing.sum()), float(hold.sum())

    # ------------------------------------------------------------------------------------------
    # observations, masks, state, metrics
    # ------------------------------------------------------------------------------------------

    def _observations(self) -> dict[str, NDArray[np.float32]]:
        o = self._obs_buf
        o.fill(0.0)
        inv = 1.0 / self._map_diag
        pos = self.uav_pos
        o[:, 0:2] = (pos - self.start_centre) * inv
        o[:, 2:4] = self._scan_u
        o[:, 4:6] = _DIRECTIONS[self.heading]
        o[:, 6] = self.speed * self._inv_top_speed
        o[:, 7] = 1.0
        o[:, 8] = self.warned
        o[:, 9] = self.jam_power * self._inv_top_power
        k = len(self.rank_order)
        if k:
            idx = self.rank_order
            slots = self._obs_slots
            slots[:, :k] = self._slot_template[:k]
            rel = self.estimate[idx][None, :, :] - pos[:, None, :]  # (n, k, 2)
            dist = np.hypot(rel[..., 0], rel[..., 1])
            slots[:, :k, 0] = dist * inv
            inv_d = 1.0 / np.maximum(dist, 1e-9)
            slots[:, :k, 1] = rel[..., 0] * inv_d
            slots[:, :k, 2] = rel[..., 1] * inv_d
            if self._any_jamming or np.count_nonzero(self.jam_power):
                slots[:, :k, 8] = self.jam_effect[idx]
                slots[:, :k, 10] = (self.jam_target[:, None] == idx[None, :]) & (self.jam_power[:, None] > 0.0)
        c = self._tail
        # Release point and bomber relative to each UAV, in one go.
        self._tail_points[1] = self.bomber_pos
        rel = self._tail_points - pos[:, None, :]  # (n, 2, 2)
        rel_p = rel[:, 0]
        o[:, c : c + 2] = rel_p * inv
        o[:, c + 2] = np.hypot(rel_p[:, 0], rel_p[:, 1]) * inv
        o[:, c + 3 : c + 5] = rel[:, 1] * inv
        shared = self._shared
        shared.fill(0.0)
        shared[self.bomber_phase] = 1.0
        shared[4] = self.point_safe
        shared[5] = min(self.safe_streak / self.cfg.release_safe_time_s, 1.0)
        shared[6] = min(self.t / self.max_cycles, 1.0)
        shared[8] = len(self.rank_order) / self.cfg.n_radars
        o[:, c + 5 : c + 14] = shared
        o[:, c + 12] = self.captured_now
        if not self._all_alive:
            o[~self.alive] = 0.0
        return dict(zip(self.possible_agents, o.astype(np.float32)))

    def _action_masks(self) -> NDArray[np.int8]:
        if self._mask_dirty or self._fast is not None:  # the compiled step does not track _mask_dirty
            mask = np.ones((self.n_agents, int(self._offsets[-1])), dtype=np.int8)
            if self.has_jam:
                k = len(self.rank_order)
                c = int(self._offsets[self._col_jam])
                if self.variant == "paper":
                    mask[:, c + max(k, 1) : c + self.n_slots] = 0
                else:
                    mask[:, c + 1 + 3 * k : c + 1 + 3 * self.n_slots] = 0
            self._mask_base = mask
            self._mask_dirty = False
        mask = self._mask_base.copy()
        if self._at_edge:
            half = self.cfg.map_half_size_km
            x, y = self.uav_pos[:, 0], self.uav_pos[:, 1]
            mask[:, 0] &= x < half
            mask[:, 1] &= x > -half
            mask[:, 2] &= y > -half
            mask[:, 3] &= y < half
        if not self._all_alive:
            dead = ~self.alive
            mask[dead] = 0
            mask[np.ix_(dead, self._offsets[:-1])] = 1
        return mask

    def _split_mask(self, row: NDArray[np.int8]) -> tuple[NDArray[np.int8], ...]:
        """One agent's flat mask row as Gymnasium's tuple of per-sub-action views."""
        return tuple(row[s] for s in self._mask_slices)

    def action_masks(self) -> dict[str, tuple[NDArray[np.int8], ...]]:
        """The current action masks (as in ``infos[agent]["action_mask"]``).

        :return: agent -> tuple of ``int8`` masks, one per sub-action
        """
        return {a: self._split_mask(row) for a, row in zip(self.possible_agents, self._action_masks())}

    def state(self) -> NDArray[np.float32]:
        """The global state (``state_space``), for centralised critics.

        :return: a ``float32`` vector in [-1, 1]
        """
        cfg = self.cfg
        diag = self._map_diag
        # Views of one preallocated buffer; the per-episode parts (radar positions and bands, covers, fire
        # unit positions) are written by reset.
        uav, rad, fire, bomber = self._st_uav, self._st_rad, self._st_fire, self._st_bomber
        uav[:, 0:2] = self.uav_pos / diag
        uav[:, 2:4] = self._scan_u  # sin and cos of the scan directions
        uav[:, 4] = self.alive
        uav[:, 5] = self.speed / self._speeds[-1]
        uav[:, 6] = self.jam_power / self._jam_power_max
        uav[:, 7] = self.tracked
        uav[:, 8] = self.warned
        uav[:, 9:] = self.jam_effective
        rad[:, 6] = self.located
        rad[:, 7] = self.band_known
        rad[:, 8] = self.ranked
        rad[:, 9] = np.minimum(self.captures / cfg.captures_for_band, 1.0)
        rad[:, 10] = self.jam_effect
        rad[:, 11] = self.pd_point
        rad[:, 12] = np.where(self.located, np.hypot(*(self.estimate - self.radar_pos).T) / diag, 0.0)
        fire[:, 2] = self.fire_reload / cfg.fire_reload_s
        bomber[0:2] = self.bomber_pos / diag
        bomber[2:6] = 0.0
        bomber[2 + self.bomber_phase] = 1.0
        bomber[6] = self.point_safe
        bomber[7] = min(self.safe_streak / cfg.release_safe_time_s, 1.0)
        self._st_buf[-1] = min(self.t / self.max_cycles, 1.0)
        return self._st_buf.astype(np.float32)

    def _init_state_buffer(self) -> None:
        """Allocate the state buffer and write its per-episode parts (called by reset)."""
        cfg = self.cfg
        r = cfg.n_radars
        self._st_buf = np.zeros(self.state_dim)
        self._bind_state_views()
        diag = self._map_diag
        self._st_rad[:, 0:2] = self.radar_pos / diag
        self._st_rad[np.arange(r), 2 + self.radar_band] = 1.0
        self._st_rad[:, 5] = self.covers
        self._st_fire[:, 0:2] = self.fire_pos / diag

    def _bind_state_views(self) -> None:
        """Point the state's parts (``_st_uav``, ``_st_rad``, ``_st_fire``, ``_st_bomber``) at ``_st_buf``.

        Called by reset and after unpickling or deep-copying, which would otherwise leave the parts as separate
        arrays that ``state()`` writes but never returns.
        """
        n, r, f = self.n_agents, self.cfg.n_radars, self.cfg.n_fire_units
        buf = self._st_buf
        a = n * (9 + r)
        b = a + r * RADAR_STATE_FEATURES
        c = b + f * FIRE_STATE_FEATURES
        self._st_uav = buf[:a].reshape(n, 9 + r)
        self._st_rad = buf[a:b].reshape(r, RADAR_STATE_FEATURES)
        self._st_fire = buf[b:c].reshape(f, FIRE_STATE_FEATURES)
        self._st_bomber = buf[c : c + BOMBER_STATE_FEATURES]

    def reward_terms(self, weighted: bool = False) -> NDArray[np.float64]:
        """What the team reward of the last step is made of (the terms of ``envs/escort/reward.py``).

        :param weighted: multiply each term by its weight (``reward_*`` of the scenario): the entries then sum to
            the step's team reward
        :return: ``(len(TERMS),)`` float64 in :data:`envs.escort.reward.TERMS` order; zeros before the first step
        """
        terms = self._fast.sd[fast_step.SD_TERMS] if self._fast is not None else self._reward_terms
        return terms * self._reward_weights if weighted else terms.copy()

    def episode_metrics(self) -> dict[str, float]:
        """The episode's metrics so far (paper Table 1, thesis Table 6-2; see the module docstring).

        :return: metric name -> value
        """
        m, cfg = self._m, self.cfg
        located = int(np.count_nonzero(self.ranked))
        steps = max(self.t, 1)
        return {
            "located_radars": float(located),
            "located_fraction": located / cfg.n_radars,
            "recon_results": float(m["recon_results"]),
            "scout_efficiency": m["results_used"] / m["recon_results"] if m["recon_results"] else 0.0,
            "recon_cooperation": m["fixes_cooperative"] / m["fixes"] if m["fixes"] else 0.0,
            "blue_guided_fire": float(m["blue_guided_fire"]),
            "jamming_efficiency": m["jam_effect_sum"] / steps,
            "jamming_cooperation": m["cooperative_jam_steps"] / m["jammed_radar_steps"] if m["jammed_radar_steps"] else 0.0,
            "access_time": float(self.max_streak),
            "completion": min(1.0, self.max_streak / cfg.release_safe_time_s),
            "success": float(m["success"]),
            "uav_losses": float(m["uav_losses"]),
            "episode_length": float(self.t),
            "covering_radars": float(np.count_nonzero(self.covers)),
            "blinded_radars": m["blinded_radar_steps"] / steps,
            "max_blinded": float(m["max_blinded"]),
        }

    # ------------------------------------------------------------------------------------------
    # rendering
    # ------------------------------------------------------------------------------------------

    def render(self) -> NDArray[np.uint8] | None:
        """Draw the map (``rgb_array``: return it; ``human``: show it).

        :return: an ``(H, W, 3)`` ``uint8`` image for ``rgb_array``, else ``None``
        """
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        from envs.escort.render import EscortRenderer

        if self._renderer is None:
            self._renderer = EscortRenderer(self)
        return self._renderer.draw(human=self.render_mode == "human")

    def close(self) -> None:
        """Release the rendering window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def parallel_env(**kwargs: Any) -> EscortEnv:
    """Build the escort ParallelEnv.

    :param kwargs: arguments of :class:`EscortEnv` (``n_agents``, ``level``, ``variant``, ``max_cycles``,
        ``render_mode``, ``config`` and any field of :class:`EscortConfig`)
    :return: the environment
    """
    return EscortEnv(**kwargs)
