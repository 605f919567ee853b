"""Time-domain milling simulation (the seed paper's section 3): explicit surface, tool and
workpiece modal dynamics, temperature-dependent force law, sensor model, chatter indicators."""

from .core import (
    DexelSurface,
    Segment,
    SegmentedResult,
    SegmentVerdict,
    SimulationResult,
    SurfaceWall,
    ThermalModel,
    carry_tool_state,
    modal_step,
    simulate_cut,
    simulate_segments,
)
from .indicators import GrowthIndicator, SpectrumPeak, find_peaks, growth_indicator
from .sensor import DynamometerChain, SensorModel, apply_sensor, record_chain

__all__ = [
    "DexelSurface",
    "DynamometerChain",
    "GrowthIndicator",
    "Segment",
    "SegmentVerdict",
    "SegmentedResult",
    "SensorModel",
    "SimulationResult",
    "SpectrumPeak",
    "SurfaceWall",
    "ThermalModel",
    "apply_sensor",
    "carry_tool_state",
    "find_peaks",
    "growth_indicator",
    "modal_step",
    "record_chain",
    "simulate_cut",
    "simulate_segments",
]
