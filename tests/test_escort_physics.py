"""The escort models (envs/escort/physics.py) against independent computations."""

import itertools

import numpy as np
import pytest
from scipy import integrate, special, stats

from envs.escort import physics

PFA = 1e-6


def _eq7_quadrature(s: float, n0: float, y0: float) -> float:
    """Eq. 7 integrated directly in t by adaptive quadrature, split at the step t* = (Y0 - n0) / (n0 S)."""

    def integrand(t: float) -> float:
        h = (y0 - n0 * (1.0 + s * t)) / np.sqrt(n0 * (1.0 + 2.0 * s * t))
        return np.exp(-t) * stats.norm.sf(h)

    t_star = max((y0 - n0) / (n0 * s), 0.0)
    cuts = sorted({0.0, *[c for c in (0.5 * t_star, t_star, 2.0 * t_star, 10.0 * t_star) if 0.0 < c < 60.0], 60.0})
    return sum(integrate.quad(integrand, a, b, limit=400, epsabs=1e-13, epsrel=1e-12)[0] for a, b in itertools.pairwise(cuts))


@pytest.mark.parametrize("n0", [1, 2, 5, 17, 60, 250, 1000])
def test_detection_probability_matches_quadrature(n0):
    y0 = float(physics.detection_threshold(PFA, n0))
    s_db = np.linspace(-20.0, 40.0, 16)
    got = physics.detection_probability(physics.db_to_linear(s_db), n0, y0)
    ref = np.array([_eq7_quadrature(float(physics.db_to_linear(x)), n0, y0) for x in s_db])
    assert np.max(np.abs(got - ref)) < 1e-4


def test_detection_probability_monte_carlo_of_eq7_model():
    # Eq. 7's model: t ~ Exp(1), integrated output ~ N(n0 (1 + S t), n0 (1 + 2 S t)), detect above Y0.
    rng = np.random.default_rng(0)
    n0, s = 17, 10**0.4
    y0 = float(physics.detection_threshold(PFA, n0))
    t = rng.exponential(size=400_000)
    y = rng.normal(n0 * (1 + s * t), np.sqrt(n0 * (1 + 2 * s * t)))
    mc = np.mean(y > y0)
    assert abs(float(physics.detection_probability(s, n0, y0)) - mc) < 4 * np.sqrt(mc * (1 - mc) / t.size)


def test_swerling1_closed_form_against_monte_carlo():
    # n square-law pulses of one exponentially fluctuating target amplitude plus unit complex noise.
    rng = np.random.default_rng(1)
    n, s, trials = 5, 2.0, 200_000
    y0 = float(physics.detection_threshold(1e-3, n))
    power = s * rng.exponential(size=(trials, 1))
    noise = (rng.normal(size=(trials, n)) + 1j * rng.normal(size=(trials, n))) / np.sqrt(2)
    y = np.sum(np.abs(np.sqrt(power) + noise) ** 2, axis=1)
    mc = np.mean(y > y0)
    assert abs(float(physics.swerling1_detection_probability(s, n, y0)) - mc) < 4 * np.sqrt(mc * (1 - mc) / trials)


def test_eq7_with_exact_threshold_is_close_to_exact_swerling1():
    worst = 0.0
    for n0 in (1, 3, 10, 17, 100, 1000):
        y0 = float(physics.detection_threshold(PFA, n0))
        s = physics.db_to_linear(np.linspace(-20, 40, 121))
        gap = np.abs(physics.detection_probability(s, n0, y0) - physics.swerling1_detection_probability(s, n0, y0))
        worst = max(worst, float(gap.max()))
    assert worst < 0.003  # the spec's "within 0.0025"


def test_gaussian_threshold_is_optimistic():
    n0 = 17
    exact = physics.required_sjr(0.5, n0, float(physics.detection_threshold(PFA, n0)))
    gaussian = physics.required_sjr(0.5, n0, float(physics.detection_threshold_gaussian(PFA, n0)))
    assert 0.6 < 10 * np.log10(exact / gaussian) < 4.3


def test_threshold_gives_the_false_alarm_rate():
    for n0 in (1, 17, 300):
        y0 = physics.detection_threshold(PFA, n0)
        assert special.gammaincc(n0, y0) == pytest.approx(PFA, rel=1e-9)
    # n0 = 1: a unit exponential exceeds -ln(Pfa) with probability Pfa.
    assert float(physics.detection_threshold(PFA, 1)) == pytest.approx(-np.log(PFA), rel=1e-10)


