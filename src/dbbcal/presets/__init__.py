"""Robot presets shipped with dbbcal (robot TOML files; each names its source)."""

from __future__ import annotations

from importlib import resources

_FILES = {
    "epson-c4-a901": "epson_c4_a901.toml",
    "puma560-mdh": "puma560_mdh.toml",
    "ur5e": "ur5e.toml",
}


def list_presets() -> list[str]:
    """Names accepted by :func:`dbbcal.load_robot`."""
    return sorted(_FILES)


def preset_path(name: str):
    """Traversable path of a preset file; KeyError for an unknown name."""
    return resources.files(__name__) / _FILES[name]
