"""dbbcal: kinematic calibration of serial robots from double-ball-bar circular tests.

Units inside the library: millimetres and radians.

The public names are imported lazily (PEP 562), so ``import dbbcal.cli`` can set up the
process (BLAS threads) before numpy is first imported.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_PUBLIC = {
    "ComputationError": "dbbcal.errors",
    "DbbcalError": "dbbcal.errors",
    "InputError": "dbbcal.errors",
    "UnreachableError": "dbbcal.errors",
    "RobotModel": "dbbcal.kinematics",
    "load_robot": "dbbcal.kinematics",
    "list_presets": "dbbcal.presets",
    # the front door (docs/api.md)
    "read_campaign": "dbbcal.workflow",
    "analyse": "dbbcal.workflow",
    "calibrate": "dbbcal.workflow",
    "compensate": "dbbcal.workflow",
    "verify": "dbbcal.workflow",
    "CalibrationConfig": "dbbcal.workflow",
    "Calibration": "dbbcal.workflow",
    "CompensatedProgram": "dbbcal.workflow",
    "Identifiability": "dbbcal.workflow",
    "RunOutcome": "dbbcal.workflow",
    "SetupOutcome": "dbbcal.workflow",
    "Verification": "dbbcal.workflow",
    "write_report": "dbbcal.report.folders",
}
__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'dbbcal' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_PUBLIC])