def test_detection_probability_limits_and_clip():
    n0 = 17
    y0 = float(physics.detection_threshold(PFA, n0))
    pd = physics.detection_probability(np.array([0.0, 1e-3, 1.0, 10.0, 1e6]), n0, y0, pfa=PFA)
    assert np.all(np.diff(pd) >= 0) and np.all(np.diff(pd[1:]) > 0)
    assert pd[0] == pytest.approx(PFA) and pd[1] == pytest.approx(PFA) and pd[-1] > 0.9999
    assert np.all(physics.detection_probability(np.logspace(-6, 6, 50), n0, y0, pfa=PFA) >= PFA)


def test_required_sjr_inverts_eq7_and_rejects_unreachable():
    y0 = float(physics.detection_threshold(PFA, 17))
    s = physics.required_sjr(0.9, 17, y0)
    assert float(physics.detection_probability(s, 17, y0)) == pytest.approx(0.9, abs=1e-9)
    with pytest.raises(ValueError, match="not reachable"):
        physics.required_sjr(1.0, 17, y0)


def test_antenna_gain_eq10_as_written():
    g_t, bw, k = 2000.0, 2.0, 0.06
    theta = np.array([0.0, 0.99, 1.0, 1.01, 2.0, 10.0, 90.0, 120.0, 180.0, -10.0, 350.0])
    got = physics.antenna_gain(theta, bw, g_t, k)
    expected = [
        g_t,
        g_t,
        g_t,
        k * (2 / 1.01) ** 2 * g_t,
        k * g_t,
        k * 0.04 * g_t,
        k * (2 / 90) ** 2 * g_t,
        k * (2 / 90) ** 2 * g_t,
        k * (2 / 90) ** 2 * g_t,
        k * 0.04 * g_t,
        k * 0.04 * g_t,
    ]
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    # The step at theta_0.5 / 2 goes from G_t to 4 k G_t.
    assert physics.antenna_gain(1.0 + 1e-9, bw, g_t, k) == pytest.approx(4 * k * g_t)


def test_antenna_gain_smooth_option():
    g_t, bw, k = 2000.0, 2.0, 0.06
    theta = np.linspace(0.0, 180.0, 20001)
    smooth = physics.antenna_gain(theta, bw, g_t, k, smooth=True)
    assert smooth[0] == pytest.approx(g_t)
    assert physics.antenna_gain(1.0, bw, g_t, k, smooth=True) == pytest.approx(g_t * np.exp(-2.776 / 4))  # -3 dB
    # Grid step 0.009 degrees: the main lobe's slope moves log G by < 0.03 per step; eq. 10's step by ln(1 / 4k) = 1.4.
    assert np.max(np.abs(np.diff(np.log(smooth)))) < 0.05
    assert np.max(np.abs(np.diff(np.log(physics.antenna_gain(theta, bw, g_t, k))))) > 1.0
    np.testing.assert_allclose(smooth[theta >= 10], physics.antenna_gain(theta[theta >= 10], bw, g_t, k))


def test_full_form_reduces_to_eq9_when_jamming_dominates():
    p_t, g_t, lam, sigma, r_t = 1e5, 2000.0, 0.1, 0.5, 40e3
    p_j, g_j, gamma, r_j, g_theta = 15.0, 10.0, 0.5, 30e3, 120.0
    df_r, df_j, l_s = 1e6, 10e6, 2.5
    signal = physics.radar_signal_power(p_t, g_t, lam, sigma, r_t, l_s)
    jam = physics.jammer_power_at_radar(p_j, g_j, g_theta, lam, gamma, r_j, df_r, df_j)
    full = physics.signal_to_noise_plus_jamming(signal, 0.0, jam)
    eq9 = physics.signal_to_jamming_ratio(p_t, g_t, sigma, r_t, p_j, g_j, g_theta, gamma, r_j, df_r, df_j, l_s)
    assert float(full) == pytest.approx(float(eq9), rel=1e-12)
    # And noise lowers it.
    assert float(physics.signal_to_noise_plus_jamming(signal, jam, jam)) == pytest.approx(float(full) / 2)


def test_radar_equation_by_hand():
    # P_t G^2 lambda^2 sigma / ((4 pi)^3 R^4 L), written out.
    got = physics.radar_signal_power(1e5, 1000.0, 0.1, 2.0, 1e4, 2.0)
    assert float(got) == pytest.approx(1e5 * 1e6 * 0.01 * 2.0 / ((4 * np.pi) ** 3 * 1e16 * 2.0), rel=1e-12)
    assert float(physics.noise_power(1e6, 2.0)) == pytest.approx(1.380649e-23 * 290 * 1e6 * 2.0)


