"""Physical models of the escort mission, as plain vectorised numpy functions.

Equation numbers are those of the MA2DBT paper (Gao et al., IEEE Access, section II), with the
thesis' numbers (chapter 3) where the paper has none. Units: SI (W, m, Hz) unless a name says
otherwise (``_km``, ``_deg``, ``_db``). Bearings are in degrees clockwise from north, positions
are ``(x east, y north)``.

Reconnaissance
    :func:`first_detection_pmf` (eq. 1), :func:`first_detection_moments` (eqs. 2-3),
    :func:`geometric_pmf`, :func:`geometric_mean`, :func:`geometric_std` (eqs. 4-6),
    :func:`sector_contains` (the directional scan sector), :func:`radar_horizon_km`,
    :func:`cross_locate` (two bearing lines).
Radar detection under jamming
    :func:`radar_signal_power` (radar equation), :func:`jammer_power_at_radar`,
    :func:`noise_power`, :func:`signal_to_noise_plus_jamming` (the full form),
    :func:`signal_to_jamming_ratio` (eq. 9), :func:`antenna_gain` (eq. 10),
    :func:`detection_threshold`, :func:`detection_threshold_gaussian`,
    :func:`detection_probability` (eqs. 7-8), :func:`swerling1_detection_probability` (exact
    Swerling I, the reference), :func:`required_sjr` (eq. 7 solved for S).
Threat ranking
    :func:`disc_coverage_fraction` (share of the release area inside a radar's cover).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize, special

#: Boltzmann's constant (J/K).
BOLTZMANN = 1.380649e-23
#: Reference noise temperature (K).
T0_KELVIN = 290.0
#: Speed of light (m/s).
SPEED_OF_LIGHT = 299_792_458.0

# Gauss-Legendre rule of eq. 7 after the substitution z = h(t) (see detection_probability).
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(20)
_Z_LOW = -8.5
_Z_HIGH = 8.5
_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)


def db_to_linear(x_db: ArrayLike) -> NDArray[np.float64]:
    """Power ratio from decibels.

    :param x_db: value(s) in dB
    :return: ``10 ** (x_db / 10)``
    """
    return np.power(10.0, np.asarray(x_db, dtype=np.float64) / 10.0)


def linear_to_db(x: ArrayLike) -> NDArray[np.float64]:
    """Decibels from a power ratio.

    :param x: positive value(s)
    :return: ``10 log10(x)``
    """
    return 10.0 * np.log10(np.asarray(x, dtype=np.float64))


# --------------------------------------------------------------------------------------------
# Reconnaissance (eqs. 1-6)
# --------------------------------------------------------------------------------------------


def first_detection_pmf(q: ArrayLike) -> NDArray[np.float64]:
    """Eq. 1: ``P(X = n) = q_n prod_{i<n} (1 - q_i)``, the law of the first detection.

    :param q: per-observation detection probabilities ``q_1 .. q_N`` along the last axis
    :return: ``P(X = n)`` for ``n = 1 .. N`` (same shape as ``q``); ``1 - sum`` is the
        probability of no detection within the ``N`` observations
    """
    q = np.asarray(q, dtype=np.float64)
    miss_before = np.cumprod(1.0 - q, axis=-1)
    miss_before = np.concatenate([np.ones_like(q[..., :1]), miss_before[..., :-1]], axis=-1)
    return q * miss_before


def first_detection_moments(q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eqs. 2-3: mean and variance of the first-detection index, summed over the given ``q``.

    The sums run over ``n = 1 .. N`` only; with ``N`` large enough that the remaining mass
    ``prod (1 - q_i)`` is negligible they are the paper's infinite sums.

    :param q: per-observation detection probabilities along the last axis
    :return: ``(E[X], Var[X])``
    """
    pmf = first_detection_pmf(q)
    n = np.arange(1, pmf.shape[-1] + 1, dtype=np.float64)
    mean = np.sum(n * pmf, axis=-1)
    second = np.sum(n * n * pmf, axis=-1)
    return mean, second - mean**2


