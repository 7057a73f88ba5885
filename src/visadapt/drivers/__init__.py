"""Robot drivers: the :class:`Driver` protocol a servo loop runs an arm through, and
adapters (:class:`~visadapt.drivers.franky.FrankyDriver` for Franka arms, imported from
``visadapt.drivers.franky`` so that franky is needed only when used)."""

from .protocol import (
    COMMAND_KINDS,
    CannotConnect,
    Driver,
    DriverBase,
    DriverClosed,
    RobotFault,
    UnsupportedCommand,
    check_driver,
)

__all__ = ["Driver", "DriverBase", "RobotFault", "CannotConnect", "DriverClosed",
           "UnsupportedCommand", "check_driver", "COMMAND_KINDS"]
