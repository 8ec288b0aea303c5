"""Controllers: adaptive (16)-(17), the PD and LQR baselines, attitude (18)-(19)."""

from hil.control.controllers import (
    CONTROLLER_NAMES,
    AttitudeGains,
    Controller,
    ControllerConfig,
    OutputLimits,
)

__all__ = ["CONTROLLER_NAMES", "AttitudeGains", "Controller", "ControllerConfig", "OutputLimits"]
