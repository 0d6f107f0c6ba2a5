"""The calibration report's section on pose data and on each kind of reading: renders the
outcomes it is given (:mod:`dbbcal.workflow.pose_outcomes`), computes nothing."""

from __future__ import annotations

__all__ = ["add_kinds_section", "add_pose_section"]


def _um(v) -> str:
    return "" if v is None else f"{1e3 * v:.1f}"


def add_kinds_section(rep, kinds: dict, weights: dict | None) -> None:
    """The residual RMS of each kind of reading, on its own (and a mixed campaign's
    weights)."""
    if not kinds:
        return
    rep.add_heading("Residuals by kind of reading")
    rows = [[k, v["readings"], _um(v["before"]), _um(v["after"]), _um(v.get("held_out"))]
            for k, v in kinds.items()]
    rep.add_table(["kind", "readings", "RMS before (µm)", "RMS after, in sample (µm)",
                   "RMS held out (µm)"], rows,
                  caption="Each kind of reading on its own (different instruments are never "
                          "pooled into one figure); held out: under the cross-validation "
                          "folds, pose data only")
    if weights:
        rep.add_table(["noise group", "sigma (µm)"],
                      [[g, _um(s)] for g, s in weights.items()],
                      caption="A mixed campaign's weights: each group by its own noise, "
                              "measured on a first fit (docs/method.md)")


def add_pose_section(rep, poses, tool_points: dict) -> None:
    """Per pose set and station: 3-D errors before, after and held out, the station's
    placement; the tool points' nominal and identified values."""
    if not poses:
        return
    rep.add_heading("Pose data")
    rows = []
    for p in poses:
        d = p.to_json_dict()
        b, a, h = d["error_3d_before_mm"], d["error_3d_after_mm"], d["error_3d_held_out_mm"]
        rows.append([p.pose_set, p.station or "-", p.frame, p.instrument,
                     _um(p.noise_mm), d["poses"], d["points_measured"],
                     f"{_um(b['mean'])} / {_um(b['max'])}", f"{_um(a['mean'])} / {_um(a['max'])}",
                     "" if h is None else f"{_um(h['mean'])} / {_um(h['max'])}"])
    rep.add_table(["pose set", "station", "frame", "instrument", "noise (µm)", "poses",
                   "points", "3-D error before, mean / max (µm)",
                   "after, in sample (µm)", "held out (µm)"], rows,
                  caption="Before: the nominal model, the station fitted; held out: each "
                          "pose predicted by the fold that left it out, its station fitted "
                          "on the training poses")
    placed = [p.to_json_dict() for p in poses if p.instrument_from_base is not None]
    if placed:
        rep.add_table(["pose set", "station", "x, y, z (mm)", "roll, pitch, yaw (deg)"],
                      [[d["pose_set"], d["station"],
                        ", ".join(f"{v:.3f}" for v in d["station_placement"]["xyz_mm"]),
                        ", ".join(f"{v:.4f}" for v in d["station_placement"]["rpy_deg"])]
                       for d in placed],
                      caption="Station placements (instrument <- robot base: p_instrument = "
                              "R p_base + t, R = Rz(yaw) Ry(pitch) Rx(roll)); the rigid "
                              "placement of the robot the data leave free is set to the "
                              "nominal's (the gauge)")
    if tool_points:
        rep.add_table(["tool point", "nominal (mm)", "identified (mm)", "std (µm)"],
                      [[n, ", ".join(f"{v:.3f}" for v in t["nominal_mm"]),
                        ", ".join(f"{v:.4f}" for v in t["identified_mm"]),
                        ", ".join("-" if s is None else f"{1e3 * s:.1f}" for s in t["std_mm"])]
                       for n, t in tool_points.items()],
                      caption="Tool points in the robot file's tool frame (its [tool] held): "
                              "calibrated_robot.toml carries them as [tool_points]")
