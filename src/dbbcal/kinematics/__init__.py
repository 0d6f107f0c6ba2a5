"""Kinematic models of serial arms: conventions, forward/inverse kinematics, Jacobians."""

from dbbcal.kinematics.model import Joint, RobotModel
from dbbcal.kinematics.robot_file import read_robot, robot_from_dict

__all__ = ["Joint", "RobotModel", "load_robot", "read_robot", "robot_from_dict"]


def load_robot(name_or_path) -> RobotModel:
    """A preset by name (see :func:`dbbcal.list_presets`) or a robot TOML file by path."""
    import tomllib
    from pathlib import Path

    from dbbcal.presets import _FILES, preset_path

    key = str(name_or_path)
    if key in _FILES:
        text = preset_path(key).read_text(encoding="utf-8")
        return robot_from_dict(tomllib.loads(text), f"preset {key}")
    p = Path(key)
    if not p.exists() and p.suffix == "":
        from dbbcal.errors import InputError
        from dbbcal.presets import list_presets

        raise InputError(f"{key}: neither a preset nor a file; presets: "
                         f"{', '.join(list_presets())}; or give the path of a robot TOML file")
    return read_robot(p)