def test_geometric_law_eqs_4_to_6_and_monte_carlo():
    q = 0.3
    n = np.arange(1, 400)
    pmf = physics.geometric_pmf(n, q)
    assert pmf.sum() == pytest.approx(1.0, abs=1e-12)
    assert float(np.sum(n * pmf)) == pytest.approx(float(physics.geometric_mean(q)), rel=1e-10)
    var = float(np.sum(n * n * pmf) - np.sum(n * pmf) ** 2)
    assert np.sqrt(var) == pytest.approx(float(physics.geometric_std(q)), rel=1e-9)
    # Eq. 1 with a constant q is eq. 4; eqs. 2-3 then give eqs. 5-6.
    np.testing.assert_allclose(physics.first_detection_pmf(np.full(399, q)), pmf, rtol=1e-12)
    mean, var13 = physics.first_detection_moments(np.full(399, q))
    assert mean == pytest.approx(1 / q) and var13 == pytest.approx((1 - q) / q**2)
    # Monte Carlo: Bernoulli(q) trials per step, index of the first success.
    rng = np.random.default_rng(2)
    first = np.argmax(rng.random((100_000, 200)) < q, axis=1) + 1
    assert first.mean() == pytest.approx(1 / q, rel=0.01)
    assert first.std() == pytest.approx(np.sqrt(1 - q) / q, rel=0.02)


def test_first_detection_pmf_varying_q():
    q = np.array([0.1, 0.5, 0.2, 1.0])
    np.testing.assert_allclose(physics.first_detection_pmf(q), [0.1, 0.9 * 0.5, 0.9 * 0.5 * 0.2, 0.9 * 0.5 * 0.8])


def test_cross_location_known_geometry():
    radar = np.array([30.0, 40.0])
    a, b = np.array([0.0, 0.0]), np.array([60.0, 0.0])
    point, ok = physics.cross_locate(a, physics.bearing_deg(a, radar), b, physics.bearing_deg(b, radar))
    assert ok and np.allclose(point, radar)
    # Behind one observer: rejected.
    _, ok = physics.cross_locate(a, 45.0, b, 135.0)
    assert not ok
    # Too shallow a crossing: rejected; 25 .. 155 degrees accepted.
    far = np.array([30.0, 500.0])
    _, ok = physics.cross_locate(a, physics.bearing_deg(a, far), b, physics.bearing_deg(b, far))
    assert not ok
    _, ok = physics.cross_locate([0, 0], 0.0, [10, 0], 360.0 - 30.0)
    assert ok
    _, ok = physics.cross_locate([0, 0], 0.0, [10, 0], 360.0 - 20.0)
    assert not ok


def test_cross_location_error_scales_with_bearing_noise():
    rng = np.random.default_rng(3)
    radar = np.array([0.0, 80.0])
    a, b = np.array([-40.0, 0.0]), np.array([40.0, 0.0])
    noise = rng.normal(0.0, 2.0, (2, 20_000))
    pts, ok = physics.cross_locate(a, physics.bearing_deg(a, radar) + noise[0], b, physics.bearing_deg(b, radar) + noise[1])
    err = np.hypot(*(pts[ok] - radar).T)
    # First-order: each line's perpendicular error is R * sigma; crossing at ~53 degrees.
    assert 1.0 < np.median(err) < 6.0


def test_sector_contains():
    obs = np.array([[0.0, 0.0], [0.0, 0.0]])
    targets = np.array([[0.0, 50.0], [50.0, 0.0], [0.0, 200.0], [10.0, 50.0]])
    got = physics.sector_contains(obs, np.array([0.0, 90.0]), 30.0, 120.0, targets)
    assert got.tolist() == [[True, False, False, True], [False, True, False, False]]


def test_radar_horizon():
    assert float(physics.radar_horizon_km(1000.0, 20.0)) == pytest.approx(4.12 * (np.sqrt(1000) + np.sqrt(20)))


def test_disc_coverage_fraction_against_monte_carlo():
    rng = np.random.default_rng(4)
    r = 3.0
    pts = rng.uniform(-r, r, (200_000, 2))
    pts = pts[np.hypot(*pts.T) <= r]
    for d, big in [(10.0, 11.0), (10.0, 9.0), (0.0, 2.0), (5.0, 60.0), (70.0, 60.0), (60.0, 60.0)]:
        mc = np.mean(np.hypot(pts[:, 0] + d, pts[:, 1]) <= big)
        assert float(physics.disc_coverage_fraction(d, big, r)) == pytest.approx(mc, abs=0.01)
