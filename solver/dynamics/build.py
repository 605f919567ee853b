"""The system the numerics take, from the SI conversion of a request.

:func:`solver.spec.system_to_si` converts units and nothing else: a finite-element workpiece
comes out as its SI description (:class:`~solver.model.FeWorkpiece`). The solving it needs
happens here, once, at the solver's entry points (:mod:`solver.api`, the diagnosis and the
identification): :func:`assemble_system` reduces the finite-element workpiece to modes at the cut
point, :func:`fit_thermal` fits the lumped heat balance of a simulation to its heat conduction.
"""

from __future__ import annotations

import dataclasses

from ..model import FeWorkpiece, MillingSystem, ModalSet


def reduce_workpiece(workpiece: FeWorkpiece) -> ModalSet:
    """The modes of a finite-element workpiece at its cut point, in the tool frame
    (:func:`solver.dynamics.fe_workpiece.workpiece_modes`, cached by geometry and material)."""
    from . import fe_workpiece as fe  # scipy.sparse and scikit-fem only when needed

    w = workpiece
    return fe.workpiece_modes(w.geometry, w.material, w.cut_point, w.modes_kept, w.cut_radius,
                              w.rotation).modes


def assemble_system(system: MillingSystem) -> MillingSystem:
    """``system`` with its finite-element workpiece, if any, reduced to modes and added to the
    workpiece's listed modes (``workpiece_fe`` None in the result): the system the stability
    methods and the simulation take."""
    if system.workpiece_fe is None:
        return system
    modes = ModalSet.concatenate(system.workpiece, reduce_workpiece(system.workpiece_fe))
    return dataclasses.replace(system, workpiece=modes, workpiece_fe=None)


def fit_thermal(workpiece: FeWorkpiece, heat_fraction: float, duration: float):
    """The simulation's lumped heat balance (:class:`~solver.simulate.ThermalModel`) fitted to
    the finite-element heat conduction of ``workpiece`` over ``duration`` [s] of cutting, with
    ``heat_fraction`` [-] of the cutting power flowing into the workpiece
    (:func:`solver.dynamics.fe_thermal.lumped_thermal_model`)."""
    from . import fe_thermal

    w = workpiece
    return fe_thermal.lumped_thermal_model(w.geometry, w.material, heat_fraction, w.cut_point,
                                           w.cut_radius, duration=duration)
