"""The stability problem that every lobe method takes.

:func:`build_problem` reduces a :class:`~solver.model.MillingSystem` to what stability
analysis needs: the modes acting on the relative tool-workpiece displacement (tool and workpiece
modes alike: a workpiece mode under the reaction force -F adds its receptance to the tool's), the
flute layout, the immersion, and the cutting coefficients at the cut's workpiece temperature
(seed paper eq. 9).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import InvalidInputError
from ..model import Frf, MillingSystem, ModalSet

#: A progress callback: called with the fraction done in [0, 1]; may raise ``Cancelled``.
Progress = Callable[[float], None]


@dataclass(frozen=True)
class StabilityProblem:
    """Everything a lobe method needs, in SI.

    Parameters
    ----------
    modes : ModalSet
        Modes acting on the relative displacement (tool + workpiece), directions in the tool frame.
    flute_angles : ndarray
        Angle by which each flute lags flute 1 [rad]: flute j is at phi_j = Omega t -
        flute_angles[j].
    pitch : ndarray
        Angle from flute j to flute j+1 in cutting order [rad]: flute j+1 cuts pitch[j] / Omega
        after flute j, so the regenerative delay of flute j is pitch[j-1] / Omega
        (``np.roll(pitch, 1) / Omega``).
    entry, exit : float
        Immersion angles, clockwise from +y [rad].
    K_t, K_r : float
        Cutting coefficients at the cut's workpiece temperature [N/m^2].
    diameter : float
        Cutter diameter [m].
    helix : float
        Helix angle [rad].
    process_damping : float
        Process damping coefficient C [N/m] (0: none).
    frf : tuple of Frf
        Measured tool-point receptances (frequency-domain methods may use them instead of modes).
    """

    modes: ModalSet
    flute_angles: np.ndarray
    pitch: np.ndarray
    entry: float
    exit: float
    K_t: float
    K_r: float
    diameter: float
    helix: float = 0.0
    process_damping: float = 0.0
    frf: tuple[Frf, ...] = ()

    @property
    def flutes(self) -> int:
        return int(self.flute_angles.size)

    @property
    def uniform_pitch(self) -> bool:
        return bool(np.allclose(self.pitch, self.pitch[0], rtol=0, atol=1e-9))

    @property
    def modes_xy(self) -> tuple[ModalSet, np.ndarray]:
        """Modes with an in-plane component and their (n, 2) x-y direction components."""
        d = self.modes.direction[:, :2]
        keep = np.linalg.norm(d, axis=1) > 1e-12
        m = self.modes
        sub = ModalSet(m.omega_n[keep], m.zeta[keep], m.stiffness[keep], m.direction[keep])
        return sub, np.ascontiguousarray(d[keep])


def build_problem(system: MillingSystem) -> StabilityProblem:
    """Reduce a milling system with its cut to a :class:`StabilityProblem`."""
    if system.cut is None:
        raise InvalidInputError("operation", None, "an operation (the cut)")
    if system.workpiece_fe is not None:
        raise ValueError("the finite-element workpiece is not reduced to modes: build the system "
                         "with solver.dynamics.build.assemble_system")
    entry, exit_ = system.cut.immersion_angles(system.tool.diameter)
    factor = system.law.temperature_factor(system.cut.temperature)
    return StabilityProblem(
        modes=ModalSet.concatenate(system.machine, system.workpiece),
        flute_angles=system.tool.flute_angles,
        pitch=np.asarray(system.tool.pitch, dtype=float),
        entry=entry,
        exit=exit_,
        K_t=system.law.K_t * factor,
        K_r=system.law.K_r * factor,
        diameter=system.tool.diameter,
        helix=system.tool.helix,
        process_damping=float(system.law.process_damping or 0.0),
        frf=system.frf,
    )


def check_speeds(omega_spindle, max_depth: float) -> np.ndarray:
    """Validate the spindle speeds and the depth limit of a lobe computation (every method).

    Parameters
    ----------
    omega_spindle : array_like
        Spindle speeds [rad/s]: a non-empty list of finite values > 0.
    max_depth : float
        Largest axial depth searched [m]: finite and > 0.

    Returns
    -------
    numpy.ndarray
        The speeds as contiguous float64 [rad/s].

    Raises
    ------
    InvalidInputError
        Naming ``omega_spindle`` or ``max_depth`` with the SI value received. The wire models
        check ``spindle_speed_rpm`` and ``max_axial_depth_mm`` before the solver is reached, so
        this error names the solver's own SI arguments, in their units.
    """
    omega = np.ascontiguousarray(np.atleast_1d(np.asarray(omega_spindle, dtype=float)))
    if omega.ndim != 1 or omega.size == 0 or not np.all(np.isfinite(omega)) or np.any(omega <= 0):
        raise InvalidInputError("omega_spindle", omega.tolist()[:5], "a non-empty list of finite speeds > 0 [rad/s]")
    if not (np.isfinite(max_depth) and max_depth > 0):
        raise InvalidInputError("max_depth", max_depth, "a finite depth > 0 [m]")
    return omega

