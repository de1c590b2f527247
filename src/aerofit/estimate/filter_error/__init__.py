"""Filter error: maximum likelihood with process and measurement noise.

``nonlinear``  on aerofit's 6-DOF simulation: the Kalman filter on the simulator with gust
               states, behind ``OutputErrorEstimator(method="filter-error")``

Linear state-space models:

``model``      :class:`LinearModel`, the model as named derivatives in A, B, C, D (and biases),
               its exact discretization and simulation
``riccati``    the steady-state Kalman gain for a given innovation covariance
``estimator``  :class:`FilterErrorEstimator`: output error (K = 0) and filter error, the R
               relaxation, the F–R constraint, Cramér–Rao standard errors
``result``     :class:`FilterErrorResult` (the shared result vocabulary, F, R, innovations, JSON)
"""

from __future__ import annotations

from .estimator import FilterErrorEstimator, fit_filter_error
from .model import LinearModel, discretize, process_noise_covariance
from .result import FEIteration, FilterErrorResult
from .riccati import Gain, steady_state_gain

__all__ = ["FEIteration", "FilterErrorEstimator", "FilterErrorResult", "Gain", "LinearModel", "discretize",
           "fit_filter_error", "process_noise_covariance", "steady_state_gain"]
