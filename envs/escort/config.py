"""Every number of the escort scenario, with its default and where the default comes from.

``EscortEnv(**kwargs)`` accepts each field below as a keyword argument (or a whole
``config=EscortConfig(...)``). Sources (``docs/escort_env.md``, "Sources"): *spec* = this
project's design of the env, ``docs/escort_env.md`` (its deliberate corrections of the sources are
the "spec fixes" listed there); *paper* = Gao et al. section II; *thesis* = chapter 3 of the first
author's thesis; *calibrated* = chosen here so that the mission is a real cooperation problem (see
the module docstring of :mod:`envs.escort.env` for the reasoning and the checks that pin it).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from envs.escort import physics


@dataclass(frozen=True)
class EscortConfig:
    """Scenario, sensor, weapon and reward parameters (units in the names; km, s, W, Hz, dB)."""

    # --- map and layout -------------------------------------------------------------------
    n_radars: int = 7  # paper: seven omnidirectional surveillance radars
    n_fire_units: int = 2  # paper: two fire units near the target
    map_half_size_km: float = 150.0  # square map [-150, 150]^2 km around the target
    release_distance_km: float = 35.0  # calibrated: release point 35 km from the target ...
    release_bearing_deg: float = 180.0  # ... on red's side (south)
    release_area_radius_km: float = 3.0  # area whose coverage ranks the threats (thesis 3.2.1)
    radar_min_radius_km: float = 20.0  # spec: radars spread 20-80 km around the target
    radar_max_radius_km: float = 80.0
    radar_min_separation_km: float = 10.0  # calibrated: no two radars closer than this
    fire_unit_radius_km: float = 10.0  # spec: fire units within 10 km of the target
    min_covering_radars: int = 3  # paper: at least three radars cover the release point
    max_covering_radars: int = 4  # paper: "from about three to four"
    max_layout_tries: int = 200  # layouts drawn from the seed before giving up (ValueError)
    start_distance_km: float = 120.0  # calibrated: swarm starts 120 km south of the target ...
    start_spacing_km: float = 4.0  # ... line abreast, 4 km apart
    start_clearance_km: float = 45.0  # calibrated: no radar within 45 km of a start position
    bomber_hold_distance_km: float = 20.0  # bomber's waypoint 20 km behind the release point

    # --- UAV and reconnaissance -----------------------------------------------------------
    uav_speeds_kms: tuple[float, float, float] = (0.1, 0.2, 0.3)  # spec: low / mid / high
    uav_height_m: float = 1000.0  # sets the radar horizon of the ESM receiver
    uav_rcs_m2: float = 0.05  # spec
    scan_width_deg: float = 30.0  # spec: directional scan sector about 30 degrees wide
    scan_depth_km: float = 120.0  # spec: about 120 km deep (capped by the radar horizon)
    radar_height_m: float = 20.0  # radar antenna height, for the horizon
    recon_probability: float = 0.3  # q of eqs. 4-6, per step while a radar is in the sector
    bearing_noise_deg: float = 2.0  # spec: bearing noise sd of a reconnaissance result
    captures_for_band: int = 3  # spec (fix): band known after 3 or more captures
    cross_min_angle_deg: float = 25.0  # spec: bearing lines must cross at 25 ... 155 degrees
    cross_max_angle_deg: float = 155.0
    recon_buffer: int = 32  # reconnaissance results kept per radar for cross-location

    # --- radar (spec: S-band surveillance radar) --------------------------------------------
    radar_peak_power_w: float = 100e3
    radar_gain_dbi: float = 33.0
    radar_beamwidth_deg: float = 2.0
    radar_bandwidth_hz: float = 1e6
    radar_frequency_hz: float = 3e9  # lambda = 0.1 m
    n_pulses: int = 17  # n_0 of eq. 7
    sidelobe_k: float = 0.06  # k of eq. 10
    pfa: float = 1e-6
    noise_figure_db: float = 5.0  # calibrated with system_loss_db: bomber (10 m^2) seen at 128 km
    system_loss_db: float = 4.0
    smooth_gain: bool = False  # eq. 10 as written (step); True = the smooth main lobe
    track_confirm_looks: int = 3  # calibrated: consecutive detections before fire guidance

    # --- jammer (spec) ----------------------------------------------------------------------
    jam_powers_w: tuple[float, float, float, float] = (0.0, 5.0, 15.0, 40.0)  # none/light/medium/heavy
    jammer_gain_dbi: float = 10.0
    jammer_polarisation: float = 0.5  # gamma_j
    jammer_bandwidth_hz: float = 10e6  # spot noise, 10 MHz
    jammer_loss_db: float = 0.0

    # --- bomber (NPC) -----------------------------------------------------------------------
    bomber_rcs_m2: float = 0.5  # spec: low-observable bomber, seen at about 60 km unjammed
    bomber_speed_kms: float = 0.3
    release_safe_time_s: float = 10.0  # spec: release after 10 consecutive safe seconds
    safe_pd: float = 0.5  # spec: "safe" = no radar detects the bomber at the point with P_d >= 0.5

    # --- blue fire units ------------------------------------------------------------------
    fire_range_km: float = 90.0  # calibrated (spec says about 40): reaches every radar's airspace
    fire_kill_probability: float = 0.5  # spec
    fire_reload_s: float = 10.0  # spec: "reloads for some seconds"

    # --- team reward weights (thesis 3.2.3) ---------------------------------------------------
    jam_range_km: float = 75.0  # d_j of thesis eq. 3-13: the holding band is [0.6, 1] d_j
    reward_closing: float = 0.01  # per km closed toward the nearest radar while beyond d_j
    reward_hold: float = 0.001  # per UAV-step inside the holding band (fades to 0 under it)
    reward_recon: float = 1.0  # per radar newly located and band-known
    reward_jam: float = 0.01  # per step, times the summed range reduction of the covering radars
    reward_safe: float = 0.05  # per step while the release point is safe
    reward_loss: float = 2.0  # subtracted per UAV destroyed
    reward_success: float = 10.0  # on release (level "recon": on locating every covering radar)
    reward_blind: float = 0.0  # per step, times the covering radars that do not see the bomber at the point (off)
    # closing_km as the change of max(d, d_j): retreating beyond d_j pays the approach back (potential-based shaping,
    # no gain from flying to and fro); False: the km closed, retreats not counted (the thesis' "reward closing")
    closing_potential: bool = False

    @property
    def wavelength_m(self) -> float:
        """Radar wavelength (m)."""
        return physics.SPEED_OF_LIGHT / self.radar_frequency_hz

    def validate(self) -> None:
        """Check the parameters for values the model cannot use.

        :raises ValueError: naming the first offending field
        """
        positive = [
            "map_half_size_km",
            "release_area_radius_km",
            "radar_max_radius_km",
            "start_distance_km",
            "scan_width_deg",
            "scan_depth_km",
            "radar_peak_power_w",
            "radar_beamwidth_deg",
            "radar_bandwidth_hz",
            "radar_frequency_hz",
            "jammer_bandwidth_hz",
            "bomber_rcs_m2",
            "uav_rcs_m2",
            "bomber_speed_kms",
            "fire_reload_s",
            "jam_range_km",
        ]
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"EscortConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if not isinstance(self.closing_potential, bool):
            raise ValueError(f"EscortConfig.closing_potential must be True or False, got {self.closing_potential!r}")
        if self.n_radars < 1 or self.n_fire_units < 0:
            raise ValueError(f"need n_radars >= 1 and n_fire_units >= 0, got {self.n_radars}, {self.n_fire_units}")
        if not 0 <= self.min_covering_radars <= self.max_covering_radars <= self.n_radars:
            raise ValueError(
                "need 0 <= min_covering_radars <= max_covering_radars <= n_radars, got "
                f"{self.min_covering_radars}, {self.max_covering_radars}, {self.n_radars}"
            )
        if not 0 <= self.radar_min_radius_km < self.radar_max_radius_km:
            raise ValueError("need 0 <= radar_min_radius_km < radar_max_radius_km")
        for name in ("recon_probability", "fire_kill_probability", "pfa", "safe_pd", "jammer_polarisation"):
            value = getattr(self, name)
            if not 0 < value <= 1:
                raise ValueError(f"EscortConfig.{name} must be in (0, 1], got {value!r}")
        if len(self.uav_speeds_kms) != 3 or min(self.uav_speeds_kms) <= 0:
            raise ValueError(f"uav_speeds_kms must be three positive speeds, got {self.uav_speeds_kms!r}")
        if len(self.jam_powers_w) != 4 or self.jam_powers_w[0] != 0 or min(self.jam_powers_w[1:]) <= 0:
            raise ValueError(f"jam_powers_w must be (0, light, medium, heavy) with positive powers, got {self.jam_powers_w!r}")
        if self.n_pulses < 1 or self.track_confirm_looks < 1 or self.captures_for_band < 1 or self.recon_buffer < 2:
            raise ValueError("n_pulses, track_confirm_looks, captures_for_band must be >= 1 and recon_buffer >= 2")
        if not 0 < self.cross_min_angle_deg < self.cross_max_angle_deg < 180:
            raise ValueError("need 0 < cross_min_angle_deg < cross_max_angle_deg < 180")
        if self.release_distance_km + self.bomber_hold_distance_km > self.map_half_size_km:
            raise ValueError("the bomber's waypoint lies outside the map")
        if self.start_distance_km >= self.map_half_size_km:
            raise ValueError("the swarm's start lies outside the map")

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names accepted as keyword arguments of the env."""
        return tuple(f.name for f in dataclasses.fields(cls))
