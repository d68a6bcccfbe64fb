"""A stochastic wall-force signal: independent two-state pulse trains, one per grain layer.

Layer i (see :mod:`._layers`) is "on" (force F_i) for a time of mean tau0 = 1 and "off" for a time
of mean tau'_i = 1/P_i. With ``pulses='exponential'`` both times are exponential (the random
telegraph signal of the paper, spectrum :func:`telegraph_spectrum`); with ``pulses='fixed'`` the
on time is exactly tau0 (spectrum :func:`fixed_pulse_spectrum`). Each layer starts in its
stationary state (on with probability P_i/(1 + P_i); the residual time of the first state drawn
from the stationary residual law: exponential, or uniform on [0, tau0] for a fixed pulse), so the
signal is stationary from t = 0.

Event-driven and exact: each layer has its own random stream (``numpy.random.Generator`` on
``SeedSequence(seed).spawn``), from which it draws blocks of durations; a cumulative sum gives the
exact switching times. Layers are drawn in the same order whatever the block or chunk size, so the
events depend only on the seed. The sampled signal is the exact bin average
y_k = (1/dt) Integral_{k dt}^{(k+1) dt} F(t) dt: the integral H(t) = Integral_0^t F is piecewise
linear with kinks at the switching times, so it is built from the merged, sorted events of all
layers (cumsum of slope x interval) and read at the sample edges by linear interpolation
(``numpy.interp``, exact for a piecewise-linear function); y = diff(H)/dt.

Memory stays bounded: the signal is produced in chunks of ``chunk`` samples (a multiple of
``nperseg``) that are handed to ``sink`` and then dropped. The spectrum is Welch's estimate: the
per-segment periodograms of each chunk (``scipy.signal.spectrogram``, Hann window, ``nperseg``
samples, no overlap, segment mean removed, PSD scaling: the same estimator as
``scipy.signal.welch``, whose result is their mean) are summed over all chunks and divided by the
number of segments K. With no overlap and chunks made of whole segments this is exactly
``welch(signal, nperseg=nperseg, noverlap=0)`` of the whole signal. The estimate is converted to
the paper's normalisation, Q(w = 2 pi f) = G(f)/(4 pi).

Statistical error: for a Gaussian signal one bin has relative standard error 1/sqrt(K), and a band
of B bins about sqrt(c_w / (K B)) (c_w from the window's bin-to-bin correlation, 1.94 for Hann).
The wall force is not Gaussian: it is a sparse train of large, exponentially distributed peaks,
and the periodogram's fourth-cumulant term (one big peak raises every frequency at once) makes the
scatter of a band several times larger and correlated across bins. So the band errors reported
here are measured: the mean of each band over each segment is accumulated (sum and sum of
squares), and the standard error of the band is the segments' standard deviation / sqrt(K).

Bin averaging multiplies the spectrum by sinc^2(w dt/2) and sampling folds it about the Nyquist
frequency; :func:`sampled_spectrum` applies both to the theory (the layer sum), which is what the
Welch estimate converges to (up to the window's leakage, small once nperseg dt >> tau0).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._interrupt import check as check_interrupt
from ._layers import Layers
from ._spectrum import PULSES, paper_from_one_sided

__all__ = [
    "Simulation",
    "band_edges",
    "check_simulation",
    "default_nperseg",
    "estimate_simulation",
    "sampled_spectrum",
    "sampled_telegraph",
    "simulate",
]

#: Welch segments span about this many tau0 by default (frequency resolution 2 pi / 200).
SEGMENT_TIME = 200.0
#: Samples per chunk (about 8 MB of float64): the memory bound.
CHUNK_SAMPLES = 1 << 20
#: Samples kept from the start of the signal for charts.
HEAD_SAMPLES = 1 << 13
#: Images summed on each side in :func:`sampled_spectrum` (the error falls like ALIASES^-3).
ALIASES = 64
#: Working memory of :func:`simulate` per sample of a chunk and per switch event in it (bytes;
#: tracemalloc peaks measured 40-72 B per sample once the events' 48 B are counted).
BYTES_PER_SAMPLE, BYTES_PER_EVENT = 64, 48
#: Its cost per sample and per switch event (seconds; measured 50-100 ns and 0.6-1.2 us on one
#: core of the development machine, rounded up): the time estimate before a run starts.
SECONDS_PER_SAMPLE, SECONDS_PER_EVENT = 1e-7, 1e-6


def band_edges(nfreq: int, n_bands: int = 12, first: int = 3) -> np.ndarray:
    """Log-spaced bands of bins [lo, hi) from bin ``first`` (past the mean-removal dip) on."""
    edges = np.unique(np.round(np.geomspace(first, nfreq, n_bands + 1)).astype(int))
    return np.column_stack([edges[:-1], edges[1:]])


def default_nperseg(dt: float) -> int:
    """The power of two nearest above SEGMENT_TIME / dt."""
    return 1 << int(np.ceil(np.log2(SEGMENT_TIME / dt)))


def sampled_telegraph(lay: Layers, omega: Any, dt: float) -> np.ndarray:
    """The exact spectrum of the bin-averaged, sampled telegraph sum (paper normalisation).

    A layer's covariance C(t) = s2 exp(-|t|/T) (s2 = F^2 nu (1 - nu), 1/T = 1 + P) gives bin
    averages with covariance c_0 = s2 2 (a - 1 + e^-a)/a^2 and c_k = s2 (1 - e^-a)^2 e^-(k-1)a / a^2
    (k >= 1, a = dt/T); its transform (dt/2 pi) sum_k c_k exp(-i k w dt) sums in closed form:

        Q_s(w) = dt/(2 pi) [c_0 + 2 c_1 ((1 - rho) - 2 sin^2(theta/2))
                                    / ((1 - rho)^2 + 4 rho sin^2(theta/2))],

    rho = e^-a, theta = w dt: all images and the bin average at once, with no truncation.
    """
    omega = np.asarray(omega, dtype=float)
    flat = omega.ravel()
    out = np.empty_like(flat)
    nu = lay.nu
    s2 = lay.F**2 * nu * (1.0 - nu)
    a = dt * (1.0 + lay.P)
    one_m_rho = -np.expm1(-a)
    rho = 1.0 - one_m_rho
    c0 = s2 * 2.0 * (a + np.expm1(-a)) / a**2
    c1 = s2 * one_m_rho**2 / a**2
    step = max(1, (1 << 22) // lay.n)
    for i in range(0, flat.size, step):
        s = np.sin(0.5 * flat[i:i + step, None] * dt) ** 2
        q = c0 + 2.0 * c1 * (one_m_rho - 2.0 * s) / (one_m_rho**2 + 4.0 * rho * s)
        out[i:i + step] = dt / (2.0 * np.pi) * q.sum(axis=-1)
    return out.reshape(omega.shape)


def sampled_spectrum(lay: Layers, omega: Any, dt: float, pulses: str = "exponential",
                     aliases: int | None = None) -> np.ndarray:
    """The layer-sum spectrum of the bin-averaged, sampled signal (paper normalisation).

    Exponential pulses with ``aliases=None``: the closed form :func:`sampled_telegraph`.
    Otherwise (and always for fixed pulses) the image sum, ``aliases`` (default 64) a side:

        Q_s(w) = sum_{|m| <= aliases} Q_sum(w + m w_s) sinc^2((w + m w_s) dt/2),  w_s = 2 pi/dt.
    """
    if pulses == "exponential" and aliases is None:
        return sampled_telegraph(lay, omega, dt)
    aliases = ALIASES if aliases is None else aliases
    omega = np.asarray(omega, dtype=float)
    ws = 2.0 * np.pi / dt
    shifted = omega[..., None] + ws * np.arange(-aliases, aliases + 1)
    return np.sum(lay.spectrum(shifted, pulses) * np.sinc(shifted * dt / (2.0 * np.pi)) ** 2,
                  axis=-1)


@dataclass
class _Layer:
    """One layer's random stream and the switching times it has drawn but not yet used."""

    rng: np.random.Generator
    F: float
    P: float
    fixed: bool
    on: bool = False
    next_on: bool = True
    """State of the next interval to be drawn: whole cycles are drawn, so it never changes."""
    times: np.ndarray = field(default_factory=lambda: np.empty(0))
    horizon: float = 0.0

    def start(self) -> None:
        # Stationary start: always two draws (state, residual), whatever the pulse shape.
        u = self.rng.random()
        p_on = self.P / (1.0 + self.P)
        self.on = bool(u < p_on)
        if self.on and self.fixed:
            first = self.rng.random()
        else:
            first = self.rng.standard_exponential() * (1.0 if self.on else 1.0 / self.P)
        self.next_on = not self.on
        self.times = np.array([first])
        self.horizon = first

    def extend(self, until: float) -> None:
        """Draw whole (next state, state after) cycles until a switch lies beyond ``until``."""
        blocks = [self.times]
        nu = self.P / (1.0 + self.P)
        first_on = self.next_on
        while self.horizon <= until:
            m = int(np.ceil(1.1 * nu * (until - self.horizon))) + 8
            if self.fixed:
                off = self.rng.standard_exponential(m) / self.P
                on = np.ones(m)
            else:
                d = self.rng.standard_exponential((m, 2))
                # Each cycle's first draw goes to its first interval.
                first, second = d[:, 0], d[:, 1]
                on, off = (first, second / self.P) if first_on else (second, first / self.P)
            pair = np.column_stack([on, off] if first_on else [off, on]).ravel()
            t = self.horizon + np.cumsum(pair)
            blocks.append(t)
            self.horizon = float(t[-1])
        self.times = np.concatenate(blocks)

    def take(self, t1: float) -> tuple[np.ndarray, bool, int]:
        """Switches before ``t1``: (times, state before them, pulse starts among them)."""
        self.extend(t1)
        k = int(np.searchsorted(self.times, t1))
        times, state = self.times[:k], self.on
        starts = (k + (0 if state else 1)) // 2  # switches off->on
        self.times = self.times[k:]
        if k % 2:
            self.on = not self.on
        return times, state, starts