def geometric_pmf(n: ArrayLike, q: ArrayLike) -> NDArray[np.float64]:
    """Eq. 4: ``P(X = n) = q (1 - q)^(n - 1)`` for a constant per-observation probability.

    :param n: observation index (>= 1)
    :param q: detection probability per observation, in (0, 1]
    :return: the probability that the first detection is the ``n``-th observation
    """
    n = np.asarray(n, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    return q * np.power(1.0 - q, n - 1.0)


def geometric_mean(q: ArrayLike) -> NDArray[np.float64]:
    """Eq. 5: ``E[X] = 1 / q``.

    :param q: detection probability per observation, in (0, 1]
    :return: expected index of the first detection
    """
    return 1.0 / np.asarray(q, dtype=np.float64)


def geometric_std(q: ArrayLike) -> NDArray[np.float64]:
    """Eq. 6: ``sigma_X = sqrt(1 - q) / q``.

    :param q: detection probability per observation, in (0, 1]
    :return: standard deviation of the first-detection index
    """
    q = np.asarray(q, dtype=np.float64)
    return np.sqrt(1.0 - q) / q


def bearing_deg(origin: ArrayLike, target: ArrayLike) -> NDArray[np.float64]:
    """Bearing from ``origin`` to ``target``, degrees clockwise from north, in [0, 360).

    :param origin: positions ``(..., 2)`` as (east, north)
    :param target: positions ``(..., 2)``, broadcast against ``origin``
    :return: bearings in degrees
    """
    d = np.asarray(target, dtype=np.float64) - np.asarray(origin, dtype=np.float64)
    return np.mod(np.degrees(np.arctan2(d[..., 0], d[..., 1])), 360.0)


def sector_contains(
    observer: ArrayLike, scan_bearing_deg: ArrayLike, width_deg: float, depth: float, targets: ArrayLike
) -> NDArray[np.bool_]:
    """Which targets lie inside each observer's directional scan sector.

    :param observer: observer positions ``(n, 2)``
    :param scan_bearing_deg: centre bearing of each observer's sector ``(n,)``
    :param width_deg: full angular width of the sector
    :param depth: sector radius (same unit as the positions)
    :param targets: target positions ``(m, 2)``
    :return: ``(n, m)`` boolean matrix
    """
    observer = np.asarray(observer, dtype=np.float64)
    targets = np.asarray(targets, dtype=np.float64)
    d = targets[None, :, :] - observer[:, None, :]
    dist = np.hypot(d[..., 0], d[..., 1])
    brg = np.degrees(np.arctan2(d[..., 0], d[..., 1]))
    off = np.abs(np.mod(brg - np.asarray(scan_bearing_deg, dtype=np.float64)[:, None] + 180.0, 360.0) - 180.0)
    return (dist <= depth) & (off <= 0.5 * width_deg)


def radar_horizon_km(observer_height_m: ArrayLike, target_height_m: ArrayLike) -> NDArray[np.float64]:
    """Radio horizon between two antennas, ``4.12 (sqrt(h_1) + sqrt(h_2))`` km (4/3 earth).

    :param observer_height_m: height of one antenna (m)
    :param target_height_m: height of the other antenna (m)
    :return: the horizon range in km
    """
    return 4.12 * (
        np.sqrt(np.asarray(observer_height_m, dtype=np.float64)) + np.sqrt(np.asarray(target_height_m, dtype=np.float64))
    )


def cross_locate_units(
    p1: NDArray[np.float64],
    u1: NDArray[np.float64],
    p2: NDArray[np.float64],
    u2: NDArray[np.float64],
    cos_min_angle: float,
    cos_max_angle: float,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Core of :func:`cross_locate` on unit direction vectors (broadcasting, no trigonometry).

    :param p1: first observer positions ``(..., 2)``
    :param u1: first unit bearing vectors ``(..., 2)`` as (sin, cos) of the bearing
    :param p2: second observer positions ``(..., 2)``
    :param u2: second unit bearing vectors ``(..., 2)``
    :param cos_min_angle: cosine of the smallest accepted crossing angle
    :param cos_max_angle: cosine of the largest accepted crossing angle
    :return: ``(intersection (..., 2), valid (...))``; invalid entries hold arbitrary finite values
    """
    ax, ay = u1[..., 0], u1[..., 1]
    bx, by = u2[..., 0], u2[..., 1]
    cross = ax * by - ay * bx
    dot = ax * bx + ay * by
    dx = p2[..., 0] - p1[..., 0]
    dy = p2[..., 1] - p1[..., 1]
    inv = 1.0 / (cross + (cross == 0.0))
    s1 = (dx * by - dy * bx) * inv
    s2 = (dx * ay - dy * ax) * inv
    valid = (dot <= cos_min_angle) & (dot >= cos_max_angle) & (s1 > 0.0) & (s2 > 0.0) & (cross != 0.0)
    point = np.empty((*s1.shape, 2))  # filled in place (np.stack is slow for small arrays)
    np.add(p1[..., 0], s1 * ax, out=point[..., 0])
    np.add(p1[..., 1], s1 * ay, out=point[..., 1])
    return point, valid


def cross_locate(
    p1: ArrayLike,
    bearing1_deg: ArrayLike,
    p2: ArrayLike,
    bearing2_deg: ArrayLike,
    min_angle_deg: float = 25.0,
    max_angle_deg: float = 155.0,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Cross-location of an emitter from two bearing lines.

    The lines ``p_i + s_i u_i`` (``u`` the unit vector of the bearing) are intersected; the
    fix is valid when the intersection lies ahead of both observers (``s_1, s_2 > 0``) and
    the lines cross at an angle in ``[min_angle_deg, max_angle_deg]``.

    :param p1: first observer positions ``(..., 2)``
    :param bearing1_deg: first bearings ``(...)``
    :param p2: second observer positions ``(..., 2)``
    :param bearing2_deg: second bearings ``(...)``
    :param min_angle_deg: smallest crossing angle accepted
    :param max_angle_deg: largest crossing angle accepted
    :return: ``(intersection (..., 2), valid (...))``; invalid entries hold NaN
    """
    p1 = np.asarray(p1, dtype=np.float64)
    p2 = np.asarray(p2, dtype=np.float64)
    b1 = np.radians(np.asarray(bearing1_deg, dtype=np.float64))
    b2 = np.radians(np.asarray(bearing2_deg, dtype=np.float64))
    u1 = np.stack([np.sin(b1), np.cos(b1)], axis=-1)
    u2 = np.stack([np.sin(b2), np.cos(b2)], axis=-1)
    point, valid = cross_locate_units(
        p1, u1, p2, u2, float(np.cos(np.radians(min_angle_deg))), float(np.cos(np.radians(max_angle_deg)))
    )
    point = np.where(valid[..., None], point, np.nan)
    return point, valid


# --------------------------------------------------------------------------------------------
# Radar detection under jamming (eqs. 7-10)
# --------------------------------------------------------------------------------------------


def radar_signal_power(
    peak_power: ArrayLike, gain: ArrayLike, wavelength: ArrayLike, rcs: ArrayLike, range_m: ArrayLike, loss: ArrayLike = 1.0
) -> NDArray[np.float64]:
    """Echo power per pulse, ``P_s = P_t G_t^2 lambda^2 sigma / ((4 pi)^3 R^4 L_s)``.

    :param peak_power: radar peak power ``P_t`` (W)
    :param gain: radar antenna gain ``G_t`` (linear)
    :param wavelength: radar wavelength ``lambda`` (m)
    :param rcs: target radar cross-section ``sigma`` (m^2)
    :param range_m: radar-target range ``R_t`` (m)
    :param loss: radar system loss ``L_s`` (linear, >= 1)
    :return: received echo power (W)
    """
    r = np.asarray(range_m, dtype=np.float64)
    return (
        np.asarray(peak_power)
        * np.square(gain)
        * np.square(wavelength)
        * np.asarray(rcs)
        / ((4.0 * np.pi) ** 3 * r**4 * np.asarray(loss))
    )


def jammer_power_at_radar(
    jammer_power: ArrayLike,
    jammer_gain: ArrayLike,
    radar_gain_toward_jammer: ArrayLike,
    wavelength: ArrayLike,
    polarisation_loss: ArrayLike,
    range_m: ArrayLike,
    radar_bandwidth: ArrayLike,
    jammer_bandwidth: ArrayLike,
    loss: ArrayLike = 1.0,
) -> NDArray[np.float64]:
    """Noise-jamming power in the radar's receiver.

    ``J = P_j G_j G(theta) lambda^2 gamma_j / ((4 pi)^2 R_j^2 L_j) * min(1, df_r / df_j)``: a
    barrage wider than the radar's band loses the share of its power outside that band.

    :param jammer_power: jammer power ``P_j`` (W)
    :param jammer_gain: jammer antenna gain toward the radar ``G_j`` (linear)
    :param radar_gain_toward_jammer: radar antenna gain toward the jammer ``G(theta)``, eq. 10
    :param wavelength: radar wavelength (m)
    :param polarisation_loss: polarisation factor ``gamma_j`` (0..1)
    :param range_m: radar-jammer range ``R_j`` (m)
    :param radar_bandwidth: radar receiver bandwidth ``df_r`` (Hz)
    :param jammer_bandwidth: jamming bandwidth ``df_j`` (Hz)
    :param loss: jamming path/system loss ``L_j`` (linear, >= 1)
    :return: jamming power in the radar receiver (W)
    """
    r = np.asarray(range_m, dtype=np.float64)
    share = np.minimum(1.0, np.asarray(radar_bandwidth, dtype=np.float64) / np.asarray(jammer_bandwidth, dtype=np.float64))
    return (
        np.asarray(jammer_power)
        * np.asarray(jammer_gain)
        * np.asarray(radar_gain_toward_jammer)
        * np.square(wavelength)
        * np.asarray(polarisation_loss)
        / ((4.0 * np.pi) ** 2 * r**2 * np.asarray(loss))
        * share
    )


def noise_power(bandwidth: ArrayLike, noise_figure: ArrayLike = 1.0, temperature: float = T0_KELVIN) -> NDArray[np.float64]:
    """Receiver noise power ``N = k T B F``.

    :param bandwidth: receiver bandwidth ``B`` (Hz)
    :param noise_figure: noise figure ``F`` (linear, >= 1)
    :param temperature: reference temperature (K)
    :return: noise power (W)
    """
    return BOLTZMANN * temperature * np.asarray(bandwidth, dtype=np.float64) * np.asarray(noise_figure, dtype=np.float64)


def signal_to_noise_plus_jamming(signal: ArrayLike, noise: ArrayLike, jamming: ArrayLike) -> NDArray[np.float64]:
    """The full per-pulse ratio ``S = P_s / (N + sum_j J_j)``; with ``J >> N`` it is eq. 9.

    :param signal: echo power ``P_s`` (W)
    :param noise: receiver noise ``N`` (W)
    :param jamming: total jamming power ``sum_j J_j`` (W)
    :return: the per-pulse signal to noise-plus-jamming ratio (linear)
    """
    return np.asarray(signal, dtype=np.float64) / (np.asarray(noise, dtype=np.float64) + np.asarray(jamming, dtype=np.float64))


def signal_to_jamming_ratio(
    peak_power: ArrayLike,
    gain: ArrayLike,
    rcs: ArrayLike,
    target_range_m: ArrayLike,
    jammer_power: ArrayLike,
    jammer_gain: ArrayLike,
    radar_gain_toward_jammer: ArrayLike,
    polarisation_loss: ArrayLike,
    jammer_range_m: ArrayLike,
    radar_bandwidth: ArrayLike,
    jammer_bandwidth: ArrayLike,
    loss: ArrayLike = 1.0,
) -> NDArray[np.float64]:
    """Eq. 9 as written: ``S = P_t G_t^2 df_j sigma / (4 pi P_j G_j gamma_j G(theta) df_r L) * R_j^2 / R_t^4``.

    The wavelength cancels; ``L`` is the ratio of the radar's to the jammer's losses. Eq. 9
    assumes ``df_j >= df_r`` (the jammer spreads over at least the radar's band) and ``J >> N``.

    :param peak_power: radar peak power ``P_t`` (W)
    :param gain: radar antenna gain ``G_t`` (linear)
    :param rcs: target cross-section ``sigma`` (m^2)
    :param target_range_m: radar-target range ``R_t`` (m)
    :param jammer_power: jammer power ``P_j`` (W)
    :param jammer_gain: jammer antenna gain ``G_j`` (linear)
    :param radar_gain_toward_jammer: ``G(theta)`` of eq. 10 (linear)
    :param polarisation_loss: ``gamma_j``
    :param jammer_range_m: radar-jammer range ``R_j`` (m)
    :param radar_bandwidth: ``df_r`` (Hz)
    :param jammer_bandwidth: ``df_j`` (Hz)
    :param loss: ``L = L_s / L_j``
    :return: the per-pulse signal-to-jamming ratio (linear)
    """
    rt = np.asarray(target_range_m, dtype=np.float64)
    rj = np.asarray(jammer_range_m, dtype=np.float64)
    num = np.asarray(peak_power) * np.square(gain) * np.asarray(jammer_bandwidth) * np.asarray(rcs)
    den = 4.0 * np.pi * np.asarray(jammer_power) * np.asarray(jammer_gain) * np.asarray(polarisation_loss)
    den = den * np.asarray(radar_gain_toward_jammer) * np.asarray(radar_bandwidth) * np.asarray(loss)
    return num / den * rj**2 / rt**4


def antenna_gain(
    theta_deg: ArrayLike, beamwidth_deg: float, peak_gain: float, k: float, smooth: bool = False
) -> NDArray[np.float64]:
    """Eq. 10: the radar antenna's gain toward a direction ``theta`` off its boresight (linear units).

    As written::

        G(theta) = G_t                              |theta| <= theta_0.5 / 2
                   k (theta_0.5 / theta)^2 G_t      theta_0.5 / 2 < |theta| <= 90
                   k (theta_0.5 / 90)^2 G_t         90 < |theta| <= 180

    The step at ``theta_0.5 / 2`` (from ``G_t`` to ``4 k G_t``) is a discontinuity;
    ``smooth=True`` gives ``max(G_t exp(-2.776 (theta / theta_0.5)^2), k (theta_0.5 / theta)^2 G_t)``
    (a Gaussian main lobe, -3 dB at ``theta_0.5 / 2``, joined to the same sidelobe law), with
    the same floor beyond 90 degrees.

    :param theta_deg: off-boresight angle(s) in degrees (any sign; folded into [0, 180])
    :param beamwidth_deg: half-power beamwidth ``theta_0.5`` in degrees
    :param peak_gain: boresight gain ``G_t`` (linear)
    :param k: sidelobe constant
    :param smooth: use the continuous main lobe instead of the step
    :return: the gain (linear), same shape as ``theta_deg``
    """
    theta = np.abs(np.mod(np.asarray(theta_deg, dtype=np.float64) + 180.0, 360.0) - 180.0)
    safe = np.maximum(theta, 1e-12)
    side = k * np.square(beamwidth_deg / np.minimum(safe, 90.0)) * peak_gain
    if smooth:
        main = peak_gain * np.exp(-2.776 * np.square(theta / beamwidth_deg))
        return np.maximum(main, np.where(theta <= 0.5 * beamwidth_deg, 0.0, side))
    return np.where(theta <= 0.5 * beamwidth_deg, peak_gain, side)


def detection_threshold(pfa: ArrayLike, n_pulses: ArrayLike) -> NDArray[np.float64]:
    """The exact threshold ``Y_0`` of ``n_0`` square-law pulses integrated non-coherently.

    Noise alone gives a sum of ``n_0`` unit exponentials, a Gamma(``n_0``, 1) variable, so
    ``P(Y > Y_0) = P_fa`` gives ``Y_0 = gammainccinv(n_0, P_fa)``.

    :param pfa: false-alarm probability
    :param n_pulses: number of integrated pulses ``n_0``
    :return: the threshold ``Y_0`` (in units of the per-pulse noise power)
    """
    return special.gammainccinv(np.asarray(n_pulses, dtype=np.float64), np.asarray(pfa, dtype=np.float64))


def detection_threshold_gaussian(pfa: ArrayLike, n_pulses: ArrayLike) -> NDArray[np.float64]:
    """The Gaussian-consistent threshold ``Y_0 = n_0 + sqrt(n_0) Phi^-1(1 - P_fa)``.

    It makes eq. 7 optimistic by 0.6-4.3 dB (against exact Swerling I); kept for comparison.

    :param pfa: false-alarm probability
    :param n_pulses: number of integrated pulses ``n_0``
    :return: the threshold ``Y_0``
    """
    n = np.asarray(n_pulses, dtype=np.float64)
    return n + np.sqrt(n) * special.ndtri(1.0 - np.asarray(pfa, dtype=np.float64))


def detection_probability(
    sjr: ArrayLike, n_pulses: ArrayLike, threshold: ArrayLike, pfa: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Eq. 7: ``P_d = int_0^inf e^-t {1 - Phi[(Y_0 - n_0 (1 + S t)) / sqrt(n_0 (1 + 2 S t))]} dt``.

    Swerling I (``t`` is the exponential fluctuation of the cross-section), ``n_0`` pulses
    integrated non-coherently, the integrated output approximated by a Gaussian of mean
    ``n_0 (1 + S t)`` and variance ``n_0 (1 + 2 S t)``; ``Phi`` is eq. 8.

    Numerics: the integrand is a smoothed step at ``t* = (Y_0 - n_0) / (n_0 S)``, so
    Gauss-Laguerre in ``t`` converges only as O(1/N). With ``z = h(t)`` (the Gaussian's
    argument, decreasing in ``t``) and integration by parts, eq. 7 is exactly::

        P_d = Q(h_0) + int_{-inf}^{h_0} phi(z) exp(-x(z) / S) dz,
        h_0 = (Y_0 - n_0) / sqrt(n_0),   x = S t = (w^2 - 1) / 2,
        w = (-z + sqrt(z^2 + 2 Y_0 - n_0)) / sqrt(n_0),

    whose integrand is smooth; 20 Gauss-Legendre nodes on ``[-8.5, min(h_0, 8.5)]`` give
    an absolute error below 1e-4 for S from -20 to +40 dB and ``n_0`` from 1 to 1000.

    :param sjr: per-pulse signal to noise-plus-jamming ratio ``S`` (linear, >= 0)
    :param n_pulses: number of integrated pulses ``n_0``
    :param threshold: detection threshold ``Y_0`` (see :func:`detection_threshold`)
    :param pfa: if given, ``P_d`` is clipped from below at this false-alarm probability
        (eq. 7's Gaussian tail at ``S = 0`` is not exactly ``P_fa``)
    :return: the detection probability, broadcast shape of the inputs
    """
    s = np.asarray(sjr, dtype=np.float64)
    n0 = np.asarray(n_pulses, dtype=np.float64)
    y0 = np.asarray(threshold, dtype=np.float64)
    s, n0, y0 = np.broadcast_arrays(s, n0, y0)
    sqrt_n = np.sqrt(n0)
    h0 = (y0 - n0) / sqrt_n
    b = np.clip(h0, _Z_LOW, _Z_HIGH)
    half = 0.5 * (b - _Z_LOW)
    z = _Z_LOW + half[..., None] * (_GL_NODES + 1.0)  # (..., 20)
    disc = np.maximum(z * z + (2.0 * y0 - n0)[..., None], 0.0)
    w = (np.sqrt(disc) - z) / sqrt_n[..., None]
    x = np.maximum(0.5 * (w * w - 1.0), 0.0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        decay = np.exp(-x / s[..., None])
    decay = np.where(s[..., None] > 0.0, decay, 0.0)
    pdf = _INV_SQRT_2PI * np.exp(-0.5 * z * z)
    integral = half * np.sum(_GL_WEIGHTS * pdf * decay, axis=-1)
    pd = 0.5 * special.erfc(h0 / np.sqrt(2.0)) + integral
    pd = np.clip(pd, 0.0, 1.0)
    if pfa is not None:
        pd = np.maximum(pd, np.asarray(pfa, dtype=np.float64))
    return pd


def swerling1_detection_probability(sjr: ArrayLike, n_pulses: ArrayLike, threshold: ArrayLike) -> NDArray[np.float64]:
    """Exact Swerling I detection probability of ``n`` non-coherently integrated pulses.

    ``P_d = Q(n-1, Y) + (1 + 1/(n S))^(n-1) P(n-1, Y / (1 + 1/(n S))) exp(-Y / (1 + n S))``
    with ``P``/``Q`` the regularised lower/upper incomplete gamma functions (``P_d =
    exp(-Y / (1 + S))`` for ``n = 1``), evaluated in log space. This is the reference eq. 7
    approximates.

    :param sjr: per-pulse signal-to-noise ratio ``S`` (linear, > 0)
    :param n_pulses: integer number of pulses ``n >= 1``
    :param threshold: threshold ``Y`` (units of the per-pulse noise power)
    :return: the exact detection probability
    """
    s = np.asarray(sjr, dtype=np.float64)
    n = np.asarray(n_pulses, dtype=np.float64)
    y = np.asarray(threshold, dtype=np.float64)
    s, n, y = np.broadcast_arrays(s, n, y)
    a = np.maximum(n - 1.0, 1e-300)
    c = 1.0 / (n * s)
    with np.errstate(divide="ignore"):
        log_p = np.log(special.gammainc(a, y / (1.0 + c)))
    log_term = (n - 1.0) * np.log1p(c) + log_p - y / (1.0 + n * s)
    multi = special.gammaincc(a, y) + np.exp(log_term)
    single = np.exp(-y / (1.0 + s))
    return np.clip(np.where(n > 1.0, multi, single), 0.0, 1.0)


def required_sjr(pd: float, n_pulses: float, threshold: float) -> float:
    """Eq. 7 solved for ``S``: the per-pulse ratio at which ``P_d`` reaches ``pd``.

    :param pd: target detection probability, strictly between eq. 7's value at ``S = 0``
        and 1
    :param n_pulses: number of integrated pulses ``n_0``
    :param threshold: detection threshold ``Y_0``
    :return: the required ``S`` (linear)
    :raises ValueError: if ``pd`` is not reachable
    """
    floor = float(detection_probability(0.0, n_pulses, threshold))
    if not floor < pd < 1.0:
        raise ValueError(f"pd={pd} is not reachable by eq. 7 (P_d(S=0)={floor:.3g}, P_d < 1)")

    def gap(log_s: float) -> float:
        return float(detection_probability(np.exp(log_s), n_pulses, threshold)) - pd

    return float(np.exp(optimize.brentq(gap, np.log(1e-8), np.log(1e8), xtol=1e-12)))


# --------------------------------------------------------------------------------------------
# Threat ranking
# --------------------------------------------------------------------------------------------


def disc_coverage_fraction(distance: ArrayLike, cover_radius: ArrayLike, disc_radius: float) -> NDArray[np.float64]:
    """Share of a disc (the release area) inside a circle (a radar's cover).

    Exact area of the lens of two circles at centre distance ``d``, divided by the disc's area.

    :param distance: centre distance ``d`` between the radar and the release point
    :param cover_radius: radius of the radar's cover ``R``
    :param disc_radius: radius of the release area ``r`` (> 0)
    :return: the covered share in [0, 1]
    """
    d = np.asarray(distance, dtype=np.float64)
    big = np.asarray(cover_radius, dtype=np.float64)
    r = float(disc_radius)
    d, big = np.broadcast_arrays(d, big)
    safe_d = np.maximum(d, 1e-12)
    safe_big = np.maximum(big, 1e-12)
    with np.errstate(invalid="ignore"):
        a1 = np.arccos(np.clip((safe_d**2 + r**2 - big**2) / (2.0 * safe_d * r), -1.0, 1.0))
        a2 = np.arccos(np.clip((safe_d**2 + big**2 - r**2) / (2.0 * safe_d * safe_big), -1.0, 1.0))
        tri = 0.5 * np.sqrt(np.maximum((-d + r + big) * (d + r - big) * (d - r + big) * (d + r + big), 0.0))
    lens = r**2 * a1 + big**2 * a2 - tri
    disc = np.pi * r**2
    out = np.where(d + r <= big, 1.0, np.where(d >= big + r, 0.0, np.where(d + big <= r, np.pi * big**2 / disc, lens / disc)))
    return np.clip(out, 0.0, 1.0)
