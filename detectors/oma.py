"""Operational modal analysis: covariance-driven stochastic subspace identification (SSI-cov).

Output-only identification that assumes nothing about the input spectrum beyond it being
the output of *some* linear system driven by white noise: a coloured road input, a base
excitation through the rim (whose transmissibility has a numerator a single-mode spectral fit
does not expect) or a band-pass filter only add poles of their own, which the stabilisation
check and the damping limit separate from the structural modes. Close modes come out as
separate pole pairs.

The algorithm (Peeters & De Roeck 1999; Brincker & Ventura, *Introduction to Operational Modal
Analysis*, 2015, ch. 9; the same steps as pyOMA2's ``SSIcov``):

1. output covariances R_k = E[y(t+k) y(t)ᵀ], k = 0 … 2i − 1 (``output_covariances``);
2. block Hankel H_ab = R_(a+b+1), a, b = 0 … i − 1 (i block rows), H = O Γ with the observability
   matrix O = [C; CA; …] and Γ = [G, AG, …];
3. SVD H = U S Vᵀ; for each model order n: O_n = U_n S_n^½, A_n from the shift structure of O_n
   (least squares, all orders from one QR of the largest O), C_n its first block row, G_n the first
   block column of S_n^½ V_nᵀ;
4. poles λ = ln(μ) f_s of the eigenvalues μ of A_n: f = |λ| / 2π, ζ = −Re λ / |λ|; mode shape
   φ = C ψ and modal amplitude |φ| ‖ψ⁻¹ G‖ (its share of the covariance sequence);
5. stabilisation: a pole of order n is stable when order n − 2 has one within ``tol_frequency``
   in f, ``tol_damping`` in ζ (relative), ``tol_amplitude`` in modal amplitude and, with more than
   one channel, MAC ≥ 1 − ``tol_mac``;
6. the stable poles are grouped by frequency (a gap of more than ``cluster_relative`` and more than
   ``cluster_bandwidths`` half-power bandwidths starts a new group); a group holding stable poles of at
   least ``min_stable_fraction`` of the orders is a mode, its f and ζ the medians of its poles.

``prepare`` band-passes and decimates a record around a frequency of interest so that only a few
modes need modelling (zero-phase Butterworth, so the structural poles are untouched).
``identify_segments`` runs SSI-cov on consecutive segments of quiet data and gives every mode found
in most segments with the mean and standard error of its segment estimates: an honest uncertainty
from the scatter, not from one fit's covariance.

Pure functions of numpy arrays (numpy and scipy only, no I/O).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import fft as sfft


@dataclass(frozen=True)
class OrderPoles:
    """The poles (positive frequency) of one model order, as arrays over the poles."""

    order: int
    frequency_hz: np.ndarray
    damping_ratio: np.ndarray
    amplitude: np.ndarray
    shapes: np.ndarray  # (channels, poles), unit-norm mode shapes

    @property
    def size(self) -> int:
        return int(self.frequency_hz.size)


@dataclass(frozen=True)
class StablePoles:
    """The stable poles of all orders (concatenated arrays)."""

    order: np.ndarray
    frequency_hz: np.ndarray
    damping_ratio: np.ndarray
    amplitude: np.ndarray


@dataclass(frozen=True)
class Mode:
    """A mode of one record: medians over its stable poles."""

    frequency_hz: float
    damping_ratio: float
    amplitude: float
    stable_poles: int


@dataclass(frozen=True)
class ModeStatistics:
    """A mode found in several segments: mean and standard error of the segment estimates."""

    frequency_hz: float
    frequency_std_hz: float  # standard error of the mean (segment spread / √n)
    damping_ratio: float
    damping_ratio_std: float
    segments: int  # segment estimates averaged
    rejected: int  # segment estimates of the mode left out as outliers
    amplitude: float  # mean modal amplitude

    def as_dict(self) -> dict[str, float | int]:
        return {"frequency_hz": self.frequency_hz, "frequency_std_hz": self.frequency_std_hz,
                "damping_ratio": self.damping_ratio, "damping_ratio_std": self.damping_ratio_std,
                "segment_estimates": self.segments}


@dataclass(frozen=True)
class SSIParameters:
    """Settings of SSI-cov and of its stabilisation check.

    ``lag_periods`` sets the block rows: i = ⌈lag_periods × f_s / f_centre⌉ (at least ``min_block_rows``),
    so the Hankel spans the same number of periods of the mode whatever the sample rate.
    """

    lag_periods: float = 8.0
    min_block_rows: int = 8
    orders: tuple[int, ...] = tuple(range(4, 22, 2))
    max_damping: float = 0.1
    min_damping: float = 1e-4
    tol_frequency: float = 0.01
    tol_damping: float = 0.2
    tol_amplitude: float = 0.3
    tol_mac: float = 0.02
    cluster_relative: float = 0.005
    cluster_bandwidths: float = 0.5
    cluster_damping_relative: float = 0.3
    min_stable_fraction: float = 0.3


def output_covariances(y: np.ndarray, max_lag: int) -> np.ndarray:
    """Unbiased output covariances R_k (k = 0 … max_lag), shape (max_lag + 1, channels, channels).

    ``y``: (channels, samples) or (samples,), mean removed here; a stack (records, channels, samples) gives
    (records, max_lag + 1, channels, channels).
    """
    y = np.asarray(y, dtype=float)
    stacked = y.ndim == 3
    y = y if stacked else np.atleast_2d(y)[None]
    y = y - y.mean(axis=-1, keepdims=True)
    n = y.shape[-1]
    if n <= max_lag + 1:
        raise ValueError(f"{n} samples cannot give covariances up to lag {max_lag}")
    size = sfft.next_fast_len(n + max_lag + 1, real=True)
    spectra = sfft.rfft(y, size, axis=-1)
    # R_k[a, b] = Σ_t y_a(t + k) y_b(t): the cross-correlation of every pair at once
    cross = sfft.irfft(spectra[:, :, None, :] * np.conj(spectra[:, None, :, :]), size, axis=-1)[..., :max_lag + 1]
    result = np.moveaxis(cross, -1, 1) / (n - np.arange(max_lag + 1))[:, None, None]
    return result if stacked else result[0]


def block_hankel(covariances: np.ndarray, block_rows: int) -> np.ndarray:
    """H_ab = R_(a+b+1), a, b = 0 … block_rows − 1; needs covariances up to lag 2 block_rows − 1."""
    channels = covariances.shape[1]
    if covariances.shape[0] < 2 * block_rows:
        raise ValueError(f"{block_rows} block rows need covariances up to lag {2 * block_rows - 1}")
    if channels == 1:
        r = covariances[1:2 * block_rows, 0, 0]
        return r[np.arange(block_rows)[:, None] + np.arange(block_rows)[None, :]]
    h = np.empty((block_rows * channels, block_rows * channels))
    for a in range(block_rows):
        for b in range(block_rows):
            h[a * channels:(a + 1) * channels, b * channels:(b + 1) * channels] = covariances[a + b + 1]
    return h


def ssi_poles(hankel: np.ndarray, channels: int, sample_rate_hz: float, orders: Sequence[int],
              band_hz: tuple[float, float] | None = None, max_damping: float = 1.0,
              amplitudes: bool = True) -> list[OrderPoles]:
    """The poles (positive frequency only) of each model order, from one SVD and one QR.

    With ``band_hz`` only poles within 2 % of the band and damped less than ``max_damping`` are kept. Without
    ``amplitudes`` only the eigenvalues are computed (about a third cheaper): amplitudes are NaN, shapes 1.
    """
    return ssi_poles_batch(hankel[None], channels, sample_rate_hz, orders, band_hz, max_damping, amplitudes)[0]


def ssi_poles_batch(hankels: np.ndarray, channels: int, sample_rate_hz: float, orders: Sequence[int],
                    band_hz: tuple[float, float] | None = None, max_damping: float = 1.0,
                    amplitudes: bool = True) -> list[list[OrderPoles]]:
    """``ssi_poles`` of a stack of Hankel matrices (records, rows, rows): one batched LAPACK call per step
    (SVD, QR, and per order solve and eig), the same result as one call per matrix."""
    u, s, vt = np.linalg.svd(hankels)  # LAPACK gesdd
    ranks = np.sum(s > s[:, :1] * 1e-12, axis=1)
    max_order = min(max(orders), int(ranks.min()), hankels.shape[1] - channels)
    root = np.sqrt(s[:, :max_order])
    observability = u[:, :, :max_order] * root[:, None, :]
    controllability = root[:, :, None] * vt[:, :max_order, :channels]
    q, r = np.linalg.qr(observability[:, :-channels])
    shifted = np.swapaxes(q, 1, 2) @ observability[:, channels:]
    w_low, w_high = (0.0, math.inf) if band_hz is None else \
        (0.98 * 2 * math.pi * band_hz[0], 1.02 * 2 * math.pi * band_hz[1])

    def poles_of(order: int, k: slice) -> list[OrderPoles]:
        try:
            a = np.linalg.solve(r[k, :order, :order], shifted[k, :order, :order])
            if amplitudes:
                mu, psi = np.linalg.eig(a)
                psi_inv = np.linalg.inv(psi)
            else:
                mu = np.linalg.eigvals(a)
        except np.linalg.LinAlgError:
            if k.stop - k.start > 1:  # one singular record spoils the batch: each on its own
                return [p for j in range(k.start, k.stop) for p in poles_of(order, slice(j, j + 1))]
            return [OrderPoles(order, np.empty(0), np.empty(0), np.empty(0), np.empty((channels, 0)))]
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.log(mu) * sample_rate_hz
        magnitude = np.abs(lam)
        wanted = (mu.imag > 0) & (-lam.real < max_damping * magnitude) & (magnitude >= w_low) & \
            (magnitude <= w_high)
        if not amplitudes:
            out = []
            for j in range(mu.shape[0]):
                m = magnitude[j, wanted[j]]
                out.append(OrderPoles(order, m / (2 * math.pi), -lam[j, wanted[j]].real / m, np.full(m.size, np.nan),
                                      np.ones((channels, m.size))))
            return out
        # φ = C ψ and the modal amplitude |φ| ‖ψ⁻¹ G‖ of every pole, then the wanted ones of each record
        shapes = observability[k, :channels, :order] @ psi  # (records, channels, poles)
        norms = np.linalg.norm(shapes, axis=1)
        gains = np.linalg.norm(psi_inv @ controllability[k, :order], axis=2)
        out = []
        for j in range(mu.shape[0]):
            keep = wanted[j]
            n = norms[j, keep]
            out.append(OrderPoles(order, magnitude[j, keep] / (2 * math.pi), -lam[j, keep].real / magnitude[j, keep],
                                  n * gains[j, keep], shapes[j][:, keep] / np.where(n > 0, n, 1.0)))
        return out

    records = hankels.shape[0]
    result: list[list[OrderPoles]] = [[] for _ in range(records)]
    for order in orders:
        if order > max_order:
            break
        for k, poles in enumerate(poles_of(order, slice(0, records))):
            result[k].append(poles)
    return result


def stabilise(poles_by_order: list[OrderPoles], params: SSIParameters) -> StablePoles:
    """The stable poles: those close to a pole of the previous order in f, ζ, amplitude (where computed) and,
    with more than one channel, MAC; all pairs of consecutive orders compared in one set of array operations."""
    sizes = [p.size for p in poles_by_order]
    if not sum(sizes):
        return StablePoles(np.empty(0, int), np.empty(0), np.empty(0), np.empty(0))
    level = np.repeat(np.arange(len(poles_by_order)), sizes)
    order = np.repeat([p.order for p in poles_by_order], sizes)
    f = np.concatenate([p.frequency_hz for p in poles_by_order])
    z = np.concatenate([p.damping_ratio for p in poles_by_order])
    amp = np.concatenate([p.amplitude for p in poles_by_order])
    # rows: a pole; columns: the poles of the previous order in the list
    close = ((level[:, None] == level[None, :] + 1)
             & (np.abs(f[None, :] - f[:, None]) <= params.tol_frequency * f[:, None])
             & (np.abs(z[None, :] - z[:, None]) <= params.tol_damping * z[:, None]))
    if np.isfinite(amp).all():
        close &= np.abs(amp[None, :] - amp[:, None]) <= params.tol_amplitude * amp[:, None]
    shapes = np.concatenate([p.shapes for p in poles_by_order], axis=1)
    if shapes.shape[0] > 1:  # unit-norm shapes: MAC = |φ_a^H φ_b|²
        close &= np.abs(shapes.conj().T @ shapes) ** 2 >= 1 - params.tol_mac
    stable = close.any(axis=1) & (params.min_damping < z) & (z < params.max_damping)
    return StablePoles(order[stable], f[stable], z[stable], amp[stable])


def _median(values: np.ndarray) -> float:
    """Median of a short array (np.median's overhead dominates at this size)."""
    ordered = sorted(values.tolist())
    middle = len(ordered) // 2
    return ordered[middle] if len(ordered) % 2 else 0.5 * (ordered[middle - 1] + ordered[middle])


def cluster_modes(stable: StablePoles, orders: int, band_hz: tuple[float, float], params: SSIParameters) -> list[Mode]:
    """Group stable poles by frequency; a group with poles of enough orders is a mode (medians)."""
    inside = np.flatnonzero((stable.frequency_hz >= band_hz[0]) & (stable.frequency_hz <= band_hz[1]))
    if not inside.size:
        return []
    inside = inside[np.argsort(stable.frequency_hz[inside], kind="stable")]
    f_all = stable.frequency_hz[inside]
    # a gap of more than cluster_relative (of the upper pole's frequency) and more than cluster_bandwidths
    # half-power bandwidths 2 ζ f (of the less damped neighbour) starts a new group: a mode's poles scatter
    # over a fraction of its bandwidth, resolvable close modes lie bandwidths apart
    z_all = stable.damping_ratio[inside]
    gap_limit = f_all[1:] * np.maximum(params.cluster_relative,
                                       params.cluster_bandwidths * 2 * np.minimum(z_all[1:], z_all[:-1]))
    breaks = np.flatnonzero(np.diff(f_all) > gap_limit) + 1
    modes = []
    need = max(2, math.ceil(params.min_stable_fraction * max(1, orders - 1)))
    for group in np.split(inside, breaks):
        if group.size < need:
            continue
        f, z = stable.frequency_hz[group], stable.damping_ratio[group]
        f_mid, zeta_mid = _median(f), _median(z)
        # a spurious pole can sit within the frequency tolerance of a mode: keep the poles of consistent
        # damping, and of each order the one nearest the group's centre
        core = np.abs(z - zeta_mid) <= params.cluster_damping_relative * zeta_mid
        distance = np.abs(f - f_mid) / f_mid + np.abs(z - zeta_mid) / zeta_mid
        chosen: dict[int, int] = {}
        for k in np.flatnonzero(core):
            order = int(stable.order[group[k]])
            if order not in chosen or distance[k] < distance[chosen[order]]:
                chosen[order] = k
        if len(chosen) < need:
            continue
        pick = np.fromiter(chosen.values(), int)
        modes.append(Mode(_median(f[pick]), _median(z[pick]), _median(stable.amplitude[group][pick]), len(chosen)))
    return modes


def block_rows_for(sample_rate_hz: float, centre_hz: float, params: SSIParameters) -> int:
    return max(params.min_block_rows, math.ceil(params.lag_periods * sample_rate_hz / centre_hz))


def ssi_cov(y: np.ndarray, sample_rate_hz: float, band_hz: tuple[float, float],
            params: SSIParameters | None = None, block_rows: int | None = None) -> list[Mode]:
    """The modes of one record ``y`` ((channels, samples) or (samples,)) within ``band_hz``."""
    params = params or SSIParameters()
    y = np.atleast_2d(np.asarray(y, dtype=float))
    centre = math.sqrt(band_hz[0] * band_hz[1])
    rows = block_rows or block_rows_for(sample_rate_hz, centre, params)
    covariances = output_covariances(y, 2 * rows - 1)
    poles = ssi_poles(block_hankel(covariances, rows), y.shape[0], sample_rate_hz, params.orders, band_hz,
                      params.max_damping, amplitudes=y.shape[0] > 1)
    return cluster_modes(stabilise(poles, params), len(poles), band_hz, params)


def butterworth_bandpass_power(frequencies_hz: np.ndarray, sample_rate_hz: float, low_hz: float, high_hz: float,
                               order: int = 4) -> np.ndarray:
    """|H|² of the digital Butterworth band-pass ``scipy.signal.butter(order, [low, high], "bandpass", fs=…)``.

    In closed form: the bilinear transform's prewarped frequency ν = tan(π f / f_s) mapped onto the low-pass
    prototype, Ω = (ν² − ν_l ν_h) / (ν (ν_h − ν_l)), and |H|² = 1 / (1 + Ω^(2 order)).
    """
    nu = np.tan(np.pi * np.clip(np.asarray(frequencies_hz, dtype=float), 1e-12, None) / sample_rate_hz)
    nu_l, nu_h = math.tan(math.pi * low_hz / sample_rate_hz), math.tan(math.pi * high_hz / sample_rate_hz)
    with np.errstate(over="ignore"):
        prototype = (nu * nu - nu_l * nu_h) / (nu * (nu_h - nu_l))
        return 1.0 / (1.0 + prototype ** (2 * order))


def prepare(x: np.ndarray, sample_rate_hz: float, band_hz: tuple[float, float],
            trim_s: float = 0.01) -> tuple[np.ndarray, float]:
    """Band-pass ``x`` to ``band_hz`` (zero phase: the squared magnitude of a Butterworth order 4) and decimate:
    (y, new rate).

    Both in one FFT (of the record zero-padded to a fast length): the spectrum is weighted by |H|² and only the
    bins below the new Nyquist frequency (≥ 1.25 × the upper edge) are transformed back, so nothing aliases.
    ``trim_s`` is cut at both ends (the filter's start-up and ring-out).
    """
    low, high = band_hz
    nyquist = sample_rate_hz / 2
    high = min(high, 0.96 * nyquist)
    step = max(1, int(sample_rate_hz / (2 * 1.25 * high)))
    x = np.asarray(x, dtype=float)
    x = x - x.mean(axis=-1, keepdims=True)
    valid = -(-x.shape[-1] // step)  # output samples
    # zero-padded to a length whose FFT is fast at both rates (an awkward length costs pocketfft 10-20 ×)
    kept = sfft.next_fast_len(valid, real=True)
    size = kept * step
    spectrum = sfft.rfft(x, size, axis=-1)[..., :kept // 2 + 1]
    weight = butterworth_bandpass_power(np.arange(kept // 2 + 1) * sample_rate_hz / size, sample_rate_hz, low, high)
    if kept % 2 == 0 and step > 1:
        weight[-1] = 0.0  # the new Nyquist bin would fold both sides together
    y = sfft.irfft(spectrum * weight, kept, axis=-1)[..., :valid] / step
    trim = int(trim_s * sample_rate_hz / step)
    if y.shape[-1] > 4 * trim:
        y = y[..., trim:y.shape[-1] - trim]
    return y, sample_rate_hz / step


@dataclass(frozen=True)
class Identification:
    """Modes of quiet data: pooled estimate, jackknife standard errors."""

    modes: list[ModeStatistics]  # in frequency order
    segments: int  # segments used
    rejected: int  # segments left out (band energy an outlier: an impact)
    groups: int  # jackknife groups
    sample_rate_hz: float  # of the covariance sequence (the decimated rate)
    block_rows: int


def outliers(values: np.ndarray, spread_limit: float = 5.0) -> np.ndarray:
    """Mask of values above the median by more than ``spread_limit`` scaled MADs."""
    values = np.asarray(values, dtype=float)
    median = float(np.median(values))
    mad = 1.4826 * float(np.median(np.abs(values - median)))
    return values - median > spread_limit * mad if mad > 0 else np.zeros(values.size, bool)


def segment_covariances(pieces: Sequence[np.ndarray], sample_rate_hz: float, band_hz: tuple[float, float],
                        centre_hz: float, segment_s: float, params: SSIParameters
                        ) -> tuple[np.ndarray, np.ndarray, float, int]:
    """Covariances (segments, 2 i, channels, channels) of the band-passed, decimated segments of ``pieces``,
    their sample counts, the decimated rate and the block rows i."""
    covs: list[np.ndarray] = []
    counts: list[int] = []
    rate = sample_rate_hz
    rows = 0
    for piece in pieces:
        piece = np.asarray(piece, dtype=float)
        if piece.shape[-1] < segment_s * sample_rate_hz / 2:
            continue
        y, rate = prepare(piece, sample_rate_hz, band_hz)
        rows = block_rows_for(rate, centre_hz, params)
        length = max(4 * rows, round(segment_s * rate))
        starts = list(range(0, y.shape[-1] - length + 1, length))
        if starts:  # the whole segments in one batch
            chunks = np.stack([np.atleast_2d(y[..., start:start + length]) for start in starts])
            covs += list(output_covariances(chunks, 2 * rows - 1))
            counts += [length] * len(starts)
        tail = y.shape[-1] - len(starts) * length
        if tail >= length / 2 and tail > 2 * rows:
            covs.append(output_covariances(y[..., y.shape[-1] - tail:], 2 * rows - 1))
            counts.append(tail)
    if not covs:
        return np.empty((0, 0, 1, 1)), np.empty(0), rate, rows
    return np.asarray(covs), np.asarray(counts, dtype=float), rate, rows


def identify(pieces: Sequence[np.ndarray], sample_rate_hz: float, band_hz: tuple[float, float],
             centre_hz: float | None = None, segment_s: float = 0.5, groups: int = 6,
             params: SSIParameters | None = None, energy_limit: float = 5.0) -> Identification:
    """Modes within ``band_hz`` of contiguous pieces of quiet data (1-D, or (channels, samples)), in time order.

    Each piece is band-passed and decimated (``prepare``) and cut into ``segment_s`` segments, each giving
    output covariances. Segments whose band energy is an outlier (more than ``energy_limit`` scaled MADs above
    the median of the log energies: an impact ringing) are left out. SSI-cov runs on the covariances pooled over
    the rest (the estimate), and on those pooled without each of ``groups`` contiguous groups of segments
    (delete-a-group jackknife): standard error² = (g − 1)/g Σ (θ_k − θ̄)² over the g replicates that found the
    mode (the nearest within 2 ``cluster_relative``). A mode must be found by the estimate and by at least half
    of the replicates.
    """
    params = params or SSIParameters()
    centre = centre_hz or math.sqrt(band_hz[0] * band_hz[1])
    cov, weight, rate, rows = segment_covariances(pieces, sample_rate_hz, band_hz, centre, segment_s, params)
    if cov.shape[0] < 2:
        return Identification([], cov.shape[0], 0, 0, rate, rows)
    energy = np.log(np.maximum(np.einsum("kii->k", cov[:, 0]), 1e-300))
    keep = ~outliers(energy, energy_limit)
    cov, weight = cov[keep], weight[keep]
    channels = cov.shape[2]
    n = cov.shape[0]
    g = min(groups, n)
    if g < 2:
        return Identification([], n, int((~keep).sum()), 0, rate, rows)
    labels = np.arange(n) * g // n
    group_sums = np.array([np.tensordot(weight[labels == k], cov[labels == k], axes=1) for k in range(g)])
    group_weights = np.array([weight[labels == k].sum() for k in range(g)])

    # the pooled estimate and the g replicates without one group each, all in one batch
    masks = np.vstack([np.ones(g, bool), ~np.eye(g, dtype=bool)])
    hankels = np.array([block_hankel(group_sums[m].sum(axis=0) / group_weights[m].sum(), rows) for m in masks])
    estimates = [cluster_modes(stabilise(poles, params), len(poles), band_hz, params)
                 for poles in ssi_poles_batch(hankels, channels, rate, params.orders, band_hz, params.max_damping,
                                              amplitudes=channels > 1)]
    modes, replicates = estimates[0], estimates[1:]
    result = []
    for mode in modes:
        picks = []
        for rep in replicates:
            near = [m for m in rep
                    if abs(m.frequency_hz - mode.frequency_hz) <= 2 * params.cluster_relative * mode.frequency_hz]
            if near:
                picks.append(min(near, key=lambda m: abs(m.frequency_hz - mode.frequency_hz)))
        if len(picks) < max(2, g / 2):
            continue
        f = np.array([m.frequency_hz for m in picks])
        z = np.array([m.damping_ratio for m in picks])
        factor = math.sqrt((len(picks) - 1) / len(picks))
        result.append(ModeStatistics(mode.frequency_hz, factor * float(np.sqrt(np.sum((f - f.mean()) ** 2))),
                                     mode.damping_ratio, factor * float(np.sqrt(np.sum((z - z.mean()) ** 2))),
                                     len(picks), int((~keep).sum()), mode.amplitude))
    return Identification(result, n, int((~keep).sum()), g, rate, rows)
