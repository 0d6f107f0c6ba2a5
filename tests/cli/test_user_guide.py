"""The code in docs/user-guide.md runs and does what the guide says."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

GUIDE = Path(__file__).resolve().parents[2] / "docs" / "user-guide.md"


def _snippet(name: str) -> str:
    text = GUIDE.read_text(encoding="utf-8")
    m = re.search(rf"<!-- snippet: {name}.*?-->\s*```python\n(.*?)```", text, re.S)
    assert m, f"snippet {name!r} not found in {GUIDE}"
    return m.group(1)


def test_controller_log_snippet(tmp_path, monkeypatch):
    import dbbcal
    from dbbcal.calibration.campaign import circle_joints
    from dbbcal.metrology.circle_io import read_circle_csv

    nom = dbbcal.load_robot("epson-c4-a901")
    ang = np.radians(-90.0 + np.arange(0.0, 360.0, 2.0))
    q = np.degrees(circle_joints(nom, [35.0, 571.0, 120.0], 150.0, ang,
                                 np.radians([180.0, 0.0, 0.0])))
    t_bar = np.arange(ang.size) * 0.01
    # the controller logs at its own rate (2 ms), the bar at 10 ms
    t_log = np.arange(5 * ang.size) * 0.002
    q_log = np.column_stack([np.interp(t_log, t_bar, q[:, k]) for k in range(6)])
    dev_um = 20.0 * np.cos(2 * ang)
    monkeypatch.chdir(tmp_path)
    Path("ballbar_export.csv").write_text(
        "time_s,angle_deg,deviation_um\n"
        + "".join(f"{t!r},{a!r},{d!r}\n" for t, a, d in zip(
            t_bar.tolist(), np.degrees(ang).tolist(), dev_um.tolist(), strict=True)))
    Path("controller_log.csv").write_text(
        "time_s," + ",".join(f"j{k}" for k in range(1, 7)) + "\n"
        + "".join(f"{t!r}," + ",".join(repr(v) for v in row) + "\n"
                  for t, row in zip(t_log.tolist(), q_log.tolist(), strict=True)))
    exec(compile(_snippet("controller-log"), str(GUIDE), "exec"), {})
    data = read_circle_csv("P01.csv")
    assert data.meta.name == "P01" and data.meta.nominal_length_mm == 150.0
    assert np.allclose(data.deviation_mm, dev_um / 1000.0, atol=1e-15)
    # joints re-sampled at the bar's times: every bar time is on the log's grid (to
    # rounding, 1e-17 s), so the re-sampled joints are the logged ones
    assert np.abs(data.joints_deg - q).max() < 1e-9
