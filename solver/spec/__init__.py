"""Wire models of the system spec (``millstab.system/1``) and of the lobe and simulation jobs.

These pydantic models are the single definition of the JSON that every front end takes
(``docs/spec/system.md``, ``cli.md``). Field names carry their unit; :meth:`to_si` converts
once to the SI dataclasses of :mod:`solver.model`. Unknown fields are rejected and every
number is checked against its physical range, so a bad request fails with the field path, the value
and the allowed range.

The models live in three modules, re-exported here (``from solver.spec import X`` works for all
of them): :mod:`.system` (the system and the operation, and their conversion to SI), :mod:`.jobs`
(the requests) and :mod:`.results` (the results and their construction from the numerics').
"""

from __future__ import annotations

from pydantic import BaseModel

from ._common import FiniteFloat, Int, NonNegative, NotBool, Positive, _Model  # noqa: F401
from .system import (  # noqa: F401
    BlockGeometry, ClampPlane, Cutting, Direction, Machine, MeasuredFrf, MeshGeometry, Mode,
    Operation, ProcessDamping, System, TBarGeometry, TemperatureLaw, Tool, Workpiece,
    WorkpieceGeometry, WorkpieceMaterial, mesh_geometry_to_si, modes_to_si, operation_to_si, system_to_si,
    fe_workpiece_to_si, _check_pair,
)
from .jobs import (  # noqa: F401
    CHANNELS, METHODS, LobeRequest, SensorSpec, SimulationRequest, SpeedRange, ThermalSpec,
)
from .results import (  # noqa: F401
    MAX_SPECTRUM_POINTS, MAX_SURFACE_POINTS, BoundaryPoint, ForceSpectrum, LobeCurve, LobeResult,
    MeanForce, OncePerTooth, Provenance, SimulationIndicators, SimulationResult, SpectralMap,
    SpectrumPeakOut, SurfaceMap, SurfaceWallOut, lobe_result_from, simulation_result_from,
)

# the simulation along a pass takes its tool path from the atlas's models, which build on the
# models above: imported once these exist, then the two models that refer to them are completed
from ..atlas.spec import SimulationPathSegment, SimulationToolpath  # noqa: E402

SimulationRequest.model_rebuild(_types_namespace={"SimulationToolpath": SimulationToolpath})
SimulationResult.model_rebuild(_types_namespace={"SimulationPathSegment": SimulationPathSegment})


# ------------------------------------------------------------------------------------- schemas
def schemas() -> dict[str, type[BaseModel]]:
    """Name -> model of every published JSON Schema (``GET /v1/schemas/{name}``, ``docs/schemas/``)."""
    from ..atlas.spec import AtlasRequest, AtlasResult, MultibodySpec  # builds on this module
    from ..io.models import Campaign  # io.models builds on this module

    return {
        "campaign": Campaign,
        "system": System,
        "operation": Operation,
        "lobe-request": LobeRequest,
        "lobe-result": LobeResult,
        "simulation-request": SimulationRequest,
        "simulation-result": SimulationResult,
        "atlas-request": AtlasRequest,
        "atlas-result": AtlasResult,
        "machine-multibody": MultibodySpec,
    }
