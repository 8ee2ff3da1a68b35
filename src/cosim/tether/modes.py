"""Longitudinal eigenfrequencies of the deployed tether: the lumped chain the model
integrates, and the continuous tether it converges to as n_segments grows (EA and the mass
per length kept)."""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from cosim.tether.parameters import TetherParameters


def chain_frequencies(params: TetherParameters, count: int = 4) -> list[float]:
    """Lowest `count` non-zero longitudinal frequencies (Hz) of the fully deployed chain,
    linearised: B carrying P1 (the deploying segment is a rigid constraint), then the free
    particles joined by springs ks, the payload last."""
    ms, k, n = params.segment_mass, params.spring_stiffness, params.n_segments
    masses = np.full(n, ms)
    masses[0] += params.spacecraft_mass
    masses[-1] = params.payload_mass + ms / 2
    stiffness = np.zeros((n, n))
    for i in range(n - 1):
        stiffness[i:i + 2, i:i + 2] += k * np.array([[1, -1], [-1, 1]])
    scale = np.diag(masses**-0.5)
    omega2 = np.linalg.eigvalsh(scale @ stiffness @ scale)
    return [float(x) for x in np.sqrt(np.clip(omega2[1:count + 1], 0, None)) / (2 * math.pi)]


def continuum_frequencies(params: TetherParameters, count: int = 4) -> list[float]:
    """Lowest `count` non-zero frequencies (Hz) of a uniform elastic rod (EA, mass per
    length m_t / L) between B's mass and the payload's: with u = cos kx + b sin kx and
    omega = k sqrt(EA / mu), the ends give mB omega^2 u(0) = -EA u'(0) and
    mP omega^2 u(L) = EA u'(L); the roots of the second, after the first fixes b."""
    ea, length = params.axial_stiffness, params.tether_length
    mu = params.tether_mass / length
    if mu <= 0:
        raise ValueError("a massless tether has no continuum modes besides the end masses'")
    speed = math.sqrt(ea / mu)

    def mismatch(omega: float) -> float:
        k = omega / speed
        b = -params.spacecraft_mass * omega**2 / (ea * k)
        u = math.cos(k * length) + b * math.sin(k * length)
        du = k * (b * math.cos(k * length) - math.sin(k * length))
        return params.payload_mass * omega**2 * u - ea * du

    # a grid 20x finer than the half-wave spacing pi c / L and than the lowest mode, which is
    # below the two-body spring's sqrt(EA/L (1/mB + 1/mP)) (the tether's mass lowers it)
    two_body = math.sqrt(ea / length * (1 / params.spacecraft_mass + 1 / params.payload_mass))
    spacing = min(math.pi * speed / length, two_body) / 20.0
    roots: list[float] = []
    lo, f_lo = spacing, mismatch(spacing)
    while len(roots) < count:
        hi = lo + spacing
        f_hi = mismatch(hi)
        if f_lo * f_hi < 0:
            roots.append(brentq(mismatch, lo, hi, xtol=1e-12))
        lo, f_lo = hi, f_hi
    return [r / (2 * math.pi) for r in roots]


def spectral_peak(signal, dt: float, band: tuple[float, float] = (0.1, math.inf)
                  ) -> tuple[float, float]:
    """Frequency (Hz) and amplitude of the highest peak of a sampled signal's Hann-windowed
    spectrum inside `band` (by default above 0.1 Hz: above libration and drift), refined by
    a parabola through the log spectrum's three bins around it."""
    signal = np.asarray(signal, float)
    signal = signal - signal.mean()
    freqs = np.fft.rfftfreq(signal.size, dt)
    amplitude = np.abs(np.fft.rfft(signal * np.hanning(signal.size)))
    spectrum = np.log(amplitude)
    inside = (freqs > band[0]) & (freqs < band[1])
    k = int(np.argmax(np.where(inside, spectrum, -np.inf)))
    below, at, above = spectrum[k - 1:k + 2]
    return (float(freqs[k] + 0.5 * (below - above) / (below - 2 * at + above) * freqs[1]),
            float(amplitude[k]))
