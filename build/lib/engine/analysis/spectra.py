"""Fourier spectra of actions and weights, and their dominant non-zero frequencies."""

from __future__ import annotations

import numpy as np

__all__ = ["spectrum", "dominant_frequencies", "dominant_frequency"]


def _detrend(x: np.ndarray, detrend: str) -> np.ndarray:
    if detrend == "mean":
        return x - x.mean(axis=0)
    if detrend == "linear":
        t = np.arange(len(x), dtype=np.float64)
        t -= t.mean()
        slope = (t @ (x - x.mean(axis=0))) / (t @ t)
        return x - x.mean(axis=0) - np.multiply.outer(t, slope)
    raise ValueError(f"detrend must be 'mean' or 'linear'; got {detrend!r}")


def spectrum(signals, dt: float, detrend: str = "mean") -> tuple[np.ndarray, np.ndarray]:
    """Amplitude spectra of signals sampled every dt seconds along axis 0.

    signals: (T,) or (T, k). The mean (detrend="mean") or the least-squares line ("linear": a slow
    drift of converging weights otherwise leaks into the lowest bins) of each signal is removed first;
    amplitude = 2 |rfft| / T, so a sine of amplitude a shows a peak of ~a at its frequency.
    Returns (freqs (T // 2 + 1,), amplitudes (T // 2 + 1,) or (T // 2 + 1, k)), freqs in Hz.
    Non-finite samples (a stopped rollout) must be cut off by the caller.
    """
    x = np.asarray(signals, np.float64)
    if x.ndim not in (1, 2) or x.shape[0] < 2:
        raise ValueError(f"signals must be (T,) or (T, k) with T >= 2; got {x.shape}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number; got {dt!r}")
    if not np.isfinite(x).all():
        raise ValueError("signals hold NaN/inf; cut them to the finite part first")
    T = x.shape[0]
    amp = 2.0 * np.abs(np.fft.rfft(_detrend(x, detrend), axis=0)) / T
    return np.fft.rfftfreq(T, d=dt), amp


def dominant_frequencies(signals, dt: float, min_amplitude: float = 1e-9, detrend: str = "mean") -> np.ndarray:
    """(k,) frequency of the largest non-zero-frequency peak of each signal, Hz; NaN for a flat signal."""
    freqs, amp = spectrum(signals, dt, detrend)
    amp = amp.reshape(len(freqs), -1)[1:]
    peak = np.argmax(amp, axis=0)
    out = freqs[1:][peak].astype(float)
    out[amp[peak, np.arange(amp.shape[1])] <= min_amplitude] = np.nan
    return out


def dominant_frequency(signals, dt: float, detrend: str = "mean") -> float:
    """The dominant non-zero frequency of the summed amplitude spectrum of all signals, Hz."""
    freqs, amp = spectrum(signals, dt, detrend)
    total = amp.reshape(len(freqs), -1).sum(axis=1)[1:]
    if not (total > 1e-9).any():
        return float("nan")
    return float(freqs[1:][int(np.argmax(total))])
