"""The power spectrum of the wall force (Debregeas & Josserand, eq. 5) and its two limits.

Each distance r from the wall contributes a two-state signal of height F(r) = r^(D-1): "on" for a
time of mean tau0 = 1 (a slip), "off" for a time of mean tau'(r) = 1/P(r). With exponential
on and off times (a random telegraph signal) its spectrum is the Lorentzian (the paper's Q_r):

    Q_r(w) = F^2/pi * tau'/(tau' + 1)^2 * (1/T) / (w^2 + 1/T^2),   1/T = 1/tau' + 1
           = F^2 P / (pi (1 + P) (w^2 + (1 + P)^2)).

Normalisation (the paper's): Q is two-sided in angular frequency, Integral_{-inf}^{inf} Q_r dw =
F^2 p (1 - p), p = 1/(1 + tau') the fraction of time on: the variance of one layer's signal. So
Q(w) = S(w)/(2 pi) with S(w) = Integral C(t) exp(-i w t) dt, C the autocovariance. The one-sided
spectrum in ordinary frequency f = w/(2 pi) (what ``scipy.signal.welch`` returns, with
Integral_0^inf G df = variance) is G(f) = 4 pi Q(2 pi f): see :func:`one_sided_from_paper`.

Independent layers add: Q(w) = Integral_0^inf Q_r(w) dr (per grain diameter of r), whose limits are

    Q(0)  = (1/pi) Integral F^2 P / (1 + P)^3 dr,
    c_inf = lim w^2 Q(w) = (1/pi) Integral F^2 P / (1 + P) dr,

and whose crossover frequency is where the two asymptotes meet, w_c = sqrt(c_inf / Q(0)) (in
1/tau0; close to omega_0 = 1/tau0 when P << 1). Times are in tau0, forces in one-grain forces.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._result import Solution
from ._pdf import TAIL_LEVEL, force_radius

__all__ = [
    "Spectrum",
    "fixed_pulse_spectrum",
    "one_sided_from_paper",
    "paper_from_one_sided",
    "spectrum",
    "spectrum_limits",
    "telegraph_spectrum",
]

PULSES = ("exponential", "fixed")


def telegraph_spectrum(omega: Any, F: Any, P: Any) -> np.ndarray:
    """Q_r(w) of one telegraph layer (height F, off-rate P, on-time mean tau0 = 1), paper norm.

    Broadcasts ``omega`` against ``F`` and ``P``.
    """
    omega, F, P = (np.asarray(x, dtype=float) for x in (omega, F, P))
    g = 1.0 + P  # 1/T
    return F**2 * P / (np.pi * g * (omega**2 + g**2))


def fixed_pulse_spectrum(omega: Any, F: Any, P: Any) -> np.ndarray:
    """Q_r(w) for rectangular pulses of fixed length tau0 = 1 and exponential gaps of rate P.

    The pulse starts form a renewal process with intervals tau0 + Exp(P), characteristic function
    phi(w) = exp(i w) P / (P - i w) and rate nu = P / (1 + P). A pulse train on a renewal process
    has S(w) = F^2 |H(w)|^2 nu Re[(1 + phi)/(1 - phi)] with |H|^2 = 4 sin^2(w/2)/w^2 (the
    rectangle); the real part works out to w^2 / (4 P^2 sin^2(w/2) + 2 P w sin w + w^2), so

        Q_r(w) = S/(2 pi) = (2 F^2 nu / pi) sin^2(w/2) / (4 P^2 sin^2(w/2) + 2 P w sin w + w^2).

    Limits: Q_r(0) = F^2 P / (2 pi (1 + P)^3), half the Lorentzian's; w^2 Q_r oscillates about
    the Lorentzian's c = F^2 nu / pi and Q_r vanishes at w = 2 pi k (k >= 1). Paper normalisation.
    """
    omega, F, P = (np.asarray(x, dtype=float) for x in (omega, F, P))
    nu = P / (1.0 + P)
    small = np.abs(omega) < 1e-4
    # w -> 0: numerator and denominator both vanish like w^2; use the limit 1/(4 (1+P)^2) there.
    w = np.where(small, 1.0, omega)
    s2 = np.sin(0.5 * w) ** 2
    ratio = s2 / (4.0 * P**2 * s2 + 2.0 * P * w * np.sin(w) + w**2)
    ratio = np.where(small, 0.25 / (1.0 + P) ** 2, ratio)
    return 2.0 * F**2 * nu / np.pi * ratio


LAYER_SPECTRA = {"exponential": telegraph_spectrum, "fixed": fixed_pulse_spectrum}


def one_sided_from_paper(Q: Any) -> np.ndarray:
    """G(f) = 4 pi Q(2 pi f): the one-sided PSD in ordinary frequency (per 1/tau0), from Q(w)."""
    return 4.0 * np.pi * np.asarray(Q, dtype=float)


def paper_from_one_sided(G: Any) -> np.ndarray:
    """Q(w = 2 pi f) = G(f) / (4 pi): the paper's two-sided angular Q from a one-sided PSD G."""
    return np.asarray(G, dtype=float) / (4.0 * np.pi)


