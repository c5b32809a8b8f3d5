"""What a tuned bar sounds like and looks like: struck-sound synthesis, spectrum data and plot.

The struck sound is modal synthesis: Σ_i a_i sin(2π f_i t) exp(−t/τ_i), with amplitudes
a_i = Fᵀ|v_i| from the strike (Musialski et al. 2016, §6.1: F the force profile of the
excitation, here a unit vertical impulse at the strike point, so a_i = |v_i,z| there) and decay
times that shorten with frequency (material damping of metals grows roughly linearly with
frequency). Written with scipy.io.wavfile as 16-bit PCM; the plot with matplotlib's object API
(no pyplot, no backend switched).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np


def strike_amplitudes(bar, alpha, modes, point=(0.0, 0.0)) -> np.ndarray:
    """a_i = |v_i,z| at the top-face node nearest ``point`` (x, y in metres), (n_modes,)."""
    nv = len(bar.points)
    d = np.linalg.norm(bar.points - np.asarray(point, dtype=float), axis=1)
    node = nv + int(np.argmin(d))  # top-face corner block
    vz = modes.vectors.detach().cpu().numpy()[node, 2, :]
    return np.abs(vz)


def synthesize(frequencies, amplitudes, *, duration=2.0, rate=44100, t60=1.5, f_ref=None):
    """A decaying sum of partials, float64 in [−1, 1], shape (duration · rate,).

    ``t60`` is the time for the lowest partial to decay by 60 dB; partial i decays in
    t60 · f_ref / f_i (``f_ref`` defaults to the lowest frequency). Partials at or above the
    Nyquist frequency ``rate / 2`` cannot be sampled and are left out; with none below it the
    signal is silent (and a warning says so).
    """
    f = np.asarray(frequencies, dtype=float)
    a = np.asarray(amplitudes, dtype=float)
    keep = (f > 0) & (f < rate / 2)
    f, a = f[keep], a[keep]
    t = np.arange(int(duration * rate)) / rate
    if not len(f):
        warnings.warn(
            f"every mode lies above {rate / 2:g} Hz, half the sample rate: the sound is silent",
            stacklevel=2,
        )
        return np.zeros_like(t)
    f_ref = f.min() if f_ref is None else f_ref
    tau = (t60 * f_ref / f) / np.log(1000.0)  # exp(−t/τ) = 10⁻³ at its own t60
    y = (a[:, None] * np.sin(2 * np.pi * f[:, None] * t) * np.exp(-t / tau[:, None])).sum(0)
    attack = np.minimum(1.0, t / 0.002)  # 2 ms onset, no click
    y = y * attack
    peak = np.abs(y).max()
    return y / peak if peak > 0 else y


def wav_bytes(signal, rate: int = 44100) -> bytes:
    """16-bit PCM WAV of a signal in [−1, 1] (90 % of full scale), as the bytes of a file."""
    import io

    from scipy.io import wavfile

    pcm = np.clip(np.round(np.asarray(signal) * 32767 * 0.9), -32768, 32767).astype(np.int16)
    buf = io.BytesIO()
    wavfile.write(buf, rate, pcm)
    return buf.getvalue()


def write_wav(path, signal, rate: int = 44100) -> Path:
    """Write :func:`wav_bytes` to ``path`` atomically; returns the path."""
    from torchfem.io import write_atomic

    path = Path(path)
    write_atomic(path, wav_bytes(signal, rate))
    return path


def spectrum_dict(result) -> dict:
    """The spectrum of a :class:`~designs.frequency.FrequencyResult` as plain data."""
    return {
        "frequencies_hz": result.frequencies.tolist(),
        "kinds": list(result.kinds),
        "counted": result.counted.tolist(),
        "targets_hz": result.targets.tolist(),
        "achieved_hz": result.achieved.tolist(),
        "rel_errors": result.rel_errors.tolist(),
    }


def spectrum_png(result, amplitudes=None, title=None) -> bytes:
    """Stem plot of the computed modes (counted ones highlighted) with dashed target lines, as
    PNG bytes; stem heights are the strike ``amplitudes`` (normalized) when given."""
    import io

    from matplotlib.figure import Figure

    f = result.frequencies
    a = (
        np.ones_like(f)
        if amplitudes is None
        else np.asarray(amplitudes) / max(np.max(amplitudes), 1e-300)
    )
    fig = Figure(figsize=(7, 3.2))
    ax = fig.subplots()
    other = np.setdiff1d(np.arange(len(f)), result.counted)
    ax.vlines(f[other], 0, a[other], color="0.6", lw=1.5, label="other modes")
    ax.vlines(f[result.counted], 0, a[result.counted], color="C0", lw=2.5, label="counted modes")
    ax.plot(f[result.counted], np.full(len(result.counted), 1.05), "v", color="C0", ms=6)
    for i, t in enumerate(result.targets):
        ax.axvline(t, color="C3", ls="--", lw=1, label="targets" if i == 0 else None)
    ax.set_xscale("log")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("strike amplitude" if amplitudes is not None else "mode")
    ax.set_ylim(0, 1.12)
    ax.set_title(title or "spectrum: " + ", ".join(f"{v:.1f}" for v in result.achieved) + " Hz")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()
