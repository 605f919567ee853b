"""A dynamometer model, so that simulated force recordings look like measured ones.

A piezoelectric dynamometer under the workpiece (the seed paper's Kistler 9257A, section 2.1)
measures the force through its own resonance; the charge amplifier adds noise; the acquisition
board quantises to 16 bits over its full scale (section 2.1: 16 bit, 50-500 kHz).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal as sps

from ..errors import InvalidInputError


@dataclass(frozen=True)
class SensorModel:
    """Dynamometer transfer, noise and quantisation.

    Parameters
    ----------
    resonance : float or None
        Natural frequency of the dynamometer-workpiece mass [Hz]; None for an ideal transfer.
    damping_ratio : float
        Damping ratio of that resonance [-].
    noise : float
        Standard deviation of additive white noise [N].
    full_scale : float or None
        Full scale of the converter, the range being [-full_scale, +full_scale] [N]; None for no
        quantisation.
    bits : int
        Converter resolution [bit].
    seed : int
        Seed of the noise generator (reproducible recordings).
    """

    resonance: float | None = None
    damping_ratio: float = 0.05
    noise: float = 0.0
    full_scale: float | None = None
    bits: int = 16
    seed: int = 0


def apply_sensor(forces: np.ndarray, sample_rate: float, sensor: SensorModel) -> np.ndarray:
    """What the dynamometer records for the true forces on the workpiece.

    Parameters
    ----------
    forces : ndarray, shape (n, channels)
        Force on the workpiece, one column per channel [N].
    sample_rate : float
        Sampling rate [Hz].
    sensor : SensorModel
        The sensor.

    Returns
    -------
    ndarray, shape (n, channels)
        Recorded forces [N].

    Notes
    -----
    The resonance is the unit-DC-gain second-order transfer wn^2 / (s^2 + 2 zeta wn s + wn^2),
    discretised with a zero-order hold on the samples (exact for a sample-and-hold input).
    Quantisation rounds to the nearest of 2^bits levels over the full scale and clips there, as
    an overloaded converter does.
    """
    x = np.array(forces, dtype=float, copy=True)
    if x.ndim == 1:
        x = x[:, None]
    if not sample_rate > 0:
        raise InvalidInputError("sample_rate", sample_rate, "> 0")
    if sensor.resonance is not None:
        if not sensor.resonance > 0:
            raise InvalidInputError("sensor.resonance", sensor.resonance, "> 0")
        if not 0 < sensor.damping_ratio < 1:
            raise InvalidInputError("sensor.damping_ratio", sensor.damping_ratio, "in (0, 1)")
        wn = 2 * np.pi * sensor.resonance
        num, den, _ = sps.cont2discrete(
            ([wn**2], [1.0, 2 * sensor.damping_ratio * wn, wn**2]), 1.0 / sample_rate, method="zoh"
        )
        num = np.ravel(num)
        # start at rest at the first sample's value: no artificial step at t = 0
        zi = sps.lfilter_zi(num, den)
        x = np.column_stack([sps.lfilter(num, den, col, zi=zi * col[0])[0] for col in x.T])
    if sensor.noise < 0:
        raise InvalidInputError("sensor.noise", sensor.noise, ">= 0")
    if sensor.noise > 0:
        x = x + np.random.default_rng(sensor.seed).normal(0.0, sensor.noise, x.shape)
    if sensor.full_scale is not None:
        if not sensor.full_scale > 0:
            raise InvalidInputError("sensor.full_scale", sensor.full_scale, "> 0")
        if not 2 <= sensor.bits <= 32:
            raise InvalidInputError("sensor.bits", sensor.bits, "an integer in [2, 32]")
        lsb = 2.0 * sensor.full_scale / 2**sensor.bits
        x = np.clip(np.round(x / lsb) * lsb, -sensor.full_scale, sensor.full_scale - lsb)
    return x


@dataclass(frozen=True)
class DynamometerChain:
    """The acquisition chain behind a dynamometer: anti-alias filter, amplifier, converter.

    Parameters
    ----------
    full_scale : float
        Range of the dynamometer and converter, [-full_scale, +full_scale] [N].
    lowpass : float or None
        Corner frequency of the anti-alias low-pass [Hz]; None for none. Applied forwards and
        backwards (zero phase), as acquisition software filters a stored record.
    lowpass_order : int
        Order of the Butterworth low-pass (doubled by the forward-backward pass) [-].
    noise : float
        Standard deviation of the white amplifier noise, as a fraction of each channel's
        peak-to-peak range over the record [-].
    offset : float
        Largest DC offset of the charge amplifier, as a fraction of ``full_scale``; each channel
        draws one uniformly in [-offset, offset] [-].
    drift : float
        Largest linear drift of the charge amplifier over the record, as a fraction of
        ``full_scale``; each channel draws one uniformly in [-drift, drift] [-].
    bits : int
        Converter resolution [bit].
    seed : int
        Seed of the noise, offsets and drifts.
    """

    full_scale: float
    lowpass: float | None = 20_000.0
    lowpass_order: int = 4
    noise: float = 0.015
    offset: float = 0.002
    drift: float = 0.002
    bits: int = 16
    seed: int = 0

    @property
    def lsb(self) -> float:
        """Quantisation step [N]."""
        return 2.0 * self.full_scale / 2**self.bits


def record_chain(forces: np.ndarray, sample_rate: float, chain: DynamometerChain) -> np.ndarray:
    """What the acquisition chain stores for the forces a dynamometer measures.

    Parameters
    ----------
    forces : ndarray, shape (n, channels)
        Force the dynamometer measures (after its own dynamics, see :func:`apply_sensor`) [N].
    sample_rate : float
        Sampling rate [Hz].
    chain : DynamometerChain

    Returns
    -------
    ndarray, shape (n, channels)
        Stored forces [N]: low-passed, plus noise, offset and drift, quantised to
        ``chain.lsb`` and clipped to the range.
    """
    x = np.array(forces, dtype=float, copy=True)
    if x.ndim == 1:
        x = x[:, None]
    if not sample_rate > 0:
        raise InvalidInputError("sample_rate", sample_rate, "> 0")
    if not chain.full_scale > 0:
        raise InvalidInputError("chain.full_scale", chain.full_scale, "> 0 N")
    if not 2 <= chain.bits <= 32:
        raise InvalidInputError("chain.bits", chain.bits, "an integer in [2, 32]")
    for name in ("noise", "offset", "drift"):
        if not getattr(chain, name) >= 0:
            raise InvalidInputError(f"chain.{name}", getattr(chain, name), ">= 0")
    if chain.lowpass is not None:
        if not 0 < chain.lowpass < 0.5 * sample_rate:
            raise InvalidInputError("chain.lowpass", chain.lowpass, f"in (0, {0.5 * sample_rate:g}) Hz (Nyquist)")
        sos = sps.butter(chain.lowpass_order, chain.lowpass, fs=sample_rate, output="sos")
        x = sps.sosfiltfilt(sos, x, axis=0)
    rng = np.random.default_rng(chain.seed)
    n, m = x.shape
    ramp = np.linspace(0.0, 1.0, n)[:, None]
    span = x.max(axis=0) - x.min(axis=0)
    x = (x + chain.noise * span[None, :] * rng.standard_normal((n, m))
         + chain.full_scale * (chain.offset * rng.uniform(-1, 1, m)[None, :]
                               + chain.drift * rng.uniform(-1, 1, m)[None, :] * ramp))
    lsb = chain.lsb
    return np.clip(np.round(x / lsb) * lsb, -chain.full_scale, chain.full_scale - lsb)
