"""The hybrid matrix (eqs. 26-35) and the passivity verdict.

Tolerances: two exact double-precision computations of the same rational/exponential
expression agree to roundoff; entries are O(1e3) at most at the test frequencies, so a relative
1e-10 leaves six orders of magnitude for the conditioning of a 9x9 solve.
"""

import math

import numpy as np
import pytest

from dualtele.analysis import passivity as P
from dualtele.analysis.hybrid import (LoopParams, hybrid_closed_form, hybrid_ideal, hybrid_implemented,
                                      impedance)

S_TEST = np.array([0.3 + 2.0j, 5.0j, -0.1 + 0.7j, 1.5 + 0.0j, 0.02 + 40.0j])
PAPER = LoopParams(Ts=0.01, d1=0.4, d2=0.2, d3=0.5, Me=1.5, Be=5, Ke=5)


def rel(a, b):
    return np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b)))


@pytest.mark.parametrize("ff", ["measured", "model"])
@pytest.mark.parametrize("alpha", [0.0, 0.3, 0.5, 1.0])
def test_closed_form_equals_law_solved_numerically(ff, alpha):
    # asymmetric impedances and delays so that every entry is distinct
    p = LoopParams(alpha=alpha, d1=0.37, d2=0.11, d3=0.52, M1=0.2, B1=0.7, K1=3.0, M2=0.05, B2=0.3, K2=9.0,
                   Msd=7.0, Bsd=20.0, Ksd=40.0, feedforward=ff)
    assert rel(hybrid_implemented(p, S_TEST), hybrid_closed_form(p, S_TEST)) < 1e-10


def test_closed_form_satisfies_the_impedance_equations():
    """Y = H U must satisfy eqs. 10, 11 and 14 for an arbitrary input U (a third, direct check)."""
    p = LoopParams(alpha=0.3, d1=0.37, d2=0.11, d3=0.52, M1=0.2, B1=0.7, K1=3.0, M2=0.05, B2=0.3, K2=9.0,
                   Msd=7.0, Bsd=20.0, Ksd=40.0)
    rng = np.random.default_rng(1)
    a = p.alpha
    for s in S_TEST:
        U = rng.normal(size=3) + 1j * rng.normal(size=3)
        Fh1, Fh2, vs = hybrid_closed_form(p, s) @ U
        v1, v2, Fe = U[0], U[1], -U[2]
        e1, e2, e3 = (np.exp(-d * s) for d in (p.d1, p.d2, p.d3))
        r1 = a * e1 * Fe + (1 - a) * e3 * Fh2
        r2 = a * e3 * Fh1 + (1 - a) * e2 * Fe
        assert abs(impedance(p.M1, p.B1, p.K1, s) * v1 / s - (Fh1 - r1)) < 1e-10 * (1 + abs(Fh1))
        assert abs(impedance(p.M2, p.B2, p.K2, s) * v2 / s - (Fh2 - r2)) < 1e-10 * (1 + abs(Fh2))
        err = (vs - a * e1 * v1 - (1 - a) * e2 * v2) / s
        assert abs(impedance(p.Msd, p.Bsd, p.Ksd, s) * err + Fe) < 1e-10 * (1 + abs(Fe))


def test_alpha_one_limit():
    """alpha = 1: operator 1 alone drives the slave; master 2 only feels master 1's hand."""
    p = PAPER.with_(alpha=1.0)
    s = S_TEST
    Z1, Z2, Zs = (impedance(M, B, K, s) for M, B, K in
                  [(p.M1, p.B1, p.K1), (p.M2, p.B2, p.K2), (p.Msd, p.Bsd, p.Ksd)])
    e1, e2, e3 = (np.exp(-d * s) for d in (p.d1, p.d2, p.d3))
    want = np.stack([np.stack([Z1 / s, 0 * s, -e1], -1),
                     np.stack([e3 * Z1 / s, Z2 / s, -e3 * e1], -1),
                     np.stack([e1, 0 * s, s / Zs], -1)], -2)
    assert rel(hybrid_closed_form(p, s), want) < 1e-12


def test_alpha_zero_limit():
    """alpha = 0: the mirror image, operator 2 drives the slave."""
    p = PAPER.with_(alpha=0.0)
    s = S_TEST
    Z1, Z2, Zs = (impedance(M, B, K, s) for M, B, K in
                  [(p.M1, p.B1, p.K1), (p.M2, p.B2, p.K2), (p.Msd, p.Bsd, p.Ksd)])
    e1, e2, e3 = (np.exp(-d * s) for d in (p.d1, p.d2, p.d3))
    want = np.stack([np.stack([Z1 / s, e3 * Z2 / s, -e3 * e2], -1),
                     np.stack([0 * s, Z2 / s, -e2], -1),
                     np.stack([0 * s, e2, s / Zs], -1)], -2)
    assert rel(hybrid_closed_form(p, s), want) < 1e-12


