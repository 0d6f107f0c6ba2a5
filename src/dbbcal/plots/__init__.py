"""Figures as functions of plain arrays (numpy in, a matplotlib Figure on its own Agg
canvas out): the report's standard figures (:mod:`dbbcal.plots.figures`), the
interferometer figure (:mod:`dbbcal.plots.line_figures`) and their style and PNG/SVG
encoding (:mod:`dbbcal.plots.style`). They only draw: they import nothing of dbbcal
but the errors, file helpers, safe names and the polar plot of
:mod:`dbbcal.metrology.polar_plot`, so the result objects of the workflow
(``plot_*`` methods) and the report both use them.
"""