@dataclass(frozen=True)
class Spectrum:
    """Q(w) of a solved profile on a frequency grid, and its limits (paper normalisation)."""

    omega: np.ndarray
    Q: np.ndarray
    Q0: float
    c_inf: float
    variance: float
    """Integral_0^inf F^2 p (1 - p) dr = Integral_{-inf}^{inf} Q dw, the variance of the signal."""

    @property
    def crossover(self) -> float:
        """w_c = sqrt(c_inf / Q0), where Q0 and c_inf / w^2 meet (1/tau0)."""
        return float(np.sqrt(self.c_inf / self.Q0))

    def summary(self) -> dict[str, float]:
        return {"Q0": self.Q0, "c_inf": self.c_inf, "omega_c": self.crossover,
                "variance": self.variance}


def _r_end(sol: Solution) -> float:
    return force_radius(sol, TAIL_LEVEL)


def spectrum_limits(sol: Solution, dimension: float) -> tuple[float, float, float]:
    """(Q0, c_inf, variance) of Q(w) = Integral Q_r dr as integrals over r (``quad``)."""
    from scipy.integrate import quad

    r_end = _r_end(sol)
    dm1 = dimension - 1.0
    pts = [0.25 * r_end, 0.5 * r_end]

    def integral(power: int) -> float:
        def f(r: float) -> float:
            P = float(sol.rate(np.asarray(r)))
            return r ** (2.0 * dm1) * P / (1.0 + P) ** power

        return float(quad(f, 0.0, r_end, epsabs=0.0, epsrel=1e-13, limit=400, points=pts)[0])

    return integral(3) / np.pi, integral(1) / np.pi, integral(2)


def default_omega(sol: Solution, n: int = 401) -> np.ndarray:
    """A log grid from 1e-4 to 1e4 (1 + max P) (1/tau0): both asymptotes reached to < 1e-6."""
    P = sol.P[np.isfinite(sol.P)]
    top = 1.0 + (float(np.max(P)) if P.size else 0.0)
    return np.geomspace(1e-4, 1e4 * top, n)


def spectrum(sol: Solution, dimension: float, omega: Any = None) -> Spectrum:
    """Q(w) = Integral_0^inf Q_r(w) dr (paper eq. 5) on ``omega`` (default :func:`default_omega`).

    The integral over r runs on [0, r_end], r_end where V = 1e-17 (the neglected tail carries
    less than that fraction of the fractures), with ``scipy.integrate.quad_vec`` (adaptive
    Gauss-Kronrod, vector-valued: one adaptive mesh for all frequencies). The integrand is scaled
    by (1 + w^2) so that every frequency is integrated to the same relative accuracy.
    """
    from scipy.integrate import quad_vec

    omega = default_omega(sol) if omega is None else np.asarray(omega, dtype=float)
    r_end = _r_end(sol)
    dm1 = dimension - 1.0
    scale = 1.0 + omega**2

    def f(r: float) -> np.ndarray:
        P = float(sol.rate(np.asarray(r)))
        return telegraph_spectrum(omega, r**dm1, P) * scale

    Q, _ = quad_vec(f, 0.0, r_end, epsabs=0.0, epsrel=1e-12, norm="max", limit=2000,
                    points=[0.25 * r_end, 0.5 * r_end])
    Q0, c_inf, var = spectrum_limits(sol, dimension)
    return Spectrum(omega=omega, Q=np.asarray(Q) / scale, Q0=Q0, c_inf=c_inf, variance=var)