@pytest.mark.parametrize("alpha", [0.0, 0.25, 0.5, 0.8, 1.0])
def test_zero_delay_limit_and_dc_transparency(alpha):
    """No delay: the denominators become 1 - alpha + alpha^2, and at s -> 0 the force entries and
    the velocity gains equal eq. 26 (static transparency), since alpha + (1-alpha)^2 = 1 - alpha + alpha^2."""
    p = PAPER.with_(alpha=alpha, d1=0.0, d2=0.0, d3=0.0)
    s = S_TEST
    c = 1 - alpha + alpha ** 2
    H = hybrid_closed_form(p, s)
    Z1 = impedance(p.M1, p.B1, p.K1, s)
    assert rel(H[..., 0, 0], Z1 / (s * c)) < 1e-12
    assert rel(H[..., 1, 0], alpha * Z1 / (s * c)) < 1e-12
    assert rel(H[..., 0, 2], -np.ones_like(s)) < 1e-12
    assert rel(H[..., 1, 2], -np.ones_like(s)) < 1e-12
    H0 = hybrid_closed_form(p.with_(d1=0.4, d2=0.2, d3=0.5), np.array(1e-9j))
    ideal = hybrid_ideal(alpha)
    # at w = 1e-9 the delay phases are 1e-9 rad: the static entries match eq. 26 to ~1e-9
    for i, j in [(0, 2), (1, 2), (2, 0), (2, 1), (2, 2)]:
        assert abs(H0[i, j] - ideal[i, j]) < 1e-6


@pytest.mark.parametrize("alpha", [0.0, 0.3, 0.5, 1.0])
def test_ideal_hybrid_matrix_is_never_passive(alpha):
    """Eq. 26's Hermitian part [[0,0,(alpha-1)/2],[0,0,-alpha/2],[., ., 0]] has eigenvalues
    0 and +-sqrt(alpha^2 + (1-alpha)^2)/2: indefinite for every alpha (docs/stability.md)."""
    ev = np.linalg.eigvalsh(P.hermitian_part(hybrid_ideal(alpha)))
    r = math.sqrt(alpha ** 2 + (1 - alpha) ** 2) / 2
    assert np.allclose(ev, [-r, 0.0, r], atol=1e-14)
    assert P.ideal_min_eig(alpha) == pytest.approx(-r, abs=1e-14)


def test_denominator_zeros_are_in_the_left_half_plane():
    """Theorem 2 condition 1: 1 - c e^{-2 d3 s} = 0 at Re s = ln(c)/(2 d3) < 0 since c <= 1/4."""
    for alpha in (0.1, 0.5, 0.9):
        c = alpha - alpha ** 2
        for d3 in (0.05, 0.5, 3.0):
            s = math.log(c) / (2 * d3)
            assert s < 0
            assert abs(1 - c * np.exp(-2 * d3 * s)) < 1e-12


def test_hand_decided_band_passive_case():
    """d = 0, alpha = 1/2, equal masters with K = 0, K_sd = 0. By hand (docs/stability.md):
    P = [[B/c, B/(2c), -1/4], [B/(2c), B/c, -1/4], [-1/4, -1/4, r(w)]] with c = 3/4 and
    r(w) = B_sd/(B_sd^2 + M_sd^2 w^2); the Schur complement is r(w) - 1/(16 B), so P >= 0 exactly
    for w <= w* = sqrt(16 B B_sd - B_sd^2)/M_sd."""
    B, Bsd, Msd = 1.0, 2.0, 0.1
    p = LoopParams(alpha=0.5, M1=0.3, B1=B, K1=0.0, M2=0.3, B2=B, K2=0.0, Msd=Msd, Bsd=Bsd, Ksd=0.0, Ts=0.01)
    w_star = math.sqrt(16 * B * Bsd - Bsd ** 2) / Msd
    assert P.analyse(p, 1e-3, 0.9 * w_star).passive_in_band
    r = P.analyse(p, 1e-3, 2 * w_star)
    assert not r.passive_in_band
    neg = r.w[r.lam_min < -1e-12]
    # the first negative grid point lies within one grid step (ratio ~1.0116) of w*
    assert neg.min() == pytest.approx(w_star, rel=0.012)


