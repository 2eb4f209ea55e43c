"""The alignment error model: sensors, Earth, units, named systems and scenarios."""

from .alignment import (
    GROUP_X1,
    GROUP_X2,
    GROUP_X3,
    MEASUREMENT_NAMES,
    PARAMETER_NAMES,
    PARAMETER_TO_SENSOR,
    SENSOR_STATES,
    STATE_NAMES,
    build_alignment_model,
)
from .scenario import Scenario, ScenarioError, load_scenario, scenario_from_mapping
from .sensors import SensorModel
from .system import ExactMatrices, LinearStochasticSystem

__all__ = [
    "GROUP_X1", "GROUP_X2", "GROUP_X3", "MEASUREMENT_NAMES", "PARAMETER_NAMES", "PARAMETER_TO_SENSOR",
    "SENSOR_STATES", "STATE_NAMES", "build_alignment_model", "Scenario", "ScenarioError",
    "load_scenario", "scenario_from_mapping", "SensorModel", "ExactMatrices", "LinearStochasticSystem",
]