@dataclass(frozen=True)
class Simulation:
    """The outcome of :func:`simulate`: Welch spectrum, peak counts, mean signal, cost."""

    layers: Layers
    pulses: str
    duration: float
    dt: float
    seed: int
    nperseg: int
    n_samples: int
    n_segments: int
    omega: np.ndarray
    """Welch frequencies as angular frequencies w = 2 pi f (1/tau0)."""
    Q_sim: np.ndarray
    """The Welch estimate in the paper's normalisation, Q(w) = G(f) / (4 pi)."""
    bands: np.ndarray
    """(n_bands, 2) bin ranges [lo, hi) of the log-spaced frequency bands (see ``band_edges``)."""
    band_Q: np.ndarray
    """Mean of Q_sim over each band."""
    band_se: np.ndarray
    """Standard error of ``band_Q``, measured from the scatter of the K segments."""
    counts: np.ndarray
    """Pulses (peaks) of each layer that started in [0, duration)."""
    mean_signal: float
    """Time average of the sampled signal over [0, n_samples dt) (one-grain forces)."""
    wall_time_s: float
    head: np.ndarray
    """The first samples of the signal (up to HEAD_SAMPLES), for charts."""
    signal: np.ndarray | None = None

    @property
    def expected_mean(self) -> float:
        """sum_i F_i tau0 / (tau0 + tau'_i): the mean the time average estimates."""
        return self.layers.mean_signal

    @property
    def mean_se(self) -> float:
        """Standard error of the time average, sqrt(2 pi Q_sum(0) / duration) (long runs)."""
        Q0 = float(self.layers.spectrum(np.array(0.0), self.pulses))
        return float(np.sqrt(2.0 * np.pi * Q0 / (self.n_samples * self.dt)))

    def summary(self) -> dict[str, Any]:
        chi2, p, dof = self.peak_test()
        return {
            "duration": self.duration, "dt": self.dt, "seed": self.seed, "pulses": self.pulses,
            "layers": self.layers.n, "n_samples": self.n_samples, "nperseg": self.nperseg,
            "n_segments": self.n_segments, "rel_se_per_bin_gaussian": self.relative_error,
            "mean_signal": self.mean_signal, "expected_mean": self.expected_mean,
            "mean_se": self.mean_se, "peaks": int(self.counts.sum()),
            "peak_chi2": chi2, "peak_chi2_dof": dof, "peak_chi2_pvalue": p,
            "bands": self.band_table(), "wall_time_s": self.wall_time_s,
            "throughput_tau0_per_s": self.n_samples * self.dt / self.wall_time_s,
        }

    def theory(self, pulses: str | None = None) -> np.ndarray:
        """The sampled layer-sum spectrum at ``omega`` (:func:`sampled_spectrum`)."""
        return sampled_spectrum(self.layers, self.omega, self.dt, pulses or self.pulses)

    @property
    def relative_error(self) -> float:
        """Relative standard error of one Welch bin for a Gaussian signal, 1/sqrt(K)."""
        return float(1.0 / np.sqrt(self.n_segments))

    def band_theory(self, pulses: str | None = None) -> np.ndarray:
        """The sampled theory averaged over each band, as ``band_Q``."""
        th = self.theory(pulses)
        return np.array([th[lo:hi].mean() for lo, hi in self.bands])

    def band_table(self) -> list[dict[str, float]]:
        """Per band: its frequency range, Q_sim, the theory, the measured and Gaussian errors."""
        th = self.band_theory()
        rows = []
        for (lo, hi), q, se, t in zip(self.bands, self.band_Q, self.band_se, th, strict=True):
            rows.append({"omega_lo": float(self.omega[lo]), "omega_hi": float(self.omega[hi - 1]),
                         "bins": int(hi - lo), "Q_sim": float(q), "Q_theory": float(t),
                         "rel_diff": float(q / t - 1.0), "rel_se": float(se / q),
                         "rel_se_gaussian": float(np.sqrt(1.0 / (self.n_segments * (hi - lo))))})
        return rows

    def peak_test(self, min_expected: float = 5.0) -> tuple[float, float, int]:
        """Chi-square test of the peak counts against the layer pmf: (statistic, p-value, dof).

        Layers are merged from the outside in until every class expects >= ``min_expected``
        peaks (the usual validity condition of the chi-square approximation).
        """
        from scipy.stats import chisquare

        total = int(self.counts.sum())
        expected = total * self.layers.pmf
        obs, exp, acc_o, acc_e = [], [], 0.0, 0.0
        for o, e in zip(self.counts[::-1], expected[::-1], strict=True):
            acc_o, acc_e = acc_o + o, acc_e + e
            if acc_e >= min_expected:
                obs.append(acc_o)
                exp.append(acc_e)
                acc_o = acc_e = 0.0
        if acc_e > 0.0 and exp:
            obs[-1] += acc_o
            exp[-1] += acc_e
        obs_a, exp_a = np.array(obs), np.array(exp)
        exp_a *= obs_a.sum() / exp_a.sum()
        res = chisquare(obs_a, exp_a)
        return float(res.statistic), float(res.pvalue), obs_a.size - 1


