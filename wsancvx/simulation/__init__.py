"""Closed-loop simulation: the loop, event patterns, and controller plug-ins."""

from wsancvx.simulation.controllers import (
    Controller,
    ControlOutput,
    OptimizationController,
    StepContext,
    available_controllers,
    make_controller,
    register_controller,
)
from wsancvx.simulation.events import EventSchedule, event_pattern
from wsancvx.simulation.loop import SimulationConfig, SimulationResult, simulate

__all__ = [
    "ControlOutput",
    "Controller",
    "EventSchedule",
    "OptimizationController",
    "SimulationConfig",
    "SimulationResult",
    "StepContext",
    "available_controllers",
    "event_pattern",
    "make_controller",
    "register_controller",
    "simulate",
]
