"""Frozen SI dataclasses that the numerics take.

Built from the wire models by :func:`solver.spec.system_to_si`; everything here is SI
(m, s, N, rad, Hz for cyclic frequency ``freq``), except temperatures, which stay in degC because
the temperature law of the seed paper (eq. 9) is defined on the Celsius scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ModalSet:
    """Modes of a receptance G(w) = sum_j d_j d_j^T / (k_j (1 - (w/wn_j)^2 + 2 i zeta_j w/wn_j)).

    Parameters
    ----------
    omega_n : ndarray, shape (n,)
        Natural angular frequencies [rad/s].
    zeta : ndarray, shape (n,)
        Damping ratios [-].
    stiffness : ndarray, shape (n,)
        Modal stiffnesses [N/m].
    direction : ndarray, shape (n, 3)
        Unit direction of each mode in the tool frame (x feed, y normal, z axis).
    """

    omega_n: np.ndarray
    zeta: np.ndarray
    stiffness: np.ndarray
    direction: np.ndarray

    @property
    def count(self) -> int:
        """Number of modes."""
        return int(self.omega_n.size)

    @property
    def mass(self) -> np.ndarray:
        """Modal masses k / wn^2 [kg]."""
        return self.stiffness / self.omega_n**2

    def receptance(self, omega: np.ndarray) -> np.ndarray:
        """Receptance matrices at angular frequencies ``omega`` [rad/s]; shape (len, 3, 3) [m/N]."""
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        r = omega[:, None] / self.omega_n[None, :]
        den = self.stiffness[None, :] * (1 - r**2 + 2j * self.zeta[None, :] * r)
        dd = self.direction[:, :, None] * self.direction[:, None, :]
        return np.einsum("wn,nij->wij", 1.0 / den, dd)

    @staticmethod
    def concatenate(*sets: "ModalSet | None") -> "ModalSet":
        """All modes of several sets in one set (None entries are skipped)."""
        sets = [s for s in sets if s is not None and s.count]
        if not sets:
            return ModalSet(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros((0, 3)))
        return ModalSet(
            np.concatenate([s.omega_n for s in sets]),
            np.concatenate([s.zeta for s in sets]),
            np.concatenate([s.stiffness for s in sets]),
            np.concatenate([s.direction for s in sets]),
        )


@dataclass(frozen=True)
class Frf:
    """A measured receptance between two directions.

    Parameters
    ----------
    excitation, response : str
        ``"x"``, ``"y"`` or ``"z"``.
    freq : ndarray
        Frequencies [Hz].
    receptance : ndarray of complex
        Receptance [m/N].
    """

    excitation: str
    response: str
    freq: np.ndarray
    receptance: np.ndarray


@dataclass(frozen=True)
class Tool:
    """Cutter: diameter [m], flutes, helix [rad], pitch angles [rad], runout [m] and its angle
    from flute 1 [rad].

    ``pitch[j]`` is the angle from flute j to flute j+1 in cutting order: flute j+1 cuts
    pitch[j] / Omega after flute j, removing the surface flute j left, so the regenerative delay
    of flute j is pitch[j-1] / Omega. Flute j therefore lags flute 1 by ``flute_angles[j]``: its
    immersion angle is phi_j = Omega t - flute_angles[j]. ``runout_angle`` is measured in the same
    sense (the flute with flute_angles[j] = runout_angle has the longest edge).
    """

    diameter: float
    flutes: int
    helix: float
    pitch: np.ndarray
    runout: float = 0.0
    runout_angle: float = 0.0

    @property
    def flute_angles(self) -> np.ndarray:
        """Angle by which each flute lags flute 1, phi_j = Omega t - flute_angles[j] [rad]."""
        return np.concatenate([[0.0], np.cumsum(self.pitch)[:-1]])

    @property
    def uniform_pitch(self) -> bool:
        return bool(np.allclose(self.pitch, self.pitch[0], rtol=0, atol=1e-9))


@dataclass(frozen=True)
class CutLaw:
    """Linear force law per unit axial length, F_t = K_t b h + K_te b (and r, a).

    Coefficients in [N/m^2] (cutting) and [N/m] (edge). ``temp_c`` [1/degC] and ``temp_b`` [-] give
    the softening factor (c T)^(-b) of the seed paper's eq. (9); ``process_damping`` is the
    indentation coefficient C [N/m] of the added force C b v_normal / V_cut.
    """

    K_t: float
    K_r: float
    K_a: float = 0.0
    K_te: float = 0.0
    K_re: float = 0.0
    K_ae: float = 0.0
    temp_c: float | None = None
    temp_b: float | None = None
    process_damping: float | None = None

    def temperature_factor(self, temperature: float) -> float:
        """Factor (c T)^(-b) at workpiece temperature ``temperature`` [degC]; 1 without a law."""
        if self.temp_c is None or self.temp_b is None:
            return 1.0
        return float((self.temp_c * temperature) ** (-self.temp_b))


@dataclass(frozen=True)
class Cut:
    """Radial depth [m], feed per tooth [m], down (True) or up milling, workpiece temperature
    [degC]."""

    radial_depth: float
    feed_per_tooth: float
    down_milling: bool
    temperature: float = 25.0

    def immersion_angles(self, diameter: float) -> tuple[float, float]:
        """Entry and exit angles [rad], measured clockwise from +y (Altintas)."""
        ratio = min(self.radial_depth / diameter, 1.0)
        if self.down_milling:
            return math.acos(2 * ratio - 1), math.pi
        return 0.0, math.acos(1 - 2 * ratio)


@dataclass(frozen=True)
class FeWorkpiece:
    """A finite-element workpiece in SI, before its reduction to modes at the cut point.

    ``geometry`` and ``material`` are the inputs of :mod:`solver.dynamics.fe_workpiece`
    (``TBar``, ``Block`` or ``ImportedMesh``; ``Material``); ``cut_point`` [m] in the workpiece
    frame, ``cut_radius`` [m] of the loaded region, ``rotation`` [rad] from the workpiece frame
    to the tool frame about z, ``modes_kept`` lowest modes computed.
    """

    geometry: object
    material: object
    cut_point: tuple[float, float, float]
    cut_radius: float
    rotation: float
    modes_kept: int


@dataclass(frozen=True)
class MillingSystem:
    """Tool, law, machine modes, workpiece modes (None = rigid), measured FRFs, the cut.

    ``workpiece_fe``: a finite-element workpiece not yet reduced to modes (as converted from the
    spec); :func:`solver.dynamics.build.assemble_system` reduces it and adds its modes to
    ``workpiece``. The numerics take only assembled systems (``workpiece_fe`` None).
    """

    tool: Tool
    law: CutLaw
    machine: ModalSet
    workpiece: ModalSet | None
    frf: tuple[Frf, ...] = field(default_factory=tuple)
    cut: Cut | None = None
    workpiece_fe: FeWorkpiece | None = None
