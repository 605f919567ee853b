"""Time-domain milling simulation (the seed paper's section 3): explicit surface, tool and
workpiece modal dynamics, temperature-dependent force law, sensor model, chatter indicators."""

from .core import (
    DexelSurface,
    SimulationResult,
    SurfaceWall,
    ThermalModel,
    modal_step,
    simulate_cut,
)
from .indicators import GrowthIndicator, SpectrumPeak, find_peaks, growth_indicator
from .sensor import DynamometerChain, SensorModel, apply_sensor, record_chain

__all__ = [
    "DexelSurface",
    "DynamometerChain",
    "GrowthIndicator",
    "SensorModel",
    "SimulationResult",
    "SpectrumPeak",
    "SurfaceWall",
    "ThermalModel",
    "apply_sensor",
    "find_peaks",
    "growth_indicator",
    "modal_step",
    "record_chain",
    "simulate_cut",
]