def check_simulation(lay: Layers, duration: float, dt: float, pulses: str,
                     nperseg: int | None = None, chunk: int | None = None) -> tuple[int, int, int]:
    """Validate :func:`simulate`'s arguments: (n_samples, nperseg, chunk), or a named ValueError."""
    if pulses not in PULSES:
        raise ValueError(f"pulses = {pulses!r}: expected one of {', '.join(PULSES)}")
    if not (np.isfinite(duration) and duration > 0.0):
        raise ValueError(f"duration = {duration!r}: expected a positive number of tau0")
    if not (np.isfinite(dt) and 0.0 < dt < duration):
        raise ValueError(f"dt = {dt!r}: expected 0 < dt < duration = {duration!r}")
    if not np.all((lay.P > 0.0) & np.isfinite(lay.P)):
        raise ValueError("every layer needs a positive, finite rate P_i")
    n_samples = int(np.floor(duration / dt + 1e-9))
    if nperseg is None and not 8 <= default_nperseg(dt) <= n_samples:
        # No nperseg given: say where the default comes from and which knob moves it.
        fix = ("a smaller dt" if default_nperseg(dt) < 8 else
               f"a duration of at least {default_nperseg(dt) * dt:g} tau0")
        raise ValueError(f"duration = {duration:g}, dt = {dt:g}: the default Welch segment "
                         f"(the power of two of samples above {SEGMENT_TIME:g} tau0 / dt) is "
                         f"{default_nperseg(dt)} samples, expected 8 <= nperseg <= duration / "
                         f"dt = {n_samples}; use {fix}, or an explicit nperseg")
    nperseg = default_nperseg(dt) if nperseg is None else int(nperseg)
    if not 8 <= nperseg <= n_samples:
        raise ValueError(f"nperseg = {nperseg}: expected 8 <= nperseg <= duration / dt = "
                         f"{n_samples} samples; use a longer duration or a smaller nperseg")
    chunk = nperseg * max(1, CHUNK_SAMPLES // nperseg) if chunk is None else int(chunk)
    if chunk < nperseg or chunk % nperseg:
        raise ValueError(f"chunk = {chunk}: expected a multiple of nperseg = {nperseg}")

    return n_samples, nperseg, chunk


@dataclass(frozen=True)
class SimulationCost:
    """What :func:`simulate` will need, estimated from the sizes before it starts."""

    n_samples: int
    events: float
    """Expected switch events: duration * sum_i 2 nu_i, nu_i = P_i / (1 + P_i) cycles per tau0."""
    memory_bytes: float
    """Peak working memory: one chunk of samples and its events."""
    seconds: float
    signal_bytes: float
    """Size of signal.npz (8 bytes a sample)."""


def estimate_simulation(lay: Layers, duration: float, dt: float, pulses: str,
                        nperseg: int | None = None, chunk: int | None = None) -> SimulationCost:
    """The memory, time and signal size of :func:`simulate` with these arguments (validated as
    there): memory = chunk (BYTES_PER_SAMPLE + BYTES_PER_EVENT dt sum 2 nu_i), time =
    n_samples SECONDS_PER_SAMPLE + events SECONDS_PER_EVENT."""
    n_samples, _, chunk = check_simulation(lay, duration, dt, pulses, nperseg, chunk)
    rate = float(np.sum(2.0 * lay.P / (1.0 + lay.P)))
    chunk = min(chunk, n_samples)
    return SimulationCost(
        n_samples=n_samples,
        events=duration * rate,
        memory_bytes=chunk * (BYTES_PER_SAMPLE + BYTES_PER_EVENT * dt * rate),
        seconds=n_samples * SECONDS_PER_SAMPLE + duration * rate * SECONDS_PER_EVENT,
        signal_bytes=8.0 * n_samples,
    )


def simulate(
    lay: Layers,
    duration: float,
    *,
    dt: float = 0.05,
    seed: int = 0,
    pulses: str = "exponential",
    nperseg: int | None = None,
    chunk: int | None = None,
    sink: Callable[[np.ndarray], None] | None = None,
    keep_signal: bool = False,
    progress: bool = False,
) -> Simulation:
    """Simulate the summed pulse trains of ``lay`` over [0, duration) (tau0), sampled every ``dt``.

    ``sink(y)`` receives each chunk of the sampled signal in order (e.g. to stream it to disk);
    ``keep_signal`` also returns the whole signal (small runs only). ``progress`` shows a tqdm bar.
    Raises ``ValueError`` on invalid arguments (named).
    """
    from scipy.signal import spectrogram

    n_samples, nperseg, chunk = check_simulation(lay, duration, dt, pulses, nperseg, chunk)
    started = time.perf_counter()
    streams = [np.random.Generator(np.random.PCG64(s))
               for s in np.random.SeedSequence(seed).spawn(lay.n)]
    state = [_Layer(rng, float(F), float(P), pulses == "fixed")
             for rng, F, P in zip(streams, lay.F, lay.P, strict=True)]
    for layer in state:
        layer.start()

    counts = np.zeros(lay.n, dtype=np.int64)
    # Bins 0 .. ceil(nperseg/2) - 1: scipy does not double the Nyquist bin of an even
    # segment (it has no negative twin), so it is left out rather than mixed in.
    nfreq = (nperseg + 1) // 2
    bands = band_edges(nfreq)
    G_sum = np.zeros(nfreq)
    b_sum, b_sq = np.zeros(len(bands)), np.zeros(len(bands))
    n_segments, total = 0, 0.0
    kept: list[np.ndarray] = []
    head = np.empty(0)
    bounds = [*range(0, n_samples, chunk), n_samples]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round(n_samples * dt), unit="tau0", unit_scale=True, desc="simulate")
    try:
        for k0, k1 in itertools.pairwise(bounds):
            check_interrupt()
            y = _chunk(state, counts, k0, k1, dt)
            total += float(y.sum())
            usable = (y.size // nperseg) * nperseg
            if usable:
                f, _, G = spectrogram(y[:usable], fs=1.0 / dt, window="hann", nperseg=nperseg,
                                      noverlap=0, detrend="constant", scaling="density",
                                      mode="psd")
                f, G = f[:nfreq], G[:nfreq]
                G_sum += G.sum(axis=1)
                per_band = np.stack([G[lo:hi].mean(axis=0) for lo, hi in bands])
                b_sum += per_band.sum(axis=1)
                b_sq += (per_band**2).sum(axis=1)
                n_segments += G.shape[1]
            if head.size < HEAD_SAMPLES:
                head = np.concatenate([head, y[:HEAD_SAMPLES - head.size]])
            if sink is not None:
                sink(y)
            if keep_signal:
                kept.append(y)
            if bar is not None:
                bar.update(round(k1 * dt) - round(k0 * dt))
    finally:
        if bar is not None:
            bar.close()
    K = n_segments
    band_mean = b_sum / K
    band_var = np.maximum(b_sq / K - band_mean**2, 0.0) * K / max(K - 1, 1)
    return Simulation(
        layers=lay, pulses=pulses, duration=float(duration), dt=float(dt), seed=int(seed),
        nperseg=nperseg, n_samples=n_samples, n_segments=K,
        omega=2.0 * np.pi * f, Q_sim=paper_from_one_sided(G_sum / K), bands=bands,
        band_Q=paper_from_one_sided(band_mean),
        band_se=paper_from_one_sided(np.sqrt(band_var / K)), counts=counts,
        mean_signal=total / n_samples, wall_time_s=time.perf_counter() - started, head=head,
        signal=np.concatenate(kept) if keep_signal else None,
    )


def _chunk(state: list[_Layer], counts: np.ndarray, k0: int, k1: int, dt: float) -> np.ndarray:
    """Samples k0 <= k < k1 of the bin-averaged signal; adds the pulses started to ``counts``."""
    t0, t1 = k0 * dt, k1 * dt
    times, deltas = [], []
    h0 = 0.0
    for i, layer in enumerate(state):
        t, on, starts = layer.take(t1)
        counts[i] += starts
        h0 += layer.F if on else 0.0
        times.append(t)
        signs = np.ones(t.size)
        signs[0 if on else 1::2] = -1.0  # the first switch of an on layer turns it off
        deltas.append(layer.F * signs)
    # Local time (from t0) keeps the interpolation accurate late in long runs.
    t_all = np.concatenate(times) - t0
    order = np.argsort(t_all, kind="stable")
    t_all, d_all = t_all[order], np.concatenate(deltas)[order]
    nodes = np.concatenate([[0.0], t_all, [t1 - t0]])
    slopes = h0 + np.concatenate([[0.0], np.cumsum(d_all)])
    H = np.concatenate([[0.0], np.cumsum(slopes * np.diff(nodes))])
    edges = np.arange(k1 - k0 + 1) * dt
    return np.diff(np.interp(edges, nodes, H)) / dt
