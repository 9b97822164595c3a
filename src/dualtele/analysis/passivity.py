"""Passivity of the 3-port network: is the hybrid matrix positive real? (section 4, Theorems 1-2)

Theorem 2's conditions 1 and 2 hold for eqs. 27-35 whatever the parameters (the only
denominator with delays, ``1 - alpha(1-alpha) e^{-2 d3 s}``, vanishes only where
``|e^{-2 d3 s}| >= 4``, i.e. in the open left half-plane; the entries are real for real ``s``).
Condition 3 is checked on the imaginary axis: the smallest eigenvalue of the Hermitian part
``P(w) = (H(jw) + H(jw)^*)/2`` over a frequency band.  A negative value anywhere on the axis
(away from a pole) proves that H is *not* positive real, because by continuity P stays
indefinite just to the right of that point.  A non-negative minimum over a finite band proves
only band-limited passivity: :func:`structural_obstructions` lists why the full axis always fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize_scalar

from dualtele.analysis.hybrid import LoopParams, hybrid_closed_form, hybrid_ideal

POINTS_PER_RIPPLE = 16      # grid points per shortest delay ripple at the top of the band
POINTS_PER_DECADE = 200     # floor: resolves rational resonances down to damping ratio ~0.03
MAX_GRID_POINTS = 400_000        # beyond this the grid is capped (and the result says so)
DEFAULT_W_MIN = 1e-3        # rad/s; a period of ~1.7 h, far longer than any experiment


def hermitian_part(H: np.ndarray) -> np.ndarray:
    """``(H + H^*)/2`` over the last two axes."""
    return 0.5 * (H + np.conj(np.swapaxes(H, -1, -2)))


def min_hermitian_eig(H: np.ndarray) -> np.ndarray:
    """Smallest eigenvalue of the Hermitian part, for each matrix of a stack."""
    return np.linalg.eigvalsh(hermitian_part(H))[..., 0]


def ripple_delay(p: LoopParams) -> float:
    """The longest delay combination whose ripple ``e^{-j w tau}`` can show up in P(w).

    The entries carry ``e^{-jw tau}`` for tau in {d1, d2, d3, d1+d3, d2+d3} and, through
    ``1/(1 - c e^{-2 d3 jw})``, multiples of 2 d3 with weights ``c^k <= 4^-k``; the Hermitian part
    combines an entry with the conjugate of its transpose, which adds such delays together.
    ``2 (d1 + d2 + d3)`` bounds every sum of two of them, so its ripple period ``2 pi / tau`` is the
    shortest feature in w that has to be sampled.
    """
    return 2.0 * (p.d1 + p.d2 + p.d3)


@dataclass
class Grid:
    w: np.ndarray
    log_step: float
    tau: float
    capped: bool

    def describe(self) -> str:
        return (f"{len(self.w)} log-spaced points, ratio {math.exp(self.log_step):.6f} between neighbours "
                f"({POINTS_PER_RIPPLE} points per ripple of period 2*pi/{self.tau:g} rad/s at the top of the band, "
                f"at least {POINTS_PER_DECADE} per decade)" + (" -- CAPPED, ripples under-resolved" if self.capped else ""))


def frequency_grid(p: LoopParams, w_min: float, w_max: float) -> Grid:
    """Log-spaced grid whose step at ``w_max`` is 1/POINTS_PER_RIPPLE of the shortest ripple period.

    On a log grid the absolute step grows with w, so it is finest where it needs to be least; the
    ratio between neighbours is chosen so that the step at the top, ``w_max * log_step``, is
    ``(2 pi / tau) / POINTS_PER_RIPPLE``; then every lower frequency is sampled at least as finely.
    """
    if not (0 < w_min < w_max):
        raise ValueError(f"frequency band must satisfy 0 < w_min < w_max, got [{w_min}, {w_max}]")
    tau = ripple_delay(p)
    step = math.log(10) / POINTS_PER_DECADE
    if tau > 0:
        step = min(step, 2 * math.pi / (tau * POINTS_PER_RIPPLE * w_max))
    n = int(math.ceil(math.log(w_max / w_min) / step)) + 1
    capped = n > MAX_GRID_POINTS
    if capped:
        n = MAX_GRID_POINTS
        step = math.log(w_max / w_min) / (n - 1)
    return Grid(np.exp(np.linspace(math.log(w_min), math.log(w_max), n)), step, tau, capped)


@dataclass
class PassivityResult:
    w: np.ndarray
    lam_min: np.ndarray           # min eigenvalue of P(w) for the law's H (eqs. 27-35)
    lam_min_ideal: float          # eq. 26: constant in w
    w_at_min: float
    min_eig: float
    grid: Grid
    band: tuple[float, float]
    obstructions: list[str] = field(default_factory=list)

    @property
    def passive_in_band(self) -> bool:
        return bool(self.min_eig >= -1e-12)

    @property
    def ideal_passive(self) -> bool:
        return bool(self.lam_min_ideal >= -1e-12)

    @property
    def fraction_negative(self) -> float:
        return float(np.mean(self.lam_min < -1e-12))

    def to_dict(self) -> dict:
        return {
            "band_rad_s": list(self.band),
            "grid": {"points": int(len(self.w)), "neighbour_ratio": math.exp(self.grid.log_step),
                     "ripple_delay_s": self.grid.tau, "points_per_ripple": POINTS_PER_RIPPLE,
                     "min_points_per_decade": POINTS_PER_DECADE, "capped": self.grid.capped},
            "law": {"min_eig": self.min_eig, "w_at_min_rad_s": self.w_at_min,
                    "passive_in_band": self.passive_in_band,
                    "fraction_of_grid_negative": self.fraction_negative},
            "ideal": {"min_eig": self.lam_min_ideal, "passive": self.ideal_passive},
            "positive_real": False if self.obstructions else None,
            "obstructions": self.obstructions,
        }


def ideal_min_eig(alpha: float) -> float:
    """Eq. 26's Hermitian part has eigenvalues 0 and +-sqrt(alpha^2 + (1-alpha)^2)/2."""
    return float(min_hermitian_eig(hybrid_ideal(alpha)))


