"""dbbcal: kinematic calibration of serial robots from double-ball-bar circular tests.

Units inside the library: millimetres and radians.
"""

from dbbcal.errors import ComputationError, DbbcalError, InputError, UnreachableError
from dbbcal.kinematics import RobotModel, load_robot
from dbbcal.presets import list_presets

__all__ = [
    "ComputationError",
    "DbbcalError",
    "InputError",
    "RobotModel",
    "UnreachableError",
    "list_presets",
    "load_robot",
]
__version__ = "0.1.0"
