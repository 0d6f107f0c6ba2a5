"""The identifiability section of a report: which parameters the campaign determines,
the singular values against the rank tolerance, the relations of the others."""

from __future__ import annotations

from pathlib import Path

from dbbcal.report import figures as F

__all__ = ["add_identifiability_section"]


def add_identifiability_section(rep, ident: dict, robot, figdir: Path, written: dict) -> None:
    """Add the section to ``rep`` from the results.json ``identifiability`` dict ``ident``;
    the figure goes to ``figdir`` and its path into ``written``."""
    rep.add_heading("Identifiability")
    identifiable = list(ident.get("identifiable", []))
    considered = identifiable + list(ident.get("unidentifiable", []))
    ordered = [n for n in robot.param_names if n in considered]
    ok = [n in set(identifiable) for n in ordered]
    tol = ident.get("tolerance") or {}
    sv = [float(v) for v in ident.get("singular_values") or [] if v is not None]
    tol_abs = None
    if sv and isinstance(tol, dict) and tol.get("rtol") is not None:
        tol_abs = float(tol["rtol"]) * max(sv)
    title = (f"Identifiability: structural rank {ident.get('rank', '?')} "
             f"({ident.get('considered', 'parameters')})")
    fig = F.identifiability_figure(ordered, ok, sv or None, tol_abs, title=title)
    written["identifiability"] = F.save_figure(fig, figdir / "identifiability.png", force=True)
    rep.add_figure(written["identifiability"],
                   caption="Singular values of the scaled Jacobian (dashed: rank tolerance) "
                   "and the identifiable parameters")
    kv = {"considered": ident.get("considered", ""),
          "structural rank (combinations the campaign determines)": ident.get("rank"),
          "condition number": ident.get("condition_number")
          if ident.get("condition_number") is not None else "not defined (nothing identifiable)",
          "a basis of the structural rank (pivoted parameters)": ", ".join(identifiable)
          or "-",
          "not identifiable (held at nominal)": ", ".join(ident.get("unidentifiable", []))
          or "-",
          "set-up (nuisance) parameters": len(ident.get("nuisance", []))}
    held = list(ident.get("nuisance_unidentifiable") or [])
    if held:
        kv["set-up parameters held at nominal"] = (
            f"{len(held)}: " + ", ".join(held[:6]) + (", ..." if len(held) > 6 else ""))
    if isinstance(tol, dict) and tol.get("reason"):
        kv["rank tolerance"] = tol["reason"]
    obs_idx = ident.get("observability") or {}
    if obs_idx:
        kv["observability indices"] = ", ".join(
            f"{k} {v:.4g}" for k, v in obs_idx.items() if isinstance(v, int | float))
    rep.add_key_values(kv)
    if ident.get("relations"):
        rows = [[k, " ".join(f"{c:+.4g}*{n}" for n, c in v.items()) or "0"]
                for k, v in ident["relations"].items()]
        rep.add_table(["parameter", "acts as (combination of identifiable parameters)"], rows,
                      caption="Related parameters: their errors are absorbed by these "
                      "combinations")