def test_paper_parameters_are_not_passive_near_dc():
    """K_sd > 0: Re H33 -> 0 at DC while P13 -> -(1-alpha)/2, P23 -> -alpha/2. For d = 0 the DC
    Hermitian part is [[B/c, B/(2c), -1/4], [B/(2c), B/c, -1/4], [-1/4, -1/4, 0]] at alpha = 1/2."""
    p = LoopParams(Ts=0.01)           # paper impedances, no delay
    c = 0.75
    B = p.B1
    P0 = np.array([[B / c, B / (2 * c), -0.25], [B / (2 * c), B / c, -0.25], [-0.25, -0.25, 0.0]])
    want = np.linalg.eigvalsh(P0)[0]
    got = float(P.min_hermitian_eig(hybrid_closed_form(p, np.array(1e-4j))))
    # P33 = B_sd w^2/K_sd^2 = 3.2e-11 at w = 1e-4: the eigenvalue moves by less than 1e-9
    assert got == pytest.approx(want, abs=1e-9)
    assert want < -0.2
    for d in [(0.4, 0.4, 0.4), (0.4, 0.2, 0.5)]:
        r = P.analyse(PAPER.with_(d1=d[0], d2=d[1], d3=d[2]))
        assert not r.passive_in_band and r.min_eig < -1


def test_alpha_one_keeps_a_half_coupling_at_every_frequency():
    """The high-frequency obstruction: at alpha = 1, |P23| = |H23|/2 = 1/2 for all w while
    Re H33 -> 0, so H is never positive real on the whole axis."""
    p = PAPER.with_(alpha=1.0)
    w = np.logspace(-2, 4, 500)
    Pm = P.hermitian_part(hybrid_closed_form(p, 1j * w))
    assert np.allclose(np.abs(Pm[:, 1, 2]), 0.5, atol=1e-12)
    assert Pm[-1, 2, 2].real < 1e-5          # B_sd/(M_sd^2 w^2) = 2e-10 at 1e4 rad/s


def test_p11_goes_negative_with_delay_between_masters():
    p = PAPER.with_(alpha=0.5, d3=0.5)
    w = np.linspace(1, 300, 20000)
    P11 = P.hermitian_part(hybrid_closed_form(p, 1j * w))[:, 0, 0].real
    # X Im(den)/|den|^2 with X = M_1d w ~ 30 and Im(den) = c sin(2 d3 w), c = 1/4: about -7 near 300 rad/s
    assert P11.min() < -1.0
    assert P.hermitian_part(hybrid_closed_form(p.with_(d3=0.0), 1j * w))[:, 0, 0].real.min() > 0


def test_grid_resolves_the_ripples():
    """The default grid's minimum agrees with a 4x finer grid to 1% (and the step rule holds)."""
    p = PAPER
    r = P.analyse(p)
    w_top = r.grid.w[-1] - r.grid.w[-2]
    assert w_top <= 2 * math.pi / (P.ripple_delay(p) * P.POINTS_PER_RIPPLE) * 1.0001
    fine = np.exp(np.linspace(math.log(1e-3), math.log(math.pi / p.Ts), 4 * len(r.w)))
    lam = P.min_hermitian_eig(hybrid_closed_form(p, 1j * fine))
    assert r.min_eig == pytest.approx(lam.min(), rel=0.01)
    assert r.min_eig <= lam.min() + 1e-9 * abs(lam.min())     # the refinement never reports above the fine grid


def test_passivity_cli_json_and_bad_band(tmp_path):
    import json

    from click.testing import CliRunner

    from dualtele.cli import cli
    cfgp = tmp_path / "c.yaml"
    cfgp.write_text("timing: {Ts: 0.01}\ndelays: {d1: 0.4, d2: 0.2, d3: 0.5}\n")
    fig = tmp_path / "p.png"
    res = CliRunner().invoke(cli, ["passivity", str(cfgp), "--json", "--plot", str(fig)])
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    assert d["law"]["passive_in_band"] is False and d["ideal"]["passive"] is False
    assert d["band_rad_s"][1] == pytest.approx(math.pi / 0.01)
    assert d["positive_real"] is False and fig.stat().st_size > 1000
    bad = CliRunner().invoke(cli, ["passivity", str(cfgp), "--w-min", "10", "--w-max", "1", "--no-plot"])
    assert bad.exit_code == 2 and "band" in bad.output and "Traceback" not in bad.output
    missing = CliRunner().invoke(cli, ["passivity", str(tmp_path / "nope.yaml")])
    assert missing.exit_code == 2 and "no such config" in missing.output
