"""Workflow: what a calibration means for each circle and set-up (computed here, rendered
by :mod:`dbbcal.report`)."""
