"""The report's standard figures: :mod:`dbbcal.plots.figures` (functions of plain numpy
data that only draw), under the name the report and its users import them by."""

from dbbcal.plots.figures import *  # noqa: F403
from dbbcal.plots.figures import __all__  # noqa: F401
