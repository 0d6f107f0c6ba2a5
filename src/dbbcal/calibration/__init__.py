"""Identification and compensation: observation models, identifiability, solvers,
joint-command correction, and calibration campaigns (see ``docs/method.md``).

Submodules are imported on use; the main entry points are
:func:`dbbcal.calibration.campaign.read_campaign`,
:func:`dbbcal.calibration.identify.calibrate_campaign` and
:func:`dbbcal.calibration.compensate.compensate_program`.
"""
