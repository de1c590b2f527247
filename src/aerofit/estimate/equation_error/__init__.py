"""Equation error ("Athena"): principal-component spline regression of reconstructed coefficients.

``design``       what both regressions share: maneuver data, design blocks, the residual pass
``regression``   the estimator (:class:`EquationError`), the in-memory group design, Theil statistics per fit
``stepwise``     automatic term selection and knot checks
``tsqr``         the streamed (tall-skinny QR) form of the same regression, in process or on Dask
``increments``   a frozen base model plus configuration increments fitted group by group
``band``         the band of the band-limited fit chosen from the data's noise spectrum
"""

from __future__ import annotations

from .band import BandChoice, choose_band
from .increments import ConfigurationIncrement, IncrementWorkflowResult, fit_group, fit_groups, group_data
from .regression import EquationError, EquationErrorResult, ManeuverData, maneuver_data
from .stepwise import compare_structures, stepwise, suggest_knots

__all__ = ["BandChoice", "ConfigurationIncrement", "EquationError", "EquationErrorResult", "IncrementWorkflowResult",
           "ManeuverData", "choose_band", "compare_structures", "fit_group", "fit_groups", "group_data", "maneuver_data",
           "stepwise", "suggest_knots"]
