"""Size distributions and the swelling law, checked against scipy.stats and mass balance."""

import numpy as np
import pytest
from scipy import stats

from granpore.psd import PSD, PSDError, SieveCurve, swell, swelling_factor, swollen_density
from granpore.scene import DATA_DIR


def test_swelling_law_mass_balance():
    # Eq. 7 of the paper: Q = (rho_w (R^3 - R0^3) + rho_s R0^3) / (rho_s R0^3)
    rho_s, rho_w = 1600.0, 1000.0
    for q in (1.0, 5.0, 20.0, 40.0):
        f = swelling_factor(q, rho_s, rho_w)
        r0 = 150e-6
        r = r0 * f
        q_back = (rho_w * (r**3 - r0**3) + rho_s * r0**3) / (rho_s * r0**3)
        assert q_back == pytest.approx(q, rel=1e-12)
    assert swelling_factor(1.0) == 1.0
    assert swelling_factor(20.0) == pytest.approx(31.4 ** (1 / 3), rel=1e-14)
    np.testing.assert_allclose(swell([1.0, 2.0], 40.0), np.array([1.0, 2.0]) * 63.4 ** (1 / 3))


def test_swollen_density_is_mass_over_volume():
    q = 20.0
    r0, f = 1.0, swelling_factor(q)
    mass = q * 1600.0 * 4 / 3 * np.pi * r0**3
    assert swollen_density(q) == pytest.approx(mass / (4 / 3 * np.pi * (f * r0) ** 3))


@pytest.mark.parametrize("q", [0.5, 0.999, float("nan")])
def test_swelling_rejects_q_below_one(q):
    with pytest.raises(PSDError, match="absorption_ratio"):
        swelling_factor(q)


def test_truncated_normal_matches_scipy():
    mean, sd, lo = 150e-6, 30e-6, 60e-6
    p = PSD("normal", mean=mean, sd=sd, min_radius=lo)
    r = p.sample(20000, np.random.default_rng(3))
    assert r.min() >= lo
    ref = stats.truncnorm((lo - mean) / sd, np.inf, loc=mean, scale=sd)
    assert stats.kstest(r, ref.cdf).pvalue > 0.01
    rep = p.truncation_report()
    assert rep["cut_below"] == pytest.approx(stats.norm.cdf(-3.0), rel=1e-9)


def test_lognormal_matches_scipy():
    p = PSD("lognormal", median=100e-6, sigma=0.3, min_radius=40e-6, max_radius=300e-6)
    r = p.sample(20000, np.random.default_rng(4))
    base = stats.lognorm(s=0.3, scale=100e-6)
    a, b = base.cdf(40e-6), base.cdf(300e-6)
    assert stats.kstest(r, lambda x: (base.cdf(np.clip(x, 40e-6, 300e-6)) - a) / (b - a)
                        ).pvalue > 0.01


def test_sieve_mass_fractions_are_reproduced():
    curve = SieveCurve.from_csv(DATA_DIR / "hostun_psd.csv")
    d = curve.sample_diameters(400_000, np.random.default_rng(5))
    mass = d**3
    for dk, fk in zip(curve.diameter, curve.passing):
        frac = mass[d <= dk].sum() / mass.sum()
        assert frac == pytest.approx(fk, abs=0.006)
    # d50 of the mass distribution is the quoted 0.33 mm
    order = np.argsort(d)
    cm = np.cumsum(mass[order]) / mass.sum()
    assert d[order][np.searchsorted(cm, 0.5)] == pytest.approx(0.33e-3, abs=0.01e-3)


def test_sieve_single_interval_number_density_is_d_minus_3():
    # uniform mass density on [a, b] -> number density ~ d^-3; its number median is analytic
    a, b = 1.0, 2.0
    curve = SieveCurve(np.array([a, b]), np.array([0.0, 1.0]))
    d = curve.sample_diameters(200_000, np.random.default_rng(6))
    median = (0.5 * (a**-2 + b**-2)) ** -0.5
    assert np.median(d) == pytest.approx(median, rel=0.005)
    # not the mass median (1.5), which a naive "sieve curve as number CDF" would give
    assert abs(np.median(d) - 1.5) > 0.2


def test_sieve_number_weights_favour_fine_grains():
    curve = SieveCurve.from_csv(DATA_DIR / "hostun_psd.csv")
    w = curve.number_weights()
    assert w.sum() == pytest.approx(1.0)
    # 0.18 % of the mass below 0.1475 mm is a much larger share of the grains
    assert w[0] > 0.0018 * 5


@pytest.mark.parametrize("d,f,msg", [
    ([0.1, 0.05], [0.0, 1.0], "increasing"),
    ([0.1, 0.2], [0.0, 0.7], "end at 1"),
    ([0.1, 0.2, 0.3], [0.0, 0.6, 0.5, ], "non-decreasing"),
    ([-0.1, 0.2], [0.0, 1.0], "> 0"),
])
def test_bad_sieve_curves(d, f, msg):
    with pytest.raises(PSDError, match=msg):
        SieveCurve(np.array(d), np.array(f))