def structural_obstructions(p: LoopParams) -> list[str]:
    """Reasons, valid for every frequency grid, why eqs. 27-35 cannot be positive real.

    Uses one fact about positive semidefinite matrices: ``|P_ij|^2 <= P_ii P_jj``.
    """
    a = p.alpha
    out = []
    # (1) high frequency: Re H33 = B_sd w^2/|Z_s(jw)|^2 ~ B_sd/(M_sd^2 w^2) -> 0 (M_sd > 0 always)
    out.append(
        "high frequency: Re H33(jw) = B_sd w^2/|Z_sd(jw)|^2 falls like 1/w^2 because M_sd > 0, while the "
        "couplings P13 = (H13 + conj H31)/2 and P23 = (H23 + conj H32)/2 are bounded almost-periodic "
        "functions that do not tend to 0 (at alpha = 1 |P23| = 1/2 exactly; at alpha = 0 |P13| = 1/2), "
        "and P11, P22 stay bounded or become negative: |P13|^2 <= P11 P33 fails for large w")
    if p.Ksd > 0:
        out.append(
            f"low frequency: K_sd = {p.Ksd:g} > 0 makes Re H33(jw) -> 0 as w -> 0, while P13 -> -(1-alpha)/2 = "
            f"{-(1 - a) / 2:g} and P23 -> -alpha/2 = {-a / 2:g} (the network is transparent at DC); "
            "a positive semidefinite matrix with a zero diagonal entry needs a zero row there")
    if 0 < a < 1 and p.d3 > 0:
        out.append(
            "P11 = Re[(B_1d + j(M_1d w - K_1d/w)) / (1 - alpha(1-alpha) e^{-2j d3 w})] takes negative values "
            "wherever (M_1d w - K_1d/w) sin(2 d3 w) is large and negative, since 0 < alpha < 1 and d3 > 0")
    if abs(a * p.K1 - (1 - a) * p.K2) > 1e-12 * max(1.0, p.K1, p.K2):
        out.append(
            f"pole at s = 0: the residues of H11, H12, H21, H22 form [[K1, (1-alpha) K2], [alpha K1, K2]]/(1-alpha+alpha^2), "
            f"not symmetric because alpha K_1d = {a * p.K1:g} != (1-alpha) K_2d = {(1 - a) * p.K2:g}; "
            "P12 then grows like 1/w as w -> 0")
    return out


def analyse(p: LoopParams, w_min: float = DEFAULT_W_MIN, w_max: float | None = None) -> PassivityResult:
    """Min eigenvalue of the Hermitian part of H(jw), eqs. 27-35, over [w_min, w_max].

    ``w_max`` defaults to the sampled loop's Nyquist frequency ``pi / Ts``. The grid minimum is
    refined by a bounded scalar search between its two neighbours.
    """
    if w_max is None:
        w_max = math.pi / p.Ts
    grid = frequency_grid(p, w_min, w_max)
    w = grid.w
    lam = np.empty_like(w)
    chunk = 50_000
    for i in range(0, len(w), chunk):
        lam[i:i + chunk] = min_hermitian_eig(hybrid_closed_form(p, 1j * w[i:i + chunk]))
    k = int(np.argmin(lam))
    w_best, lam_best = float(w[k]), float(lam[k])
    lo, hi = w[max(k - 1, 0)], w[min(k + 1, len(w) - 1)]
    if hi > lo:
        f = lambda x: float(min_hermitian_eig(hybrid_closed_form(p, 1j * x)))  # noqa: E731
        r = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10 * hi})
        if r.fun < lam_best:
            w_best, lam_best = float(r.x), float(r.fun)
    return PassivityResult(w=w, lam_min=lam, lam_min_ideal=ideal_min_eig(p.alpha), w_at_min=w_best,
                           min_eig=lam_best, grid=grid, band=(w_min, w_max),
                           obstructions=structural_obstructions(p))


def plot(res: PassivityResult, path, title: str = "") -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.semilogx(res.w, res.lam_min, lw=0.8, label="eqs. 27-35 (the law)")
    ax.axhline(res.lam_min_ideal, color="C1", ls="--", lw=1, label=f"ideal, eq. 26 ({res.lam_min_ideal:.3g})")
    ax.axhline(0, color="k", lw=0.6)
    ax.plot([res.w_at_min], [res.min_eig], "rv", label=f"min {res.min_eig:.3g} at {res.w_at_min:.3g} rad/s")
    span = max(np.max(np.abs(res.lam_min)), 1e-9)
    ax.set_yscale("symlog", linthresh=max(1e-3, 1e-3 * span))
    ax.set_xlabel("w [rad/s]")
    ax.set_ylabel("min eig (H(jw) + H(jw)*)/2")
    verdict = "passive in band" if res.passive_in_band else "NOT passive"
    ax.set_title((title + ": " if title else "") + verdict)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
