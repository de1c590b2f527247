"""Data compatibility (flight-path reconstruction) by output error.

The accelerometers (moved to the CG) and the gyros drive the strapdown kinematic equations
(:mod:`._kinematics`): ground velocity in NED axes, attitude, altitude.  From the integrated
states the model predicts what the other sensors should read, and the sensor errors, the wind
and the initial states are estimated by weighted least squares on the differences (output
error, measurement-noise covariance re-estimated between solver runs, as in SIDPAC *dcmp* and
Jategaonkar ch. 10).

Sensor-error model (every bias is *measured − true*):

============  ===========================================================================
accelerometer ``a_m = a_cg + b_a``  (``b_ax, b_ay, b_az`` [m/s²]); ``a_cg`` from the IMU by
              :func:`~aerofit.preprocess.airdata.accel_to_cg`
gyro          ``ω_m = ω + b_ω``  (``b_p, b_q, b_r`` [rad/s])
α vane        ``α_vane,m(t) = (1 + k_alpha)·α_vane(t − τ) + b_alpha``; ``α_vane = atan(w_s/u_s)``,
              ``v_s = v_air + ω × r_vane`` (boom position correction for the rotation rates)
β vane        ``β_vane,m = (1 + k_beta)·asin(v_s/|v_s|) + b_beta``
airspeed      ``V_m = (1 + k_V)·|v_air + ω × r_pitot| + b_V``
attitude      ``φ_m = φ + b_phi`` (likewise θ, ψ)
ground vel.   ``v_N,m = v_N`` … (GPS/INS, channels ``vn ve vd``); altitude ``h_m = h``
============  ===========================================================================

Air-relative velocity ``v_air = C_be (v_ground − W)``, ``W = (w_n, w_e, w_d)`` the constant wind
(velocity of the air mass over the ground, NED) of a block: several maneuvers of one block
are fitted together, sharing the sensor errors and the wind, each with its own initial states
(``vn0 ve0 vd0 phi0 theta0 psi0 h0``).  The heading-change turn is what separates the wind
from the airspeed and flow-angle errors; without ground-velocity channels the wind is not
observable and is held at zero (the result says so).

Longitudinal-only records (none of ``p r ay beta beta_vane``, :mod:`aerofit.preprocess.axes`)
need ``ax az q theta``: the integration takes ``p = r = 0`` and ``ay = 0`` (their biases are not
estimated), the roll attitude zero without a ``phi`` output, and, without a ``psi`` output, the
heading as the direction of the initial air-relative ground velocity (zero sideslip puts the
horizontal air velocity along the heading), so that ``vn ve`` still give the track and the
ground speed; the horizontal wind is then held (no heading to tell it from), and the airspeed
bias takes up the along-track wind.  Each maneuver's notes say what was taken as zero or held;
docs/FORMATS.md ("Longitudinal-only records") has the rules.

Time skew (option ``time_skew``): output ``y`` with parameter ``tau_y`` reads at ``t`` the
value at ``t − tau_y``.

Turbulence (option ``wind_variation``): in turbulent air the vanes and the pitot see the gust
velocity, which a constant wind cannot explain.  Its low-frequency part is the dangerous one: a
directionally stable aircraft turns into a slow side gust, so the gust sideslip correlates
with the kinematic sideslip and biases the vane scale factors by many standard errors.  With
the option, each listed wind component of each maneuver is the block wind plus a cubic
B-spline in time (knots every ``wind_knot_spacing`` seconds), whose coefficients are estimated
with a zero-mean Gaussian prior of standard deviation ``wind_variation_sigma`` (the turbulence
intensity): a maximum a-posteriori estimate, i.e. pseudo-observations ``c/σ_w`` appended to
the residuals.  It is the smoothing counterpart of a filter-error (Kalman) treatment of
turbulence with a Gauss–Markov wind, at the cost of a few dozen linear parameters per
maneuver, whose Jacobian columns are exact and cheap (the wind only enters the air data, not
the integration).  The intensity can be left to the data (option ``estimate_wind_sigma``:
empirical Bayes, an EM step on σ_w between solver runs): in calm air it shrinks to a few cm/s
and the splines stop costing precision (under a loose prior they trade against the airspeed
bias and inflate its standard error).  Gust content faster than the knot spacing stays in the
residuals; the vane scale factors are then determined by the maneuver's own faster sideslip
and angle-of-attack motion.

Gusts in the short-period band are the other danger: the aircraft responds to them, so the gust
angle of attack correlates with the kinematic one at the frequencies that carry the vane scale
factor and time skew, and no wind spline slow enough to leave the maneuver alone can follow
them (the fitted α-vane time skew comes out long).  Option ``instrumented`` fits chosen
outputs by instrumental variables (Söderström & Stoica, *System Identification*, ch. 8): each
maneuver's residual of such an output is projected onto the span of the *instruments*,
measured open-loop control inputs and their delayed copies over a few seconds (the linear
responses to the controls), which the gust does not drive.  The estimate then rests on the
control-driven motion alone; the projected residual's Jacobian rows are the projected ones,
the noise levels, fit statistics and the coloured-residual covariance (``(PS)ᵀR(PS)``, ``R``
from the unprojected residual) use the residual before projection.  Slow cubic B-splines
(``instrument_slow_spacing``) are part of the span: the residual's slow content is what ties
the wind splines and the vane biases (in a banked turn the α vane sees the horizontal wind),
and the wind splines already deal with slow gusts.
A closed-loop input (a pilot correcting the gust) is not a valid instrument.

Determinability (option ``hold_undetermined``, on by default): the calibration estimates only
what the maneuvers determine.  A parameter whose standard error exceeds ``determinability``
(0.5) times its plausible range (:attr:`ParameterInfo.plausible`), or that carries most of such
a direction of the covariance, or of the singular direction when the condition number exceeds
``max_condition``, is held at zero, named in :attr:`Calibration.undetermined`, and the block
refitted (one parameter at a time, worst first).  The case it is for: a block flown at one
heading (a steady-heading sideslip) estimates the airspeed bias only against the along-track
wind, through the little pitch motion there is, and an airspeed bias applied with a standard
error larger than itself shifts q̄ and with it every coefficient.

Standard errors are Cramér–Rao bounds from the weighted Jacobian, by default corrected for
coloured residuals (Morelli & Klein, AIAA 95-3499): ``M⁻¹ Sᵀ R S M⁻¹`` with the
biased residual autocorrelation ``R`` per output and maneuver, plus the contribution of the
noise on the measured inputs, which output error otherwise ignores (the gyro noise integrates
into an attitude random walk that biases the gyro-bias estimates well beyond the
conventional bound): propagated through the linearised estimator by Monte-Carlo draws.

Filter error (option ``method = "filter-error"``, :mod:`.compatibility_filter`): the same model
and parameters, the gust a Gauss–Markov state of an extended Kalman filter, estimated by maximum
likelihood on its innovations; with no process noise it is this output-error fit.

The solver is pluggable: any callable ``solver(fun, x0, jac, *, x_scale, max_nfev)`` returning
an object with ``x``, ``success`` and ``message`` (``nfev`` optional), the protocol of
:mod:`aerofit.estimate.solvers.lm`.  The default, :func:`~aerofit.estimate.solvers.lm.normal_solver`,
is Levenberg–Marquardt on the normal equations, which it receives accumulated maneuver by
maneuver (a solver with the attribute ``uses_normal_equations = True`` is called with
``normal=``), so the dense weighted Jacobian is never formed;
:func:`~aerofit.estimate.solvers.lm.scipy_solver` (SciPy's MINPACK LM, a QR factorisation of that
dense Jacobian every iteration) gives the same estimates at a higher cost.
"""

from __future__ import annotations

import dataclasses
import logging
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy import fft as sp_fft
from scipy.interpolate import BSpline, CubicSpline
from scipy.linalg import solve_triangular
from scipy.signal import fftconvolve
from threadpoolctl import threadpool_limits

from ..aircraft import Aircraft
from ..atmosphere import G0
from ..errors import DataError, SchemaError, suggest
from ..estimate.solvers.lm import SolverResult as SolverResult
from ..estimate.solvers.lm import _arrow_cholesky_solve as _arrow_cholesky_solve
from ..estimate.solvers.lm import normal_solver
from ..estimate.solvers.lm import scipy_solver as scipy_solver
from ..estimate.vocabulary import status_word, vocabulary_json
from ..frames import body_velocity, euler_to_dcm, euler_to_quat, wrap_angle
from ..records import Channel, Maneuver, TimeHistory
from . import _kinematics as _kin
from .axes import body_rates, longitudinal_only, zero_states_note
from .differentiate import DerivMethod
from .inputs import constants_of
from .loading import weight_and_balance
from .pipeline import AT_CG, accelerations_at_cg, flow_angle_channels, sensor_offset, stability_channels
from .smoothing import fourier_smooth

log = logging.getLogger(__name__)

STAGE = "compatibility"

OUTPUTS = ("V", "alpha_vane", "beta_vane", "phi", "theta", "psi", "vn", "ve", "vd", "h")
OUTPUT_UNITS = {"V": "m/s", "alpha_vane": "rad", "beta_vane": "rad", "phi": "rad", "theta": "rad", "psi": "rad",
                "vn": "m/s", "ve": "m/s", "vd": "m/s", "h": "m"}
_SIGMA0 = {"V": 0.5, "alpha_vane": 0.003, "beta_vane": 0.003, "phi": 0.003, "theta": 0.003, "psi": 0.005,
           "vn": 0.2, "ve": 0.2, "vd": 0.2, "h": 2.0}
_GROUND = ("vn", "ve", "vd")
# floor of the estimated gust intensity (option estimate_wind_sigma) [m/s]: in calm air the EM
# steps shrink it towards zero only geometrically, and a prior this tight already pins the splines
_PRIOR_SIGMA_MIN = 0.01
# floors of the re-estimated noise std: a noise-free channel (e.g. altitude computed from a
# smooth static pressure) must not outweigh the others through model details it cannot see
_SIGMA_MIN = {"V": 0.02, "alpha_vane": 1e-4, "beta_vane": 1e-4, "phi": 1e-4, "theta": 1e-4, "psi": 1e-4,
              "vn": 0.01, "ve": 0.01, "vd": 0.01, "h": 0.5}


@dataclass(frozen=True)
class ParameterInfo:
    unit: str
    typical: float  # scale for the solver and finite differences
    description: str
    needs: tuple[str, ...] = ()  # outputs that make it observable (any of)
    # half-width of the values an instrument (or the air mass) plausibly has, |value| <= plausible:
    # the scale of the determinability rule (option hold_undetermined); None: not subject to it
    plausible: float | None = None


SENSOR_PARAMETERS: dict[str, ParameterInfo] = {
    "b_ax": ParameterInfo("m/s**2", 0.05, "x accelerometer bias", plausible=0.5),
    "b_ay": ParameterInfo("m/s**2", 0.05, "y accelerometer bias", plausible=0.5),
    "b_az": ParameterInfo("m/s**2", 0.05, "z accelerometer bias", plausible=0.5),
    "b_p": ParameterInfo("rad/s", 0.002, "roll-rate gyro bias", plausible=0.02),
    "b_q": ParameterInfo("rad/s", 0.002, "pitch-rate gyro bias", plausible=0.02),
    "b_r": ParameterInfo("rad/s", 0.002, "yaw-rate gyro bias", plausible=0.02),
    "k_alpha": ParameterInfo("1", 0.01, "alpha vane scale factor (upwash)", ("alpha_vane",), plausible=0.5),
    "b_alpha": ParameterInfo("rad", 0.005, "alpha vane bias", ("alpha_vane",), plausible=0.05),
    "k_beta": ParameterInfo("1", 0.01, "beta vane scale factor (sidewash)", ("beta_vane",), plausible=0.5),
    "b_beta": ParameterInfo("rad", 0.005, "beta vane bias", ("beta_vane",), plausible=0.05),
    "k_V": ParameterInfo("1", 0.01, "airspeed scale factor", ("V",), plausible=0.1),
    "b_V": ParameterInfo("m/s", 0.5, "airspeed bias", ("V",), plausible=3.0),
    "b_phi": ParameterInfo("rad", 0.003, "roll attitude bias", ("phi",), plausible=0.05),
    "b_theta": ParameterInfo("rad", 0.003, "pitch attitude bias", ("theta",), plausible=0.05),
    "b_psi": ParameterInfo("rad", 0.003, "heading bias", ("psi",), plausible=0.05),
    "w_n": ParameterInfo("m/s", 1.0, "wind toward north", _GROUND, plausible=30.0),
    "w_e": ParameterInfo("m/s", 1.0, "wind toward east", _GROUND, plausible=30.0),
    "w_d": ParameterInfo("m/s", 1.0, "wind downward", _GROUND, plausible=5.0),
}
IC_PARAMETERS: dict[str, ParameterInfo] = {
    "vn0": ParameterInfo("m/s", 1.0, "initial north ground speed"),
    "ve0": ParameterInfo("m/s", 1.0, "initial east ground speed"),
    "vd0": ParameterInfo("m/s", 1.0, "initial down ground speed"),
    "phi0": ParameterInfo("rad", 0.01, "initial roll attitude"),
    "theta0": ParameterInfo("rad", 0.01, "initial pitch attitude"),
    "psi0": ParameterInfo("rad", 0.01, "initial heading"),
    "h0": ParameterInfo("m", 1.0, "initial altitude", ("h",)),
}
# spline coefficients of the within-maneuver wind deviation, named "dw_n@3[M01]"
WIND_VARIATION_PARAMETERS: dict[str, ParameterInfo] = {
    "dw_n": ParameterInfo("m/s", 0.5, "north wind deviation (B-spline coefficient)"),
    "dw_e": ParameterInfo("m/s", 0.5, "east wind deviation (B-spline coefficient)"),
    "dw_d": ParameterInfo("m/s", 0.5, "down wind deviation (B-spline coefficient)"),
}
_WIND = ("w_n", "w_e", "w_d")
DEFAULT_ESTIMATE = ("b_ax", "b_ay", "b_az", "b_p", "b_q", "b_r", "k_alpha", "b_alpha", "k_beta", "b_beta", "b_V",
                    "w_n", "w_e")
REQUIRED = ("ax", "ay", "az", "p", "q", "r", "phi", "theta", "psi")
#: What a longitudinal-only record (:mod:`aerofit.preprocess.axes`) needs: p, r, ay are zero, phi and psi optional.
LON_REQUIRED = ("ax", "az", "q", "theta")
#: Inputs whose bias is estimated only when some maneuver of the block records them.
_INPUT_BIASES = {"b_ay": "ay", "b_p": "p", "b_r": "r"}
HEADING_STEP = ("data compatibility: a record with lateral channels (p, r, ay, beta) needs the heading; a "
                "longitudinal-only record (none of them) runs without it, its heading the air-relative ground track")


def parameter_info(name: str) -> ParameterInfo:
    base = name.split("[", 1)[0]
    if base in SENSOR_PARAMETERS:
        return SENSOR_PARAMETERS[base]
    if base in IC_PARAMETERS:
        return IC_PARAMETERS[base]
    if base.split("@", 1)[0] in WIND_VARIATION_PARAMETERS:
        return WIND_VARIATION_PARAMETERS[base.split("@", 1)[0]]
    if base.startswith("tau_") and base[4:] in OUTPUTS:
        return ParameterInfo("s", 0.01, f"time skew of {base[4:]}", (base[4:],), plausible=0.3)
    allowed = list(SENSOR_PARAMETERS) + [f"tau_{o}" for o in OUTPUTS]
    raise SchemaError(f"unknown compatibility parameter {base!r}{suggest(base, allowed)}")


# a solver of the aerofit.estimate.solvers.lm family (normal_solver, scipy_solver, ...)
Solver = Callable[..., Any]


@dataclass(frozen=True)
class CompatibilityOptions:
    """Settings of :func:`calibrate`.

    Method
        method : ``"output-error"`` (default): the integrated kinematics and a constant (or
            spline) wind fitted by weighted least squares (module docstring);
            ``"filter-error"``: the gust is a Gauss–Markov state of an extended Kalman filter
            and the parameters are estimated by maximum likelihood on its innovations, the
            smoothed gust becoming the wind history (:mod:`.compatibility_filter`).  The options
            below apply to both except ``wind_variation`` and the instrumental-variable ones
            (ignored by filter error, with a note), ``colored_residuals``, ``input_noise`` and
            ``max_nfev`` (output error only) and the ``gust_*`` ones (filter error only).
        gust_components : wind components (``w_n w_e w_d``) that carry a gust state (filter error).
        gust_sigma : gust standard deviation [m/s] per component, the starting value when
            *estimate_gust_sigma*; 0 with *estimate_gust_sigma* off: no process noise (filter
            error is then output error).
        gust_time_constant : correlation time [s] of the first-order Gauss–Markov gust, about the
            Dryden scale length over the airspeed.
        gust_scale_length : with a length [m], each maneuver's correlation time is this length over
            its mean measured airspeed (frozen turbulence, Dryden ``L/V``) instead of
            *gust_time_constant*.
        estimate_gust_sigma : estimate the gust intensities (maximum-likelihood Newton steps between
            the Gauss–Newton runs, like the noise levels' relaxation); off: *gust_sigma* held.

    What is estimated
        estimate : sensor parameters to estimate (names in :data:`SENSOR_PARAMETERS`); parameters
            whose outputs are absent are dropped with a note.
        fixed : values of parameters held (not estimated; sensor parameters and time skews
            ``tau_<output>``); unlisted held parameters are 0.
        per_maneuver : estimated parameters that get one value per maneuver instead of per block.
        outputs : outputs fitted (default: those of :data:`OUTPUTS` present; ``h`` only when there
            is no ``vd``: pressure altitude is not geometric altitude, the GPS vertical speed is
            the better vertical reference; a longitudinal-only record without ``vn ve`` leaves
            ``psi`` out: nothing else there depends on the heading).
        time_skew : outputs whose time skew is estimated (parameters ``tau_<output>``).
        initial : starting values of estimated parameters.

    Solver and statistics
        noise_iterations : solver runs, with the measurement-noise levels re-estimated from the
            residuals between them (fewer when the levels settle within 2 %).
        max_nfev : residual evaluations allowed per solver run.
        colored_residuals : correct the standard errors for residuals that are not white (the
            module docstring); off: the conventional Cramér–Rao bounds.
        input_noise, input_noise_draws : add the effect of the accelerometer and gyro noise, which
            output error otherwise treats as exact, estimated from that many simulated noise
            sequences (the noise levels from the Fourier smoother's residual).
        max_condition : largest condition number of the weighted Jacobian (columns scaled to unit
            length) accepted; above it some parameter combinations are not determined by the data
            and the calibration fails, naming the parameters of the weakest one (unless
            *hold_undetermined* holds a parameter of it, below).
        hold_undetermined : estimate only what the maneuvers determine.  After the fit, an
            estimated parameter that has a plausible range (:attr:`ParameterInfo.plausible`: the
            sensor errors, the wind, the time skews) is *not determined* when its standard error
            exceeds ``determinability × plausible``, or when it dominates (carries at least half
            of, in units of the plausible ranges) a direction of the covariance whose standard
            error exceeds that fraction, or, when the scaled Jacobian's condition number exceeds
            *max_condition*, the weakest direction of the information matrix.  The worst such
            parameter is held at zero (its null value) and the block refitted, until none is
            left; each one is named in :attr:`Calibration.undetermined` (standard error,
            threshold, the estimate it had) and in the notes, and never applied.  Parameters
            given in *fixed* are never estimated and so never touched.  Off: every listed
            parameter is estimated and applied however poorly determined.
        determinability : the fraction of the plausible range above which a standard error means
            "not determined" (0.5: a uniform prior over ``±plausible`` has a standard deviation of
            0.58 × plausible, so such an estimate says little more than the prior does).
        g : gravitational acceleration of the kinematic integration [m/s²].
        accel_at : where the accelerometer channels are: ``"imu"`` (moved to the CG with the
            aircraft's ``imu`` location), ``"cg"`` (used as they are), ``"auto"`` (moved unless
            already marked as moved, or no ``imu`` location is known).
        lever_arm_rates : the rates of the sensors' lever-arm terms ω × r (vanes and pitot away
            from the CG): ``"measured"`` (the gyros), ``"smoothed"`` (the gyros through the
            Fourier smoother, Wiener cut-off), ``"auto"`` (smoothed for filter error, measured
            for output error).  Read at a time skew by cubic spline, white gyro noise has a
            variance that depends on the skew's fraction of the sample interval, so the
            likelihood rises and falls with it: with the filter's gain near one on the vanes the
            skews' fits stopped in the local minima (docs/FILTER_ERROR.md).  The attitude always
            integrates the measured rates.

    Turbulence (module docstring)
        wind_variation : wind components (``w_n w_e w_d``) that vary within each maneuver, as
            cubic B-splines in time about the block wind.
        wind_knot_spacing : seconds between the splines' knots; gust content faster than this
            stays in the residuals.
        wind_variation_sigma : prior std of each spline coefficient [m/s], the assumed gust
            intensity (the starting value when it is estimated).
        estimate_wind_sigma : estimate the prior std (the gust intensity) per wind component from
            the data instead of holding ``wind_variation_sigma``: an EM step between solver runs,
            ``σ² = mean(c² + posterior variance)`` over the block's spline coefficients
            (empirical Bayes; up to ``noise_iterations + 6`` solver runs).  The estimates are in
            the result's notes.
        wind_scale_length : with a length [m], the coefficients are correlated as Dryden
            turbulence of that scale length is (frozen turbulence at the maneuver's mean
            airspeed, the transverse correlation function ``σ² e^(−ξ)(1 − ξ/2)``,
            ``ξ = V|Δt|/L``); None: independent.

    Instrumental variables (module docstring)
        instrumented : outputs fitted by instrumental variables, e.g. ``("alpha_vane",)``: their
            residuals are projected, per maneuver, onto the span of the instruments below, a
            constant, and slow cubic B-splines.
        instruments : measured control channels (e.g. ``("de",)``) whose delayed copies are the
            instruments of every instrumented output; they must be open-loop inputs (a pilot
            correcting the gust is not independent of it).
        output_instruments : instruments per instrumented output, overriding *instruments* for the
            outputs it names, e.g. ``{"alpha_vane": ["de"]}``.  Give each output the controls that
            drive it strongly: an instrument that drives an output only weakly adds dimensions in
            which the gust residual and the gust-driven motion still meet, and with many weak
            instruments an instrumental-variable estimate slides back towards the ordinary one
            (Söderström & Stoica, ch. 8; Bound, Jaeger & Baker 1995).  A control left out of an
            output's instruments no longer informs that output's parameters.
        instrument_memory, instrument_step : each instrument is delayed by 0 … memory seconds in
            steps of step seconds: the span then holds the linear responses to the controls over
            that memory.  The memory is about the short-period settling time: shorter misses
            part of the response, longer adds dimensions the gust also fills.
        instrument_slow_spacing : knot spacing [s] of the slow B-splines in the span (None: none).
            They keep the residual's slow content, below the short-period band, in the fit: it is
            what ties the wind splines and the vane biases, which without it come out biased.
    """

    estimate: tuple[str, ...] = DEFAULT_ESTIMATE
    fixed: Mapping[str, float] = field(default_factory=dict)
    per_maneuver: tuple[str, ...] = ()
    outputs: tuple[str, ...] | None = None
    time_skew: tuple[str, ...] = ()
    initial: Mapping[str, float] = field(default_factory=dict)
    noise_iterations: int = 4  # solver runs with the noise covariance re-estimated between them
    max_nfev: int = 100  # per solver run
    colored_residuals: bool = True
    input_noise: bool = True  # add the effect of accelerometer/gyro noise (errors in the inputs)
    input_noise_draws: int = 100
    max_condition: float = 1e9  # of the weighted Jacobian; above: parameters not identifiable
    hold_undetermined: bool = True  # hold (at zero) and name what the data do not determine
    determinability: float = 0.5  # std above this fraction of the plausible range: not determined
    g: float = G0
    accel_at: Literal["auto", "imu", "cg"] = "auto"
    lever_arm_rates: Literal["auto", "measured", "smoothed"] = "auto"
    wind_variation: tuple[str, ...] = ()
    wind_knot_spacing: float = 3.0
    wind_variation_sigma: float = 0.5
    estimate_wind_sigma: bool = False
    wind_scale_length: float | None = None
    instrumented: tuple[str, ...] = ()
    instruments: tuple[str, ...] = ()
    output_instruments: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    instrument_memory: float = 1.5  # about the short-period settling time
    instrument_step: float = 0.25
    instrument_slow_spacing: float | None = 3.0
    method: Literal["output-error", "filter-error"] = "output-error"
    gust_components: tuple[str, ...] = ("w_n", "w_e", "w_d")
    gust_sigma: float = 0.3
    gust_time_constant: float = 5.0
    gust_scale_length: float | None = None
    estimate_gust_sigma: bool = True

    def __post_init__(self) -> None:
        if self.lever_arm_rates not in ("auto", "measured", "smoothed"):
            raise SchemaError(f"compatibility option lever_arm_rates must be 'auto', 'measured' or 'smoothed', got "
                              f"{self.lever_arm_rates!r}")
        if self.method not in ("output-error", "filter-error"):
            raise SchemaError(f"unknown compatibility method {self.method!r}"
                              f"{suggest(str(self.method), ('output-error', 'filter-error'))}; allowed: "
                              "output-error, filter-error")
        for w in self.gust_components:
            if w not in _WIND:
                raise SchemaError(f"unknown gust_components component {w!r}{suggest(w, _WIND)}; allowed: {list(_WIND)}")
        if not (np.isfinite(self.gust_time_constant) and self.gust_time_constant > 0):
            raise SchemaError(f"compatibility option gust_time_constant must be a positive number, got "
                              f"{self.gust_time_constant!r}")
        if self.gust_scale_length is not None and not (np.isfinite(self.gust_scale_length)
                                                       and self.gust_scale_length > 0):
            raise SchemaError(f"compatibility option gust_scale_length must be a positive length [m] or absent, got "
                              f"{self.gust_scale_length!r}")
        if not (np.isfinite(self.gust_sigma) and self.gust_sigma >= 0):
            raise SchemaError(f"compatibility option gust_sigma must be a number >= 0, got {self.gust_sigma!r}")
        if self.gust_sigma == 0 and self.estimate_gust_sigma and self.gust_components:
            raise SchemaError("compatibility option gust_sigma = 0 cannot be estimated (the steps are in ln σ): give "
                              "a positive starting value, or set estimate_gust_sigma = false")
        for w in self.wind_variation:
            if w not in _WIND:
                raise SchemaError(f"unknown wind_variation component {w!r}{suggest(w, _WIND)}; allowed: {list(_WIND)}")
        for k in ("wind_knot_spacing", "wind_variation_sigma", "wind_scale_length", "instrument_memory",
                  "instrument_step", "instrument_slow_spacing", "determinability"):
            v = getattr(self, k)
            if v is None and k in ("wind_scale_length", "instrument_slow_spacing"):
                continue
            if not (np.isfinite(v) and v > 0):
                raise SchemaError(f"compatibility option {k} must be a positive number, got {v!r}")
        for n in (*self.estimate, *self.fixed, *self.initial):
            parameter_info(n)
        for o, ch in self.output_instruments.items():
            if isinstance(ch, str):  # tuple("de") would silently become ("d", "e")
                raise SchemaError(f"output_instruments[{o!r}] must be a list of control channels, e.g. [{ch!r}]; "
                                  f"got the string {ch!r}")
            if o not in self.instrumented:
                raise SchemaError(f"output_instruments names {o!r}, which is not in instrumented "
                                  f"{list(self.instrumented)}")
        for o in self.instrumented:
            if not self.instruments_of(o):
                raise SchemaError(f"compatibility option instrumented needs instruments for {o!r} (measured "
                                  "control channels, e.g. instruments = ['de'] or output_instruments = "
                                  f"{{'{o}': ['de']}})")
        for o in (*(self.outputs or ()), *self.time_skew, *self.instrumented):
            if o not in OUTPUTS:
                raise SchemaError(f"unknown compatibility output {o!r}{suggest(o, OUTPUTS)}; allowed: {list(OUTPUTS)}")
        for n in self.per_maneuver:
            if n not in self.estimate:
                raise SchemaError(f"per_maneuver parameter {n!r} is not in estimate {list(self.estimate)}")

    def instruments_of(self, output: str) -> tuple[str, ...]:
        """The instrument channels of an instrumented *output*."""
        return tuple(self.output_instruments.get(output, self.instruments))

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["fixed"] = dict(self.fixed)
        d["initial"] = dict(self.initial)
        d["output_instruments"] = {o: list(c) for o, c in self.output_instruments.items()}
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CompatibilityOptions:
        names = {f.name for f in dataclasses.fields(cls)}
        for k in d:
            if k not in names:
                raise SchemaError(f"unknown compatibility option {k!r}{suggest(k, names)}")
        kw = dict(d)
        for k in ("estimate", "per_maneuver", "time_skew", "outputs", "wind_variation", "instrumented", "instruments",
                  "gust_components"):
            if kw.get(k) is not None:
                kw[k] = tuple(kw[k])
        if kw.get("output_instruments") is not None:
            oi = kw["output_instruments"]
            if not isinstance(oi, Mapping):
                raise SchemaError("compatibility option output_instruments must map outputs to lists of control "
                                  f"channels, e.g. {{'alpha_vane': ['de']}}; got {oi!r}")
            kw["output_instruments"] = {str(o): c if isinstance(c, str) else tuple(c) for o, c in oi.items()}
        return cls(**kw)


@dataclass(frozen=True)
class Calibration:
    """A calibration record: sensor errors, wind and initial states of one block, with statistics.

    ``names/values/std`` cover the estimated parameters (per-maneuver ones named
    ``"b_ax[M01]"``); ``std`` is the coloured-residual-corrected Cramér–Rao bound when the option
    is on, ``std_white`` the conventional one.  ``held`` lists the sensor parameters not
    estimated and the values used.  When ``success`` is False the values are the starting
    values, the statistics NaN, and :func:`apply_calibration` leaves data uncorrected.
    ``names``, ``values``, ``std``, ``cov``, ``success``, ``status`` and ``message`` are the
    shared result vocabulary of :mod:`aerofit.estimate.vocabulary`.

    ``undetermined`` names the parameters the option ``hold_undetermined`` held at zero because
    the maneuvers did not determine them (they are in ``held`` too, at 0): name → ``reason``,
    ``estimate`` and ``std`` (the fit that found it, parameter units), ``plausible`` (the range's
    half-width), ``threshold`` (``determinability × plausible``) and, for a weak direction,
    ``direction`` (its standard error in plausible-range units, or the condition number).

    ``method`` is the option ``method`` that produced it; ``filter`` (filter error only,
    :mod:`.compatibility_filter`) holds the gust model (``gust_time_constant``, ``gust_sigma`` per
    component), the measurement-noise std ``R_std``, the largest diagonal element of the gain
    product ``kc_max`` and, per maneuver and air-data output, the innovation statistics
    (``normalized_rms``, ``lag1_autocorrelation``, ``innovation_std``).
    """

    success: bool
    message: str
    maneuvers: tuple[str, ...]
    block: str
    names: tuple[str, ...]
    values: np.ndarray
    std: np.ndarray
    std_white: np.ndarray
    correlation: np.ndarray
    held: dict[str, float]
    noise_std: dict[str, float]
    fit: dict[str, dict[str, dict[str, float]]]
    nfev: int
    cost: float
    notes: tuple[str, ...] = ()
    options: dict[str, Any] = field(default_factory=dict)
    # maneuver id -> {"degree", "knots", "components": {"w_n": {"coefficients", "std"}}}: the
    # within-maneuver wind deviation (option wind_variation), about the block wind
    wind_profiles: dict[str, Any] = field(default_factory=dict)
    # parameter -> why it was held at zero (option hold_undetermined): see the class docstring
    undetermined: dict[str, dict[str, Any]] = field(default_factory=dict)
    method: str = "output-error"
    filter: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for k in ("values", "std", "std_white", "correlation"):
            a = np.array(getattr(self, k), dtype=float, copy=True)
            a.setflags(write=False)
            object.__setattr__(self, k, a)

    def _idx(self, name: str) -> int | None:
        try:
            return self.names.index(name)
        except ValueError:
            return None

    def value(self, name: str, maneuver: str | None = None) -> float:
        """Value of a sensor parameter (estimated or held) for *maneuver* (block value by default)."""
        parameter_info(name)
        for key in ([f"{name}[{maneuver}]"] if maneuver else []) + [name]:
            i = self._idx(key)
            if i is not None:
                return float(self.values[i])
        per = [i for i, n in enumerate(self.names) if n.startswith(name + "[")]
        if per:  # per-maneuver parameter asked for a maneuver not fitted: block mean
            return float(np.mean(self.values[per]))
        return float(self.held.get(name, 0.0))

    def std_of(self, name: str) -> float:
        i = self._idx(name)
        return float(self.std[i]) if i is not None else 0.0

    def sensor_values(self, maneuver: str | None = None) -> dict[str, float]:
        """Every sensor parameter (and skew) with the value used for *maneuver*."""
        keys = list(SENSOR_PARAMETERS) + sorted({n.split("[")[0] for n in (*self.names, *self.held)
                                                 if n.startswith("tau_")})
        return {k: self.value(k, maneuver) for k in keys}

    def estimates(self) -> dict[str, tuple[float, float]]:
        """Estimated parameters: name → (value, std)."""
        return {n: (float(v), float(s)) for n, v, s in zip(self.names, self.values, self.std, strict=True)}

    @property
    def cov(self) -> np.ndarray:
        """Covariance of the estimates (``names`` order), ``correlation · std stdᵀ``: the shared
        result vocabulary's ``cov`` (NaN when the calibration failed)."""
        a = self.correlation * np.outer(self.std, self.std)
        a.setflags(write=False)
        return a

    @property
    def status(self) -> str:
        """``"converged"`` or ``"failed"`` (the shared result vocabulary's ``status``)."""
        return status_word(self.success)

    @property
    def wind(self) -> tuple[float, float, float]:
        return (self.value("w_n"), self.value("w_e"), self.value("w_d"))

    def wind_history(self, t: np.ndarray, maneuver: str | None = None) -> np.ndarray:
        """NED wind [m/s] at times *t* (n, 3): the block wind plus *maneuver*'s estimated
        deviation where the calibration has one (held at its end values outside the record)."""
        t = np.asarray(t, dtype=float)
        W = np.tile(np.array(self.wind, dtype=float), (t.size, 1))
        prof = self.wind_profiles.get(maneuver or "")
        if prof:
            knots = np.asarray(prof["knots"], dtype=float)
            k = int(prof.get("degree", 3))
            tc = np.clip(t, knots[k], knots[-k - 1])
            for i, c in enumerate(_WIND):
                comp = prof["components"].get(c)
                if comp:
                    W[:, i] += BSpline(knots, np.asarray(comp["coefficients"], dtype=float), k)(tc)
        return W

    def _repr_html_(self) -> str:
        """Jupyter: the estimated sensor parameters ± σ (each to the second significant digit of
        its σ, with its unit), the held and undetermined ones counted and named, the fit."""
        from ..htmlrepr import result_html
        from ..numformat import estimate

        def unit(n: str) -> str:
            try:
                return parameter_info(n).unit
            except SchemaError:
                return ""

        rows = [[n, *estimate(float(self.values[i]), float(self.std[i])), unit(n)] for i, n in enumerate(self.names)]
        stats: list[tuple[str, Any]] = [("block", self.block or "-"), ("maneuvers", len(self.maneuvers)),
                                        ("status", self.status), ("message", self.message)]
        if self.undetermined:
            stats.append(("held as not determined", ", ".join(sorted(self.undetermined))))
        if self.held:
            stats.append(("held (not estimated)", len(self.held)))
        return result_html(f"calibration of block {self.block or '-'}", ["parameter", "value ± σ", "unit"], rows, stats)

    def summary(self) -> str:
        head = f"calibration of block {self.block or '-'} ({len(self.maneuvers)} maneuvers, {self.method}): "
        head += "converged" if self.success else f"FAILED: {self.message}"
        lines = [head]
        for n, v, s in zip(self.names, self.values, self.std, strict=True):
            base = n.split("[")[0]
            if base in IC_PARAMETERS:
                continue
            info = parameter_info(n)
            lines.append(f"  {n:<16} {v: .6g} ± {s:.3g} {info.unit}   {info.description}")
        for n, v in self.held.items():
            if n in self.undetermined:
                lines.append(f"  {n:<16} {v: .6g} (held: not determined, {self.undetermined[n]['reason']})")
            else:
                lines.append(f"  {n:<16} {v: .6g} (held)")
        if self.noise_std:
            lines.append("  noise std: " + ", ".join(f"{k}={v:.3g}" for k, v in self.noise_std.items()))
        if self.wind_profiles:
            rms = {c: float(np.sqrt(np.mean(np.concatenate(
                [np.square(p["components"][c]["coefficients"]) for p in self.wind_profiles.values()
                 if c in p["components"]])))) for c in _WIND
                if any(c in p["components"] for p in self.wind_profiles.values())}
            lines.append(f"  wind variation in {len(self.wind_profiles)} maneuvers, rms of the spline coefficients: "
                         + ", ".join(f"{c}={v:.3g} m/s" for c, v in rms.items()))
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe record (for the database's calibration table)."""
        return {
            "success": self.success, "message": self.message, "maneuvers": list(self.maneuvers), "block": self.block,
            "parameters": {n: {"value": float(v), "std": float(s), "std_white": float(w), "unit": parameter_info(n).unit}
                           for n, v, s, w in zip(self.names, self.values, self.std, self.std_white, strict=True)},
            "correlation": self.correlation.tolist(), "held": dict(self.held), "noise_std": dict(self.noise_std),
            "fit": self.fit, "nfev": self.nfev, "cost": self.cost, "notes": list(self.notes), "options": self.options,
            "wind_profiles": self.wind_profiles, "undetermined": {k: dict(v) for k, v in self.undetermined.items()},
            "method": self.method, "filter": self.filter,
            # the shared result vocabulary's keys not above; "status" is left out: the pipeline
            # rejects implausible calibrations by setting "success" in this record afterwards
            **{k: v for k, v in vocabulary_json(self.names, self.values, self.std, self.cov, self.success,
                                                self.status, self.message).items()
               if k in ("names", "values", "std", "cov")},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Calibration:
        pars = d["parameters"]
        names = tuple(pars)

        def col(key: str) -> np.ndarray:
            return np.array([np.nan if pars[n][key] is None else pars[n][key] for n in names], dtype=float)

        corr = np.array(d.get("correlation") or np.eye(len(names)), dtype=float).reshape(len(names), len(names))
        return cls(bool(d["success"]), str(d["message"]), tuple(d["maneuvers"]), str(d.get("block", "")), names,
                   col("value"), col("std"), col("std_white"), corr, dict(d.get("held", {})),
                   dict(d.get("noise_std", {})), dict(d.get("fit", {})), int(d.get("nfev", 0)),
                   float(d["cost"]) if d.get("cost") is not None else float("nan"), tuple(d.get("notes", ())),
                   dict(d.get("options", {})), dict(d.get("wind_profiles", {})),
                   {k: dict(v) for k, v in (d.get("undetermined") or {}).items()},
                   str(d.get("method", "output-error")), dict(d.get("filter") or {}))


# ------------------------------------------------------------------------------------------
@dataclass
class _Prepared:
    id: str
    t: np.ndarray
    acc: np.ndarray  # (n, 3) measured specific force at the CG
    omega: np.ndarray  # (n, 3) measured rates
    r_alpha: np.ndarray
    r_beta: np.ndarray
    r_pitot: np.ndarray
    z: dict[str, np.ndarray]  # measured outputs (NaN = missing sample)
    input_sigma: np.ndarray = field(default_factory=lambda: np.zeros(6))  # noise std of ax ay az p q r
    # (n, 3) the rates Fourier-smoothed (Wiener cut-off), for the sensors' lever-arm terms ω × r
    # (option lever_arm_rates; None: the measured rates)
    omega_smooth: np.ndarray | None = None
    wind_knots: np.ndarray | None = None  # knot vector of the wind-deviation B-splines (option wind_variation)
    wind_basis: np.ndarray | None = None  # (n, nb) their values at the samples
    # instrumented output -> (n, r) orthonormal basis of its instruments' span
    instrument_bases: dict[str, np.ndarray] = field(default_factory=dict)
    # a longitudinal-only record (preprocess.axes): the inputs taken as zero (their biases not applied),
    # the initial states held (value), and whether the heading is the direction of the air-relative
    # initial ground velocity (no psi fitted: zero sideslip puts the track along the heading)
    zero_inputs: tuple[str, ...] = ()
    held_ics: dict[str, float] = field(default_factory=dict)
    heading_from_track: bool = False

    @property
    def instrumented(self) -> tuple[str, ...]:
        """Outputs whose residuals are projected onto their instruments' span."""
        return tuple(self.instrument_bases)

    def project(self, o: str, x: np.ndarray) -> np.ndarray:
        """*x* (residual or Jacobian rows of output *o*) projected onto the instruments' span
        when *o* is instrumented, else *x* itself."""
        Q = self.instrument_bases.get(o)
        if Q is None:
            return x
        return np.asarray(Q @ (Q.T @ x))


WIND_SPLINE_DEGREE = 3


def dryden_prior_whitener(knots: np.ndarray, sigma: float, scale_length: float, V: float) -> np.ndarray:
    """``L⁻¹`` of the prior covariance ``K = LLᵀ`` of the wind-spline coefficients: Dryden's
    transverse correlation ``σ² e^(−ξ)(1 − ξ/2)``, ``ξ = V|Δt|/L``, between the coefficients'
    Greville abscissae (where each coefficient acts), a 1e-6 relative nugget for conditioning."""
    k = WIND_SPLINE_DEGREE
    nb = knots.size - k - 1
    g = np.array([knots[j + 1:j + k + 1].mean() for j in range(nb)])
    xi = V * np.abs(g[:, None] - g[None, :]) / scale_length
    K = sigma**2 * np.exp(-xi) * (1.0 - 0.5 * xi) + 1e-6 * sigma**2 * np.eye(nb)
    c = np.linalg.cholesky(K)
    return np.asarray(solve_triangular(c, np.eye(nb), lower=True))


def wind_spline(t: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Cubic B-spline knot vector over ``[t0, t1]`` with interior knots about every *spacing*
    seconds, and the basis values at *t* (n, nb); the bases sum to 1 at every sample."""
    k = WIND_SPLINE_DEGREE
    n_int = max(1, int(round((t[-1] - t[0]) / spacing)))
    knots = np.concatenate([np.full(k, t[0]), np.linspace(t[0], t[-1], n_int + 1), np.full(k, t[-1])])
    basis = BSpline.design_matrix(np.clip(t, t[0], t[-1]), knots, k).toarray()
    return knots, np.ascontiguousarray(basis)


def _prepare(data: Maneuver | TimeHistory, aircraft: Aircraft, opt: CompatibilityOptions, notes: list[str]) -> _Prepared:
    th = data.data if isinstance(data, Maneuver) else data
    mid = data.id if isinstance(data, Maneuver) else (th.name or "maneuver")
    lon = longitudinal_only(th)
    if lon:
        th.require(list(LON_REQUIRED), needed_by="data compatibility")
    else:
        th.require([c for c in REQUIRED if c != "psi"], needed_by="data compatibility")
        th.require(["psi"], needed_by=HEADING_STEP)
    cg = weight_and_balance(th, aircraft, constants_of(data)).cg
    acc, _ = accelerations_at_cg(th, aircraft, cg, accel_at=opt.accel_at, notes=notes)
    omega = body_rates(th) if lon else np.column_stack([th["p"], th["q"], th["r"]])
    for arr, what in ((acc, "accelerometer"), (omega, "rate gyro")):
        if not np.all(np.isfinite(arr)):
            raise DataError(f"{mid}: {what} channels have unrepaired dropouts; the kinematic integration needs them "
                            "complete (preprocess with a larger max_gap, or split the maneuver)")
    outs = opt.outputs if opt.outputs is not None else tuple(o for o in OUTPUTS if o in th and not (o == "h" and "vd" in th))
    if opt.outputs is not None:
        th.require(list(outs), needed_by="data compatibility outputs")
    lon_plan = _longitudinal_plan(th, mid, outs, opt.outputs is not None, notes) if lon else None
    if lon_plan is not None:
        outs = lon_plan[0]
    z = {o: np.array(th[o], dtype=float) for o in outs}
    def offset(name: str, used: bool) -> np.ndarray:
        r = sensor_offset(aircraft, name, cg, notes if used else None)
        return np.array(np.broadcast_to(r, (th.n, 3)), dtype=float)  # writable: one kernel signature

    u = np.column_stack([acc, omega])
    smooth = [fourier_smooth(u[:, i], th.dt) if th.n >= 8 else None for i in range(6)]
    sig_u = np.array([f.noise_std if f is not None else 0.0 for f in smooth])
    smoothed = opt.lever_arm_rates == "smoothed" or (opt.lever_arm_rates == "auto" and opt.method == "filter-error")
    omega_smooth = (np.column_stack([f.values if f is not None else u[:, 3 + i] for i, f in enumerate(smooth[3:])])
                    if smoothed else None)
    by_channels: dict[tuple[str, ...], np.ndarray] = {}  # outputs with the same instruments share a basis
    bases = {}
    for o in opt.instrumented:
        if o in outs:
            ch = opt.instruments_of(o)
            if ch not in by_channels:
                by_channels[ch] = instrument_basis(th, mid, opt, notes, output=o)
            bases[o] = by_channels[ch]
    if lon_plan is not None:
        sig_u[[1, 3, 5]] = 0.0  # ay, p, r: zero, not measured
    prep = _Prepared(mid, np.array(th.t), np.ascontiguousarray(acc), np.ascontiguousarray(omega),
                     offset("alpha_vane", "alpha_vane" in outs), offset("beta_vane", "beta_vane" in outs),
                     offset("pitot", False), z, sig_u, instrument_bases=bases,
                     omega_smooth=None if omega_smooth is None else np.ascontiguousarray(omega_smooth))
    if lon_plan is not None:
        prep.zero_inputs = ("ay", "p", "r")
        prep.held_ics = lon_plan[1]
        prep.heading_from_track = lon_plan[2]
    return prep


def _longitudinal_plan(th: TimeHistory, mid: str, outs: tuple[str, ...], explicit: bool,
                       notes: list[str]) -> tuple[tuple[str, ...], dict[str, float], bool]:
    """Outputs, held initial states and heading of a longitudinal-only maneuver (:mod:`.axes`).

    The kinematics run with ``p = r = 0`` and ``ay = 0``: the attitude keeps its initial roll
    and heading.  Without a ``phi`` output the roll attitude is zero (``phi0`` held at 0).  The
    sideslip is zero too, so the horizontal air velocity lies along the heading: without a
    ``psi`` output the heading is the direction of the initial air-relative ground velocity
    (``vn0 − w_n``, ``ve0 − w_e``), and ``vn``, ``ve`` fix it as the ground track; with neither
    ``vn``, ``ve`` nor a fitted ``psi`` nothing fixes a direction: the initial ground velocity
    is taken due north (``ve0`` held at 0; a measured ``psi`` then informs nothing else and is
    not fitted unless ``outputs`` names it).
    """
    outs = tuple(outs)
    ground = "vn" in outs and "ve" in outs
    dropped = ""
    if "psi" in outs and not ground and not explicit:
        outs = tuple(o for o in outs if o != "psi")
        dropped = ("; psi not fitted: with no lateral motion and no horizontal ground velocity (vn, ve) nothing "
                   "depends on the heading")
    held: dict[str, float] = {}
    if "phi" not in outs:
        held["phi0"] = 0.0
    track = "psi" not in outs
    if track and not ground:
        held["ve0"] = 0.0
    heading = ("heading from psi" if not track else
               "heading = direction of the air-relative ground track (vn, ve)" if ground else
               "no heading and no horizontal ground velocity: the kinematics run due north (ve0 held at 0)")
    notes.append(f"{mid}: " + zero_states_note(
        "kinematic integration and vane position correction"
        + ("; roll attitude phi0 = 0 (no phi output)" if "phi0" in held else "") + "; zero sideslip", heading + dropped))
    return outs, held, track


def instrument_basis(th: TimeHistory, mid: str, opt: CompatibilityOptions, notes: list[str],
                     output: str | None = None) -> np.ndarray:
    """Orthonormal basis (n, r) of the span of a constant and each instrument channel (those of
    *output*, :meth:`CompatibilityOptions.instruments_of`; default ``opt.instruments``) delayed by
    0, step, … memory seconds (the first value held before the record starts): the linear
    responses to the controls over that memory; and the slow cubic B-splines of option
    ``instrument_slow_spacing``.  Columns that add less than 1e-8 of the largest singular value
    (a control held still) are left out."""
    channels = opt.instruments if output is None else opt.instruments_of(output)
    option = f"output_instruments[{output!r}]" if output in opt.output_instruments else "instruments"
    th.require(list(channels), needed_by=f"instrumental-variable data compatibility (option {option})")
    lags = np.unique(np.round(np.arange(0.0, opt.instrument_memory + 1e-9, opt.instrument_step) / th.dt).astype(int))
    cols = [np.ones(th.n)]
    for c in channels:
        u = np.array(th[c], dtype=float)
        ok = np.isfinite(u)
        if ok.sum() < 2:
            raise DataError(f"{mid}: instrument channel {c!r} has no valid samples; instrumental variables need "
                            "it (choose another instrument)")
        if not ok.all():  # an instrument only has to be independent of the errors: interpolating keeps that
            u = np.interp(th.t, th.t[ok], u[ok])
            notes.append(f"{mid}: instrument {c}: {int((~ok).sum())} missing samples interpolated")
        u = u - u[0]
        for lag in lags:
            cols.append(np.concatenate([np.zeros(min(lag, th.n)), u[:max(th.n - lag, 0)]]))
    if opt.instrument_slow_spacing is not None and th.n >= 8:
        cols += list(wind_spline(np.asarray(th.t, dtype=float), opt.instrument_slow_spacing)[1].T)
    Z = np.column_stack(cols)
    Z = Z / np.maximum(np.linalg.norm(Z, axis=0), 1e-300)
    U, sv, _ = np.linalg.svd(Z, full_matrices=False)
    r = int(np.sum(sv > 1e-8 * sv[0]))
    return np.ascontiguousarray(U[:, :r])


_COLUMN = {o: i for i, o in enumerate(OUTPUTS)}


def delayed(t: np.ndarray, y: np.ndarray, tau: float) -> np.ndarray:
    """``y(t − tau)``: cubic spline inside the record, end values held outside it.

    A cubic extrapolated past the ends of a noisy record runs away within a few samples
    (0.2 s of skew at 50 Hz is 10 of them), so the part of ``t − tau`` outside ``[t0, t1]``
    takes the first or last value instead.  Missing samples (NaN: an unrepaired dropout) are
    left out of the spline and stay missing in the result.
    """
    ts = t - tau
    ok = np.isfinite(y)
    if ok.all():
        return np.asarray(CubicSpline(t, y)(np.clip(ts, t[0], t[-1])))
    if ok.sum() < 4:
        return np.array(y, dtype=float)
    tk = t[ok]
    out = np.asarray(CubicSpline(tk, y[ok])(np.clip(ts, tk[0], tk[-1])))
    out[~ok] = np.nan
    return out


_OUTPUT_ERRORS: dict[str, tuple[str | None, str]] = {
    "V": ("k_V", "b_V"), "alpha_vane": ("k_alpha", "b_alpha"), "beta_vane": ("k_beta", "b_beta"),
    "phi": (None, "b_phi"), "theta": (None, "b_theta"), "psi": (None, "b_psi")}
# parameters that enter through the kinematic integration (the others act on the outputs only)
_INTEGRATED = frozenset(("b_ax", "b_ay", "b_az", "b_p", "b_q", "b_r", "w_n", "w_e", "w_d", *IC_PARAMETERS))


def _model_raw(prep: _Prepared, P: Mapping[str, float], g: float) -> np.ndarray:
    """Error-free outputs of the integrated kinematics, (n, 10) in :data:`OUTPUTS` order."""
    if prep.zero_inputs:  # inputs taken as zero carry no sensor bias
        zero = prep.zero_inputs
        acc = prep.acc - np.array([P["b_ax"], 0.0 if "ay" in zero else P["b_ay"], P["b_az"]])
        om = prep.omega - np.array([0.0 if "p" in zero else P["b_p"], P["b_q"], 0.0 if "r" in zero else P["b_r"]])
    else:
        acc = prep.acc - np.array([P["b_ax"], P["b_ay"], P["b_az"]])
        om = prep.omega - np.array([P["b_p"], P["b_q"], P["b_r"]])
    psi0 = P["psi0"] if not prep.heading_from_track else float(np.arctan2(P["ve0"] - P["w_e"], P["vn0"] - P["w_n"]))
    quat0 = np.asarray(euler_to_quat(np.asarray(P["phi0"]), np.asarray(P["theta0"]), np.asarray(psi0)), dtype=float)
    v0 = np.array([P["vn0"], P["ve0"], P["vd0"]])
    W = np.empty((prep.t.size, 3))
    W[:] = (P["w_n"], P["w_e"], P["w_d"])
    if prep.wind_basis is not None:
        nb = prep.wind_basis.shape[1]
        for i, c in enumerate(("n", "e", "d")):
            coef = np.array([P.get(f"dw_{c}@{j}", 0.0) for j in range(nb)])
            if coef.any():
                W[:, i] += prep.wind_basis @ coef
    return np.asarray(_kin.outputs(prep.t, acc, om, v0, quat0, float(P.get("h0", 0.0)), float(g), W, prep.r_alpha,
                                   prep.r_beta, prep.r_pitot, lever_arm_rates(prep, om)))


def lever_arm_rates(prep: _Prepared, om: np.ndarray) -> np.ndarray:
    """The rates of the sensors' lever arms ω × r for the bias-corrected measured rates *om*: the
    smoothed ones with the same biases removed where option ``lever_arm_rates`` asks for them
    (:attr:`_Prepared.omega_smooth`), else *om*."""
    if prep.omega_smooth is None:
        return om
    return np.ascontiguousarray(om + (prep.omega_smooth - prep.omega))


def _delay(t: np.ndarray, Y: np.ndarray, tau: float) -> np.ndarray:
    """Columns of *Y* read with skew *tau* (as :func:`delayed`, compiled kernel)."""
    if t.size < 4:
        return np.column_stack([delayed(t, Y[:, j], tau) for j in range(Y.shape[1])]) if Y.shape[1] else Y
    return np.asarray(_kin.spline_delay(t, np.ascontiguousarray(Y), float(tau), False)[0])


def _sensor_outputs(prep: _Prepared, P: Mapping[str, float], Y: np.ndarray) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for o in prep.z:
        y = Y[:, _COLUMN[o]]
        if o in _OUTPUT_ERRORS:
            k, b = _OUTPUT_ERRORS[o]
            y = (1.0 + P[k]) * y + P[b] if k else y + P[b]
        tau = P.get(f"tau_{o}", 0.0)
        if tau:
            y = _delay(prep.t, y[:, None], tau)[:, 0]
        out[o] = y
    return out


def simulate_outputs(prep: _Prepared, P: Mapping[str, float], g: float = G0) -> dict[str, np.ndarray]:
    """Model outputs of one maneuver for parameter values *P* (sensor errors and initial states)."""
    return _sensor_outputs(prep, P, _model_raw(prep, P, g))


def _residuals_of(prep: _Prepared, y: Mapping[str, np.ndarray], outputs: Sequence[str],
                  project: bool = True) -> dict[str, np.ndarray]:
    """Measured minus model per output; instrumented outputs projected (unless *project* is False)."""
    res = {}
    for o in outputs:
        d = prep.z[o] - y[o]
        if o == "psi":
            d = wrap_angle(d)
        res[o] = np.where(np.isfinite(prep.z[o]), d, 0.0)  # missing samples carry no information
        if project:
            res[o] = prep.project(o, res[o])
    return res


class _Problem:
    """The output-error problem of one block.

    Residuals are evaluated per maneuver; the Jacobian is kept as one dense block per
    maneuver over that maneuver's columns (shared parameters + its own initial states and
    per-maneuver parameters), *unweighted*, so that a change of the noise weights between
    solver runs does not need a new one (the last one is cached with its parameter vector).
    Columns of the output-only parameters (scale factors, biases, skews) are analytic, the
    others (inputs, wind, initial states) forward differences of the integration; those of the
    wind-deviation spline coefficients (*wv*, per maneuver) are the wind columns times the
    basis.  Their Gaussian prior adds pseudo-residuals ``L⁻¹c`` after the data rows, one
    group per maneuver and component (*priors*: maneuver index, component → ``L⁻¹`` with
    ``LLᵀ`` the prior covariance of its coefficients; default independent, std
    *prior_sigma*).
    """

    def __init__(self, preps: list[_Prepared], shared: list[str], own: list[str], ics: list[list[str]],
                 held: dict[str, float], outputs: list[str], g: float, wv: list[list[str]] | None = None,
                 prior_sigma: float = 1.0,
                 priors: Mapping[tuple[int, str], np.ndarray] | None = None) -> None:
        self.preps = preps
        self.shared = shared
        self.own = own
        self.ics = ics
        self.held = held
        self.outputs = outputs
        self.g = g
        names = list(shared)
        self.idx: list[list[int]] = []
        self.keys: list[list[str]] = []
        wv = wv or [[] for _ in preps]
        for m, p in enumerate(preps):
            loc = [f"{n}[{p.id}]" for n in own + ics[m] + wv[m]]
            self.idx.append(list(range(len(shared))) + list(range(len(names), len(names) + len(loc))))
            self.keys.append(shared + own + ics[m] + wv[m])
            names += loc
        self.names = names
        # (indices, L⁻¹) per maneuver and wind component
        self.priors: list[tuple[np.ndarray, np.ndarray]] = []
        self.prior_components: list[str] = []  # wind component of each prior group
        self.prior_sigma = {c: float(prior_sigma) for c in ("n", "e", "d")}
        for m in range(len(preps)):
            for comp in ("n", "e", "d"):
                ix = np.array([self.idx[m][c] for c, k in enumerate(self.keys[m]) if k.startswith(f"dw_{comp}@")],
                              dtype=np.intp)
                if ix.size:
                    Li = (priors or {}).get((m, comp))
                    self.priors.append((ix, np.eye(ix.size) / float(prior_sigma) if Li is None else np.asarray(Li)))
                    self.prior_components.append(comp)
        self.sigma = {o: _SIGMA0[o] for o in outputs}
        self.rows: list[list[tuple[str, slice]]] = []
        start = 0
        for p in preps:
            rr = []
            for o in outputs:
                if o in p.z:
                    rr.append((o, slice(start, start + p.t.size)))
                    start += p.t.size
            self.rows.append(rr)
        self.n_res = start
        self.nfev = 0
        self._res_cache: dict[bytes, list[dict[str, np.ndarray]]] = {}
        self._jac_cache: tuple[bytes, list[np.ndarray]] | None = None
        self._lives: list[list[np.ndarray]] = [[] for _ in preps]  # of the cached Jacobian
        self._gram_cache: tuple[bytes, list[list[tuple[np.ndarray, np.ndarray]]]] | None = None

    def reestimate_prior_sigma(self, theta: np.ndarray, cov: np.ndarray) -> dict[str, float]:
        """One EM step for the wind-spline prior's standard deviation, per wind component:
        ``σ² ← Σ (|L₁⁻¹c|² + tr(L₁⁻¹ P L₁⁻ᵀ)) / K`` over the component's coefficient groups, with
        ``L₁⁻¹`` the whitener of unit σ (the prior's correlation), ``c`` the estimate and ``P`` its
        posterior covariance (*cov*, the inverse of the normal matrix); the priors are rescaled.
        Returns the new σ per component."""
        acc: dict[str, list[float]] = {}
        for (ix, Li), comp in zip(self.priors, self.prior_components, strict=True):
            L1 = Li * self.prior_sigma[comp]
            w = L1 @ theta[ix]
            a = acc.setdefault(comp, [0.0, 0.0])
            a[0] += float(w @ w + np.trace(L1 @ cov[np.ix_(ix, ix)] @ L1.T))
            a[1] += ix.size
        new = {c: max(float(np.sqrt(v / k)), _PRIOR_SIGMA_MIN) for c, (v, k) in acc.items()}
        self.priors = [(ix, Li * (self.prior_sigma[comp] / new[comp]))
                       for (ix, Li), comp in zip(self.priors, self.prior_components, strict=True)]
        self.prior_sigma.update(new)
        return new

    def params(self, theta: np.ndarray, m: int) -> dict[str, float]:
        P = {k: 0.0 for k in SENSOR_PARAMETERS}
        P.update(self.held)
        P.update(self.preps[m].held_ics)
        P.update({k: float(theta[i]) for k, i in zip(self.keys[m], self.idx[m], strict=True)})
        return P

    def _outs(self, m: int) -> list[str]:
        return [o for o, _ in self.rows[m]]

    def raw_residuals(self, theta: np.ndarray, m: int) -> dict[str, np.ndarray]:
        key = theta.tobytes()
        cached = self._res_cache.get(key)
        if cached is not None:
            return cached[m]
        p = self.preps[m]
        self.nfev += 1
        return _residuals_of(p, simulate_outputs(p, self.params(theta, m), self.g), self._outs(m))

    def unprojected_residuals(self, theta: np.ndarray, m: int) -> dict[str, np.ndarray]:
        """Residuals of maneuver m with the instrumented outputs not projected (noise levels,
        fit statistics, the residual autocorrelation)."""
        p = self.preps[m]
        if not p.instrumented:
            return self.raw_residuals(theta, m)
        self.nfev += 1
        return _residuals_of(p, simulate_outputs(p, self.params(theta, m), self.g), self._outs(m), project=False)

    def all_raw_residuals(self, theta: np.ndarray) -> list[dict[str, np.ndarray]]:
        key = theta.tobytes()
        if key not in self._res_cache:
            res = [self.raw_residuals(theta, m) for m in range(len(self.preps))]
            self._res_cache = {key: res}  # only the last point is kept
        return self._res_cache[key]

    def row_weights(self, m: int) -> np.ndarray:
        n = self.preps[m].t.size
        return np.concatenate([np.full(n, 1.0 / self.sigma[o]) for o, _ in self.rows[m]]) if self.rows[m] else np.zeros(0)

    def weighted(self, theta: np.ndarray, m: int) -> np.ndarray:
        res = self.raw_residuals(theta, m)
        return np.concatenate([res[o] / self.sigma[o] for o, _ in self.rows[m]]) if self.rows[m] else np.zeros(0)

    def fun(self, theta: np.ndarray) -> np.ndarray:
        res = self.all_raw_residuals(theta)
        return np.concatenate([np.concatenate([res[m][o] / self.sigma[o] for o, _ in self.rows[m]])
                               for m in range(len(self.preps)) if self.rows[m]]
                              + [Li @ theta[ix] for ix, Li in self.priors])

    # -- Jacobian ------------------------------------------------------------------------------
    def _raw_jacobian_block(self, theta: np.ndarray, m: int) -> np.ndarray:
        """d(raw residuals of maneuver m)/d(theta[idx[m]]), rows in ``rows[m]`` order."""
        p = self.preps[m]
        outs = self._outs(m)
        keys = self.keys[m]
        n = p.t.size
        B = np.zeros((n * len(outs), len(keys)), order="F")  # filled and read by columns
        if not outs:
            self._lives[m] = []
            return B
        P = self.params(theta, m)
        Y0 = _model_raw(p, P, self.g)
        self.nfev += 1
        cols = [_COLUMN[o] for o in outs]
        integ = [c for c, k in enumerate(keys) if k in _INTEGRATED]
        Y0c = Y0[:, cols]
        dYl = []
        for c in integ:
            j = self.idx[m][c]
            h = 1e-6 * max(abs(theta[j]), parameter_info(self.names[j]).typical)
            P2 = dict(P)
            P2[keys[c]] += h
            dYl.append((_model_raw(p, P2, self.g)[:, cols] - Y0c) / h)
            self.nfev += 1
        # the wind enters each sample's air data alone: d y(t)/d c_j = d y(t)/d W · B_j(t), so the
        # spline columns need one difference per wind component, and only the air-data outputs
        # see them
        dW: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for comp in ("n", "e", "d"):
            wc = [c for c, k in enumerate(keys) if k.startswith(f"dw_{comp}@")]
            if not wc:
                continue
            assert p.wind_basis is not None
            P2 = dict(P)
            P2[f"w_{comp}"] += 1e-6
            self.nfev += 1
            js = np.array([int(keys[c].split("@")[1]) for c in wc])
            dW[comp] = ((_model_raw(p, P2, self.g)[:, cols] - Y0c) / 1e-6, np.array(wc), js)
        # d(raw outputs)/d(integrated parameters), (n, outputs, parameters)
        dY = np.stack(dYl, axis=2) if dYl else np.zeros((n, len(outs), 0))
        lives: list[np.ndarray] = []
        for i, o in enumerate(outs):
            ks, bs = _OUTPUT_ERRORS.get(o, (None, None))
            scale = 1.0 + P[ks] if ks else 1.0
            G = B[i * n:(i + 1) * n]  # filled with d y_o / d key (sign flipped at the end)
            G[:, integ] = scale * dY[:, i, :]
            live = list(integ)
            winds = [(scale * dy_dw[:, i], w_cols, w_js) for dy_dw, w_cols, w_js in dW.values() if np.any(dy_dw[:, i])]
            if ks in keys:
                G[:, keys.index(ks)] = Y0[:, _COLUMN[o]]
                live.append(keys.index(ks))
            tau_key = f"tau_{o}"
            tau = P.get(tau_key, 0.0)
            if winds and (not tau or n < 4):  # (a skewed output of >= 4 samples: below, shifted)
                assert p.wind_basis is not None
                for g_w, w_cols, w_js in winds:
                    G[:, w_cols] = g_w[:, None] * p.wind_basis[:, w_js]
                if tau:  # the slow delay below shifts them with the other columns
                    live += [int(c) for g_w, w_cols, w_js in winds for c in w_cols]
            if tau or tau_key in keys:
                if n >= 4:
                    # a wind-spline column is (dy/dW)(t)·B_j(t): delayed, (dy/dW)(t−τ)·B_j(t−τ),
                    # so only the three dy/dW columns go through the spline and the basis is
                    # evaluated at the shifted times (exact, and a few columns instead of ~100)
                    stack = np.ascontiguousarray(np.column_stack([G[:, live]] + [g_w for g_w, _, _ in winds]
                                                                 + [Y0[:, _COLUMN[o]]]))
                    val, der = _kin.spline_delay(p.t, stack, float(tau), True)
                    if tau:
                        G[:, live] = val[:, :len(live)]
                        if winds:
                            assert p.wind_knots is not None
                            Bt = BSpline.design_matrix(np.clip(p.t - tau, p.t[0], p.t[-1]), p.wind_knots,
                                                       WIND_SPLINE_DEGREE).toarray()
                            for c, (_, w_cols, w_js) in enumerate(winds):
                                G[:, w_cols] = val[:, len(live) + c][:, None] * Bt[:, w_js]
                    dtau = -scale * der[:, -1]
                else:  # too short for the compiled spline: difference the slow one
                    if tau:
                        G[:, live] = _delay(p.t, G[:, live], tau)
                    ht = 1e-6 * max(abs(tau), 0.01)
                    y0 = scale * Y0[:, _COLUMN[o]]
                    dtau = (delayed(p.t, y0, tau + ht) - delayed(p.t, y0, tau)) / ht
                if tau_key in keys:
                    G[:, keys.index(tau_key)] = dtau
            if bs in keys:
                G[:, keys.index(bs)] = 1.0
            # the columns this output can see (most outputs see few of the wind-spline ones):
            # sign, missing samples and projection on those alone
            written = set(integ) | {int(c) for _, w_cols, _ in winds for c in w_cols}
            written |= {keys.index(k) for k in (ks, tau_key, bs) if k in keys}
            cols_o = np.array(sorted(written), dtype=np.intp)
            np.negative(G, out=G)
            bad = ~np.isfinite(p.z[o])
            if bad.any():
                G[bad] = 0.0
            if o in p.instrumented:
                G[:] = p.project(o, G)
            lives.append(cols_o)
        self._lives[m] = lives
        return B

    def raw_jacobian_blocks(self, theta: np.ndarray) -> list[np.ndarray]:
        key = theta.tobytes()
        if self._jac_cache is None or self._jac_cache[0] != key:
            self._jac_cache = (key, [self._raw_jacobian_block(theta, m) for m in range(len(self.preps))])
        return self._jac_cache[1]

    def live_columns(self, theta: np.ndarray, m: int) -> list[np.ndarray]:
        """Per output of maneuver m (``rows[m]`` order), the columns of its Jacobian block that
        can be nonzero (the others are exactly zero)."""
        self.raw_jacobian_blocks(theta)
        return self._lives[m]

    def jacobian_blocks(self, theta: np.ndarray) -> list[np.ndarray]:
        """Weighted Jacobian blocks (rows of maneuver m, columns ``idx[m]``)."""
        return [B * self.row_weights(m)[:, None] for m, B in enumerate(self.raw_jacobian_blocks(theta))]

    def jac(self, theta: np.ndarray) -> np.ndarray:
        J = np.zeros((self.n_res + sum(ix.size for ix, _ in self.priors), theta.size))
        row0 = 0
        for m, B in enumerate(self.jacobian_blocks(theta)):
            J[row0:row0 + B.shape[0], self.idx[m]] = B
            row0 += B.shape[0]
        row = self.n_res
        for ix, Li in self.priors:
            J[row:row + ix.size, ix] = Li
            row += ix.size
        return J

    def _grams(self, theta: np.ndarray) -> list[list[tuple[np.ndarray, np.ndarray]]]:
        """``BᵀB`` of the unweighted Jacobian rows of each output of each maneuver over the
        columns that output depends on (cached): ``(columns, gram)``.  Most outputs do not see
        most parameters (attitudes and ground speeds do not see the wind-deviation splines, nor
        the vanes' scale factors), so the products are formed over the live columns only."""
        key = theta.tobytes()
        if self._gram_cache is None or self._gram_cache[0] != key:
            grams = []
            for m, B in enumerate(self.raw_jacobian_blocks(theta)):
                p = self.preps[m]
                n = p.t.size
                gm = []
                lives = self.live_columns(theta, m)
                for i, (o, _) in enumerate(self.rows[m]):
                    Bi = B[i * n:(i + 1) * n]
                    cand = lives[i]
                    Q = p.instrument_bases.get(o)
                    if Q is not None:
                        # projected rows Q Qᵀ G: their product is (QᵀG)ᵀ(QᵀG), through the
                        # instruments' few dimensions instead of the record's samples
                        H = Q.T @ Bi[:, cand]
                        gm.append((cand, H.T @ H))
                        continue
                    mag = np.abs(Bi[:, cand])
                    peak = mag.max(axis=0) if n else np.zeros(cand.size)
                    keep = peak > 0.0
                    live = cand[keep]
                    Bl = np.ascontiguousarray(Bi[:, live])
                    # row support of each column: below 1e-15 of its peak a column counts as
                    # zero (a delayed spline column decays by ~0.27 per sample past its support)
                    nz = mag[:, keep] > 1e-15 * peak[keep]
                    lo = np.argmax(nz, axis=0)
                    hi = n - np.argmax(nz[::-1], axis=0)
                    if np.sum(hi - lo) < 0.7 * n * live.size:  # sparse enough to pay off
                        gm.append((live, _kin.support_gram(Bl, lo.astype(np.int64), hi.astype(np.int64))))
                    else:
                        gm.append((live, _gram(Bl)))
                grams.append(gm)
            self._gram_cache = (key, grams)
        return self._gram_cache[1]

    def normal(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``JᵀJ``, ``Jᵀr`` and ``r`` (weighted), accumulated maneuver by maneuver and output by
        output (the products of the unweighted Jacobian are kept: new noise weights cost nothing)."""
        r = self.fun(theta)
        N = np.zeros((theta.size, theta.size))
        gr = np.zeros(theta.size)
        res = self.all_raw_residuals(theta)
        grams = self._grams(theta)
        for m, B in enumerate(self.raw_jacobian_blocks(theta)):
            ix = np.asarray(self.idx[m])
            n = self.preps[m].t.size
            Nm = np.zeros((ix.size, ix.size))
            gm = np.zeros(ix.size)
            for i, (o, _) in enumerate(self.rows[m]):
                w2 = 1.0 / self.sigma[o] ** 2
                live, G = grams[m][i]
                Nm[np.ix_(live, live)] += w2 * G
                gm[live] += w2 * (B[i * n:(i + 1) * n, live].T @ res[m][o])
            N[np.ix_(ix, ix)] += Nm
            gr[ix] += gm
        for ix, Li in self.priors:
            Kinv = Li.T @ Li
            N[np.ix_(ix, ix)] += Kinv
            gr[ix] += Kinv @ theta[ix]
        return N, gr, r


def _atb(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``AᵀB`` for tall, thin *A* and *B* (same rows), in row chunks.

    The chunks keep each product below OpenBLAS's threading threshold (m·n·k ≈ 2.6e5): on a
    busy machine a threaded product of a tall, thin matrix is many times slower than the
    single-threaded one (threads waiting for descheduled peers); in chunks it is as fast as the
    unthreaded one either way.
    """
    k = A.shape[1] * B.shape[1]
    step = max(64, 131072 // max(k, 1))
    N = np.zeros((A.shape[1], B.shape[1]))
    for s in range(0, A.shape[0], step):
        N += A[s:s + step].T @ B[s:s + step]
    return N


def _gram(B: np.ndarray) -> np.ndarray:
    """``BᵀB`` (see :func:`_atb`)."""
    return _atb(B, B)


def _fd_jacobian(prob: _Problem, theta: np.ndarray) -> np.ndarray:
    """Weighted Jacobian by forward differences of the whole model (reference for tests)."""
    J = np.zeros((prob.n_res, theta.size))
    row0 = 0
    for m in range(len(prob.preps)):
        P = prob.params(theta, m)
        r0 = np.concatenate([v / prob.sigma[o] for o, v in
                             _residuals_of(prob.preps[m], simulate_outputs(prob.preps[m], P, prob.g), prob._outs(m)).items()])
        rows = slice(row0, row0 + r0.size)
        for c, j in enumerate(prob.idx[m]):
            h = 1e-6 * max(abs(theta[j]), parameter_info(prob.names[j]).typical)
            P2 = dict(P)
            P2[prob.keys[m][c]] += h
            r1 = np.concatenate([v / prob.sigma[o] for o, v in
                                 _residuals_of(prob.preps[m], simulate_outputs(prob.preps[m], P2, prob.g),
                                               prob._outs(m)).items()])
            J[rows, j] = (r1 - r0) / h
        row0 += r0.size
    return J


def _initial_ics(p: _Prepared, P: Mapping[str, float], has_h: bool) -> dict[str, float]:
    z = p.z
    phi0 = float(z["phi"][0] - P.get("b_phi", 0.0)) if "phi" in z else 0.0
    th0 = float(z["theta"][0] - P.get("b_theta", 0.0)) if "theta" in z else 0.0
    psi0 = float(z["psi"][0] - P.get("b_psi", 0.0)) if "psi" in z else 0.0
    ic = {"phi0": phi0, "theta0": th0, "psi0": psi0}
    if all(k in z for k in _GROUND):
        for k in _GROUND:
            v = z[k][:5]
            ic[k + "0"] = float(np.mean(v[np.isfinite(v)]))
    else:
        V0 = float(z["V"][0]) if "V" in z else 100.0
        a0 = float(z["alpha_vane"][0]) if "alpha_vane" in z else 0.0
        b0 = float(z["beta_vane"][0]) if "beta_vane" in z else 0.0
        vb = body_velocity(np.asarray(V0), np.asarray(a0), np.asarray(b0))
        ve = euler_to_dcm(np.asarray(phi0), np.asarray(th0), np.asarray(psi0)).T @ vb
        ve = ve + np.array([P.get("w_n", 0.0), P.get("w_e", 0.0), P.get("w_d", 0.0)])
        ic.update(vn0=float(ve[0]), ve0=float(ve[1]), vd0=float(ve[2]))
    if has_h:
        ic["h0"] = float(z["h"][0])
    return ic


def _colored_covariance(J: np.ndarray, r: np.ndarray, blocks: list[slice], Minv: np.ndarray) -> np.ndarray:
    """Coloured-residual covariance from the dense Jacobian, a convolution per column (the former
    implementation; the reference of :func:`_colored_information` in the tests)."""
    A = np.zeros((J.shape[1], J.shape[1]))
    for sl in blocks:
        S = J[sl]
        v = r[sl]
        n = v.size
        if n < 2:
            continue
        Rv = np.correlate(v, v, "full") / n  # lags -(n-1)..(n-1), biased
        T = fftconvolve(S, Rv[:, None], mode="full", axes=0)[n - 1:2 * n - 1]
        A += S.T @ T
    return Minv @ A @ Minv


def _colored_information(prob: _Problem, theta: np.ndarray) -> np.ndarray:
    """``Σ Sᵀ R S`` over outputs and maneuvers (the middle of the coloured-residual covariance).

    ``S`` the weighted Jacobian rows of one output of one maneuver, ``R`` the Toeplitz matrix of
    that output's biased residual autocorrelation (lags −(n−1)…n−1, divided by n).  With both
    zero-padded to ``L ≥ 2n − 1`` the Toeplitz product is a circular one, diagonal in the
    Fourier basis: ``SᵀRS = Re(Ŝᴴ diag(|v̂|²/n) Ŝ)/L`` — one FFT per maneuver for all its
    outputs and columns, instead of a convolution per column (same result as
    :func:`_colored_covariance` to rounding).
    """
    A = np.zeros((theta.size, theta.size))
    for m, B in enumerate(prob.jacobian_blocks(theta)):
        n = prob.preps[m].t.size
        k = len(prob.rows[m])
        if n < 2 or k == 0:
            continue
        # the error's autocorrelation: for an instrumented output that of the residual before
        # its projection (the projected Jacobian rows carry the projection: (PS)ᵀR(PS))
        res = prob.unprojected_residuals(theta, m)
        rm = np.concatenate([res[o] / prob.sigma[o] for o, _ in prob.rows[m]])
        L = sp_fft.next_fast_len(2 * n - 1, real=True)
        Sh = sp_fft.rfft(B.reshape(k, n, -1), n=L, axis=1)  # (k, F, cols)
        vh = sp_fft.rfft(rm.reshape(k, n), n=L, axis=1)  # (k, F)
        w = np.full(Sh.shape[1], 2.0)
        w[0] = 1.0
        if L % 2 == 0:
            w[-1] = 1.0
        G = Sh * (np.abs(vh) * np.sqrt(w / (n * L)))[:, :, None]
        G2 = G.reshape(-1, G.shape[2])
        ix = np.asarray(prob.idx[m])
        A[np.ix_(ix, ix)] += _gram(np.ascontiguousarray(G2.real)) + _gram(np.ascontiguousarray(G2.imag))
    return A


def _input_noise_covariance(prob: _Problem, theta: np.ndarray, Minv: np.ndarray, draws: int) -> np.ndarray:
    """Covariance added by white noise on the measured inputs (accelerometers, gyros).

    The output-error estimate treats the measured inputs as exact; their noise enters the
    integrated states (e.g. attitude random walk) and hence the estimates, beyond what the
    output residuals show.  Linearised at the estimate, ``δθ = M⁻¹ Jᵀ δr`` for the residual
    change ``δr`` that an input-noise sequence causes; the sample covariance over *draws*
    Monte-Carlo sequences (noise std per input from the Fourier smoother's residual; fixed
    seed) is that contribution.
    """
    rng = np.random.default_rng(20240611)
    blocks = prob.jacobian_blocks(theta)
    base = [prob.weighted(theta, m) for m in range(len(prob.preps))]
    P = [prob.params(theta, m) for m in range(len(prob.preps))]
    dR = [np.zeros((b.shape[0], draws)) for b in blocks]  # residual changes, one column per draw
    for k in range(draws):  # draw order: sequence k of every maneuver, then k + 1
        for m, p in enumerate(prob.preps):
            noise = rng.standard_normal((p.t.size, 6)) * p.input_sigma
            pn = dataclasses.replace(p, acc=np.ascontiguousarray(p.acc + noise[:, :3]),
                                     omega=np.ascontiguousarray(p.omega + noise[:, 3:]))
            res = _residuals_of(pn, simulate_outputs(pn, P[m], prob.g), prob._outs(m))
            prob.nfev += 1
            if prob.rows[m]:
                dR[m][:, k] = np.concatenate([res[o] / prob.sigma[o] for o, _ in prob.rows[m]]) - base[m]
    G = np.zeros((theta.size, draws))
    for m, B in enumerate(blocks):
        G[prob.idx[m]] += _atb(B, dR[m])
    D = (Minv @ G).T
    return D.T @ D / draws


def calibrate(
    maneuvers: Sequence[Maneuver | TimeHistory],
    aircraft: Aircraft,
    options: CompatibilityOptions | None = None,
    *,
    solver: Solver | None = None,
    block: str | None = None,
) -> Calibration:
    """Estimate sensor errors, wind and initial states of a block of maneuvers by output error.

    Parameters
    ----------
    maneuvers : sequence of Maneuver or TimeHistory
        Preprocessed histories (uniform time, short dropouts repaired) of one block, fitted
        together (shared sensor errors and wind).  Needs ``ax ay az p q r phi theta psi`` and
        outputs among :data:`OUTPUTS`; a longitudinal-only record (none of ``p r ay beta
        beta_vane``) needs ``ax az q theta`` (module docstring).
    aircraft : Aircraft
        Sensor locations (``imu``, ``alpha_vane``, ``beta_vane``, ``pitot``) and mass model.
    options : CompatibilityOptions
    solver : callable, optional
        See module docstring; default :func:`normal_solver` (:func:`scipy_solver`: SciPy LM).

    Returns
    -------
    Calibration
        ``success=False`` (with a warning) when the solver did not converge, the result is
        not finite, or the parameters are not identifiable from the data.

    With ``options.method == "filter-error"`` the block is calibrated by
    :func:`.compatibility_filter.calibrate_filter_error` instead (its own Gauss–Newton; *solver*
    is not used).
    """
    if options is not None and options.method == "filter-error":
        from .compatibility_filter import calibrate_filter_error

        return calibrate_filter_error(maneuvers, aircraft, options, block=block)
    # The products here are small (hundreds of columns): BLAS threads gain nothing on them and,
    # on a busy machine or beside other workers, lose a great deal waiting for each other.
    with threadpool_limits(limits=1, user_api="blas"):
        return _calibrate(maneuvers, aircraft, options, solver=solver, block=block)


def _held_options(opt: CompatibilityOptions, name: str) -> CompatibilityOptions:
    """*opt* with parameter *name* no longer estimated: held at zero."""
    skew = name[4:] if name.startswith("tau_") else None
    return dataclasses.replace(opt, estimate=tuple(n for n in opt.estimate if n != name),
                               per_maneuver=tuple(n for n in opt.per_maneuver if n != name),
                               time_skew=tuple(o for o in opt.time_skew if o != skew),
                               fixed={**opt.fixed, name: 0.0},
                               initial={k: v for k, v in opt.initial.items() if k != name})


@dataclass(frozen=True)
class ScaledInformation:
    """An information matrix scaled to unit diagonal: ``d`` the scale (√diag), ``lam``/``vec`` its
    eigenvalues (ascending) and eigenvectors, ``cond`` the condition number √(λmax/λmin) (inf
    where the smallest eigenvalue is below the rounding floor: the problem is singular, whether
    rounding leaves that eigenvalue a little above or below zero)."""

    d: np.ndarray
    lam: np.ndarray
    vec: np.ndarray
    cond: float

    @classmethod
    def of(cls, M: np.ndarray) -> ScaledInformation:
        d = np.sqrt(np.maximum(np.diag(M), 1e-300))
        lam, vec = np.linalg.eigh(M / np.outer(d, d))
        floor = float(lam[-1]) * lam.size * float(np.finfo(float).eps)
        return cls(d, lam, vec, float(np.sqrt(lam[-1] / lam[0])) if lam[0] > floor else float("inf"))

    def covariance(self) -> np.ndarray:
        """M⁻¹ through the eigen-decomposition."""
        return np.asarray(((self.vec / self.lam) @ self.vec.T) / np.outer(self.d, self.d))


def not_identifiable(info: ScaledInformation, names: Sequence[str], theta: np.ndarray, opt: Any,
                     weak: list[tuple[str, dict[str, Any]]], what: str, what_weak: str, hint: str = "") -> str | None:
    """Why the parameters *names* are not identifiable (*info*'s condition number above
    ``max_condition``), or None; the parameter dominating the weakest direction, if one does, is
    appended to *weak* (:func:`weak_direction`).  *what*, *what_weak* name the condition number in
    the message and in that entry's reason; *hint* ends the message."""
    if info.cond <= opt.max_condition:
        return None
    weakest = np.argsort(-np.abs(info.vec[:, 0]))[:3]
    entry = weak_direction(names, info.vec[:, 0] / info.d, info.cond, theta, opt, what_weak)
    if entry is not None:
        weak.append(entry)
    return (f"parameters not identifiable from these data ({what} {info.cond:.3g}; weakest combination involves "
            f"{', '.join(names[i] for i in weakest)}){hint}")


def weak_direction(names: Sequence[str], direction: np.ndarray, cond: float, theta: np.ndarray, opt: Any,
                   what: str) -> tuple[str, dict[str, Any]] | None:
    """The parameter that dominates (half or more) the information matrix's weakest *direction*
    (in parameter units) of an unidentifiable fit, as a held-parameter entry ``(name, why)`` for
    :func:`hold_undetermined`, or None (*what* names the condition number in the reason)."""
    dom = _dominant(names, direction)
    if dom is None or dom[1] < 0.5 or dom[0] not in names:
        return None
    j = list(names).index(dom[0])
    info = parameter_info(dom[0])
    assert info.plausible is not None
    return dom[0], {"reason": f"dominates ({100 * dom[1]:.0f} %) the weakest direction of the information matrix, "
                              f"{what} {cond:.3g} > max_condition {opt.max_condition:.3g}",
                    "estimate": float(theta[j]), "std": float("inf"), "plausible": info.plausible,
                    "threshold": opt.determinability * info.plausible, "direction": cond}


def _dominant(names: Sequence[str], direction: np.ndarray) -> tuple[str, float] | None:
    """The parameter with a plausible range that carries the largest share of *direction* (a
    vector over *names*), in units of the plausible ranges (``typical`` for the others), and that
    share; None when no parameter of it has a plausible range."""
    scale = np.array([parameter_info(n).plausible or parameter_info(n).typical for n in names])
    z = np.asarray(direction, dtype=float) / scale
    tot = float(z @ z)
    ranged = [i for i, n in enumerate(names) if parameter_info(n).plausible is not None]
    if not ranged or not tot > 0:
        return None
    j = max(ranged, key=lambda i: abs(z[i]))
    return names[j].split("[")[0], float(z[j] ** 2 / tot)


def undetermined_parameters(cal: Calibration, fraction: float) -> dict[str, dict[str, Any]]:
    """The estimated parameters of *cal* its data do not determine (option ``hold_undetermined``):
    name → description, worst first (the key ``score``: how far beyond the threshold).

    Over the estimated parameters that have a plausible range (the initial states and the
    wind-deviation splines have none; their uncertainty is marginalised: the covariance's
    sub-matrix), in units of the ranges: a parameter whose standard error exceeds *fraction*;
    and, for each eigenvector of that covariance whose standard error exceeds *fraction*, the
    parameter that carries at least half of it.  A per-maneuver parameter (``b_ax[M01]``) counts
    as its base name.
    """
    idx = [i for i, n in enumerate(cal.names) if parameter_info(n).plausible is not None]
    if not cal.success or not idx:
        return {}
    names = [cal.names[i] for i in idx]
    r = np.array([float(parameter_info(n).plausible or 1.0) for n in names])
    C = np.asarray(cal.cov)[np.ix_(idx, idx)] / np.outer(r, r)
    out: dict[str, dict[str, Any]] = {}

    def add(name: str, i: int, score: float, reason: str, direction: float | None = None) -> None:
        base = name.split("[")[0]
        if base in out:  # the standard error's reason stands; a direction adds its std
            out[base]["score"] = max(out[base]["score"], score)
            if direction is not None:
                out[base]["direction"] = float(direction)
            return
        d = {"reason": reason, "estimate": float(cal.values[idx[i]]), "std": float(cal.std[idx[i]]),
             "plausible": float(r[i]), "threshold": float(fraction * r[i]), "score": float(score)}
        if direction is not None:
            d["direction"] = float(direction)
        out[base] = d

    sd = np.asarray(cal.std)[idx] / r
    for i, n in enumerate(names):
        if sd[i] > fraction:
            add(n, i, float(sd[i] / fraction),
                f"std {cal.std[idx[i]]:.3g} > {fraction:g} × plausible range {r[i]:g} = {fraction * r[i]:.3g} "
                f"{parameter_info(n).unit}")
    C = np.where(np.isfinite(C), C, 0.0)  # (a zero std makes its correlations NaN; an infinite one is caught above)
    mu, vec = np.linalg.eigh(0.5 * (C + C.T))
    for k in range(mu.size):
        s_k = float(np.sqrt(max(mu[k], 0.0)))
        if not s_k > fraction:
            continue
        i = int(np.argmax(np.abs(vec[:, k])))
        share = float(vec[i, k] ** 2)
        if share >= 0.5:
            others = [f"{names[j]} {vec[j, k] * np.sign(vec[i, k]):+.2f}" for j in np.argsort(-np.abs(vec[:, k]))[1:3]
                      if abs(vec[j, k]) >= 0.1]
            add(names[i], i, s_k / fraction,
                f"dominates ({100 * share:.0f} %) a direction of std {s_k:.3g} plausible ranges > {fraction:g}"
                + (f" (with {', '.join(others)})" if others else ""), s_k)
    return dict(sorted(out.items(), key=lambda kv: -kv[1]["score"]))


def _calibrate(
    maneuvers: Sequence[Maneuver | TimeHistory],
    aircraft: Aircraft,
    options: CompatibilityOptions | None,
    *,
    solver: Solver | None,
    block: str | None,
) -> Calibration:
    """:func:`_fit`, then (option ``hold_undetermined``) the undetermined parameters held one at
    a time, worst first, and the block refitted until every estimate is determined."""
    opt = options or CompatibilityOptions()
    return hold_undetermined(lambda now, weak: _fit(maneuvers, aircraft, now, solver=solver, block=block, weak=weak),
                             opt, block, "data compatibility")


def hold_undetermined(fit: Callable[[CompatibilityOptions, list[tuple[str, dict[str, Any]]]], Calibration],
                      opt: CompatibilityOptions, block: str | None, what: str) -> Calibration:
    """``fit(options, weak)`` with *opt*, then (option ``hold_undetermined``) the undetermined
    parameters held at zero one at a time, worst first, and the block refitted until every
    estimate is determined; a fit that did not converge is warned of (*what* names the method).
    *weak* receives, from a fit whose parameters are not identifiable, the parameter that
    dominates the weakest direction.  Shared by both calibration methods."""
    held: dict[str, dict[str, Any]] = {}
    now = opt
    while True:
        weak: list[tuple[str, dict[str, Any]]] = []
        cal = fit(now, weak)
        if not opt.hold_undetermined:
            break
        found = undetermined_parameters(cal, opt.determinability) if cal.success else dict(weak)
        name = next((n for n in found if n in now.estimate or n[4:] in now.time_skew), None)
        if name is None:
            break
        why = found[name]
        why.pop("score", None)
        held[name] = why
        log.warning("%s not determined by the data of block %s (%s): held at 0, refitted", name,
                    block or cal.block or "-", why["reason"])
        now = _held_options(now, name)
    if not cal.success:  # (a fit the rule went on from is not reported: its successor is)
        full = (f"{what} of block {cal.block or '-'} ({', '.join(cal.maneuvers)}) did not converge: "
                f"{cal.message}; data left uncorrected")
        warnings.warn(full, RuntimeWarning, stacklevel=4)
        log.warning(full)
    if not held:
        return cal
    notes = [f"{n} held at 0: not determined by these maneuvers ({w['reason']}; estimate was "
             f"{w['estimate']:.3g} ± {w['std']:.3g}); not applied" for n, w in held.items()]
    return dataclasses.replace(cal, notes=(*cal.notes, *notes), options=opt.to_dict(), undetermined=held)


@dataclass
class _Selection:
    """What a block's calibration estimates, from its maneuvers and the options."""

    preps: list[_Prepared]
    block: str
    outputs: list[str]
    present: set[str]
    estimate: list[str]
    held: dict[str, float]
    shared: list[str]
    own: list[str]
    ics: list[list[str]]


def select_parameters(maneuvers: Sequence[Maneuver | TimeHistory], aircraft: Aircraft, opt: CompatibilityOptions,
                      block: str | None, notes: list[str]) -> _Selection:
    """The maneuvers prepared, the outputs present, and the parameters a calibration with *opt*
    estimates (those the outputs can see: the others are left out with a note in *notes*), holds,
    shares over the block or gives each maneuver, and each maneuver's initial states.  Shared by
    both calibration methods."""
    if not maneuvers:
        raise SchemaError("calibrate needs at least one maneuver")
    preps = [_prepare(m, aircraft, opt, notes) for m in maneuvers]
    ids = [p.id for p in preps]
    if len(set(ids)) != len(ids):
        raise SchemaError(f"maneuver ids must be unique in one calibration, got {ids}")
    if block is None:
        block_names = {m.meta.block for m in maneuvers if isinstance(m, Maneuver)}
        block = block_names.pop() if len(block_names) == 1 else ""
    outputs = [o for o in OUTPUTS if any(o in p.z for p in preps)]
    if not outputs:
        raise SchemaError("data compatibility needs at least one output channel among " + ", ".join(OUTPUTS))
    present = set(outputs)
    if not set(_GROUND) <= present:
        if any(w in opt.estimate for w in ("w_n", "w_e", "w_d")):
            notes.append("no ground-velocity channels (vn, ve, vd): the wind is not observable and is held at "
                         f"{[opt.fixed.get(w, 0.0) for w in ('w_n', 'w_e', 'w_d')]} m/s")
    # longitudinal-only maneuvers (preprocess.axes): inputs taken as zero have no bias to estimate, and
    # a block whose every heading is its ground track cannot tell the horizontal wind from it
    no_input = {b: c for b, c in _INPUT_BIASES.items() if all(c in p.zero_inputs for p in preps)}
    track_only = all(p.heading_from_track for p in preps)
    if track_only and any(w in opt.estimate for w in ("w_n", "w_e")) and set(_GROUND) <= present:
        notes.append("horizontal wind w_n, w_e not estimated: no maneuver of the block fits a heading (psi), so its "
                     "heading is taken as the air-relative ground track, which leaves the wind undetermined; held at "
                     f"{[opt.fixed.get(w, 0.0) for w in ('w_n', 'w_e')]} m/s (the airspeed bias b_V then also takes "
                     "up the along-track wind)")
    estimate = []
    for n in opt.estimate:
        info = parameter_info(n)
        observable = set(_GROUND) <= present if info.needs == _GROUND else (not info.needs or bool(set(info.needs) & present))
        if n in no_input:
            notes.append(f"{n} not estimated: no {no_input[n]} channel (taken as zero in longitudinal-only records)")
            continue
        if track_only and n in ("w_n", "w_e"):
            continue
        if not observable:
            if n not in ("w_n", "w_e", "w_d"):
                notes.append(f"{n} not estimated: no {'/'.join(info.needs)} output")
            continue
        estimate.append(n)
    for o in opt.time_skew:
        if o in present:
            estimate.append(f"tau_{o}")
        else:
            notes.append(f"tau_{o} not estimated: no {o} output")
    held = {k: float(opt.fixed.get(k, 0.0)) for k in SENSOR_PARAMETERS if k not in estimate}
    # a time skew known from elsewhere (e.g. an instrumented fit) is held when not estimated
    held.update({k: float(v) for k, v in opt.fixed.items() if k.startswith("tau_") and k not in estimate})
    shared = [n for n in estimate if n not in opt.per_maneuver]
    own = [n for n in estimate if n in opt.per_maneuver]
    ics = [[k for k in IC_PARAMETERS if (k != "h0" or ("h" in p.z)) and k not in p.held_ics
            and not (k == "psi0" and p.heading_from_track)] for p in preps]
    return _Selection(preps, block, outputs, present, estimate, held, shared, own, ics)


def _fit(
    maneuvers: Sequence[Maneuver | TimeHistory],
    aircraft: Aircraft,
    opt: CompatibilityOptions,
    *,
    solver: Solver | None,
    block: str | None,
    weak: list[tuple[str, dict[str, Any]]],
) -> Calibration:
    """One calibration with *opt*; when the parameters are not identifiable (condition number),
    *weak* receives the parameter that dominates the weakest direction, if one does."""
    solve = solver or normal_solver
    notes: list[str] = []
    sel = select_parameters(maneuvers, aircraft, opt, block, notes)
    preps, block, outputs, present = sel.preps, sel.block, sel.outputs, sel.present
    estimate, held, shared, own, ics = sel.estimate, sel.held, sel.shared, sel.own, sel.ics
    ids = [p.id for p in preps]
    has_h = "h" in present
    wv: list[list[str]] = [[] for _ in preps]
    air_data = present & {"V", "alpha_vane", "beta_vane"}
    if opt.wind_variation and not air_data:
        notes.append("wind_variation ignored: no air-data output (V, alpha_vane, beta_vane) sees the wind")
    elif opt.wind_variation:
        for m, p in enumerate(preps):
            p.wind_knots, p.wind_basis = wind_spline(p.t, opt.wind_knot_spacing)
            wv[m] = [f"d{c}@{j}" for c in opt.wind_variation for j in range(p.wind_basis.shape[1])]
    priors: dict[tuple[int, str], np.ndarray] = {}
    if opt.wind_scale_length is not None:
        for m, p in enumerate(preps):
            if p.wind_knots is None:
                continue
            V = float(np.nanmean(p.z["V"])) if "V" in p.z else 100.0
            Li = dryden_prior_whitener(p.wind_knots, opt.wind_variation_sigma, opt.wind_scale_length, V)
            for c in opt.wind_variation:
                priors[(m, c[2])] = Li
    prob = _Problem(preps, shared, own, ics, held, outputs, opt.g, wv, opt.wind_variation_sigma, priors)
    P0 = {**{k: 0.0 for k in SENSOR_PARAMETERS}, **held, **{k: float(opt.initial.get(k, 0.0)) for k in estimate}}
    x0 = []
    for n in prob.names:
        base, _, mid = n.partition("[")
        if base in IC_PARAMETERS:
            m = ids.index(mid[:-1])
            x0.append(_initial_ics(preps[m], P0, has_h and "h" in preps[m].z)[base])
        elif base.startswith("dw_"):
            x0.append(0.0)
        else:
            x0.append(P0[base])
    theta = np.array(x0, dtype=float)
    x_scale = np.array([parameter_info(n).typical for n in prob.names])
    opts_dict = opt.to_dict()

    # the wind-deviation coefficients go to Calibration.wind_profiles, the rest to names/values
    keep = np.array([i for i, n in enumerate(prob.names) if not n.startswith("dw_")], dtype=np.intp)
    kept_names = tuple(prob.names[i] for i in keep)

    def profiles(theta_: np.ndarray, std_: np.ndarray) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for m, p in enumerate(preps):
            if not wv[m] or p.wind_knots is None:
                continue
            comps: dict[str, dict[str, list[float]]] = {}
            for c in opt.wind_variation:
                ix = [prob.idx[m][prob.keys[m].index(k)] for k in wv[m] if k.startswith(f"d{c}@")]
                comps[c] = {"coefficients": [float(v) for v in theta_[ix]], "std": [float(v) for v in std_[ix]]}
            out[p.id] = {"degree": WIND_SPLINE_DEGREE, "knots": [float(v) for v in p.wind_knots], "components": comps}
        return out

    def failed(msg: str, theta_: np.ndarray) -> Calibration:
        nan = np.full(keep.size, np.nan)
        return Calibration(False, msg, tuple(ids), block, kept_names, theta_[keep], nan, nan,
                           np.full((keep.size, keep.size), np.nan), held, dict(prob.sigma), {}, prob.nfev,
                           float("nan"), tuple(notes), opts_dict)

    def unidentified(info: ScaledInformation, theta_: np.ndarray) -> str | None:
        names = prob.names
        hint = ""
        if all(p.zero_inputs for p in preps) and {names[i] for i in np.argsort(-np.abs(info.vec[:, 0]))[:3]} & {
                "w_n", "w_e"}:
            hint = ("; a longitudinal-only block flies each maneuver at one heading, and the horizontal wind "
                    "separates from the airspeed bias only across maneuvers flown on different headings: hold it "
                    "(leave w_n, w_e out of the option estimate, or give them in fixed)")
        return not_identifiable(info, names, theta_, opt, weak, "scaled Jacobian condition number",
                                "scaled Jacobian condition number", hint)

    res = None
    em = bool(opt.estimate_wind_sigma and prob.priors)
    em_change = 0.0
    for it in range(max(1, opt.noise_iterations) + (6 if em else 0)):
        try:
            with np.errstate(invalid="ignore", over="ignore"):
                extra: dict[str, Any] = {"normal": prob.normal} if getattr(solve, "uses_normal_equations", False) else {}
                if solve is normal_solver:  # each maneuver's own parameters form a block
                    extra["blocks"] = [np.asarray(ix[len(shared):], dtype=np.intp) for ix in prob.idx
                                       if len(ix) > len(shared)]
                res = solve(prob.fun, theta, prob.jac, x_scale=x_scale, max_nfev=opt.max_nfev, **extra)
        except (ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
            return failed(f"solver error: {exc}", theta)
        if not bool(getattr(res, "success", False)) or not np.all(np.isfinite(res.x)):
            x_fail = np.asarray(res.x, dtype=float)
            # a solver that stalls on a singular problem: say what the data cannot separate
            why = unidentified(ScaledInformation.of(prob.normal(x_fail)[0]), x_fail) if np.all(np.isfinite(x_fail)) \
                else None
            return failed(why or str(getattr(res, "message", "solver reported failure")), x_fail)
        theta = np.asarray(res.x, dtype=float)
        # re-estimate the measurement-noise standard deviations from the residuals
        sums = {o: 0.0 for o in outputs}
        counts = {o: 0 for o in outputs}
        for m in range(len(preps)):
            for o, d in prob.unprojected_residuals(theta, m).items():
                ok = np.isfinite(preps[m].z[o])
                sums[o] += float(np.sum(d[ok] ** 2))
                counts[o] += int(ok.sum())
        new_sigma = {o: max(np.sqrt(sums[o] / max(counts[o], 1)), _SIGMA_MIN[o]) for o in outputs}
        change = max(abs(new_sigma[o] / prob.sigma[o] - 1.0) for o in outputs)
        if em:  # the gust intensity, by an EM step at the noise levels the solver ran with
            old = dict(prob.prior_sigma)
            Nm = prob.normal(theta)[0]
            dn = np.sqrt(np.maximum(np.diag(Nm), 1e-300))
            try:
                post = np.linalg.inv(Nm / np.outer(dn, dn)) / np.outer(dn, dn)
            except np.linalg.LinAlgError as exc:
                return failed(f"gust intensity not estimable (normal matrix singular: {exc})", theta)
            new_w = prob.reestimate_prior_sigma(theta, post)
            em_change = max(abs(new_w[c] / old[c] - 1.0) for c in new_w)
            change = max(change, em_change)
        prob.sigma = new_sigma
        if change < 0.02 and it > 0:
            break
    if em:
        notes.append("gust intensity (wind-spline prior std) estimated: "
                     + ", ".join(f"w_{c} {v:.3f} m/s" for c, v in prob.prior_sigma.items()
                                 if c in prob.prior_components))
        if em_change >= 0.02:  # EM is slow where the data hardly inform the intensity: say so
            notes.append(f"gust intensity not converged: it still changed by {100 * em_change:.1f} % in the last of "
                         f"{it + 1} solver runs (raise noise_iterations)")
    r = prob.fun(theta)
    if not np.all(np.isfinite(r)):
        return failed("residuals are not finite at the solution", theta)
    # information matrix, scaled to unit diagonal for a meaningful condition number
    info = ScaledInformation.of(prob.normal(theta)[0])
    why_not = unidentified(info, theta)
    if why_not is not None:
        return failed(why_not, theta)
    Minv = info.covariance()
    cov_w = Minv
    if opt.colored_residuals:
        A = _colored_information(prob, theta)
        for ix, Li in prob.priors:  # the prior's own information
            A[np.ix_(ix, ix)] += Li.T @ Li
        cov = Minv @ A @ Minv
    else:
        cov = cov_w
    if opt.input_noise and opt.input_noise_draws > 0:
        cov = cov + _input_noise_covariance(prob, theta, Minv, opt.input_noise_draws)
    std_w = np.sqrt(np.diag(cov_w))
    std = np.sqrt(np.abs(np.diag(cov)))
    corr = cov / np.outer(std, std)
    fit: dict[str, dict[str, dict[str, float]]] = {}
    for m, p in enumerate(preps):
        fit[p.id] = {}
        for o, d in prob.unprojected_residuals(theta, m).items():
            ok = np.isfinite(p.z[o])
            fit[p.id][o] = {"rms": float(np.sqrt(np.mean(d[ok] ** 2))), "mean": float(np.mean(d[ok])),
                            "rms_measured": float(np.sqrt(np.mean((p.z[o][ok] - np.mean(p.z[o][ok])) ** 2)))}
    msg = str(getattr(res, "message", "converged"))
    cal = Calibration(True, msg, tuple(ids), block, kept_names, theta[keep], std[keep], std_w[keep],
                      corr[np.ix_(keep, keep)], held, dict(prob.sigma), fit, prob.nfev, float(0.5 * r @ r), tuple(notes),
                      opts_dict, profiles(theta, std))
    log.info("%s", cal.summary())
    return cal


def apply_calibration(
    data: Maneuver | TimeHistory,
    calibration: Calibration,
    aircraft: Aircraft,
    *,
    maneuver_id: str | None = None,
    derivative: DerivMethod = "spectral",
    accel_at: Literal["auto", "imu", "cg"] = "auto",
) -> TimeHistory:
    """Corrected channels as a new history (provenance ``"compatibility"``); input untouched.

    Corrects ``ax ay az`` (at the CG), ``p q r``, ``phi theta psi`` (a longitudinal-only record:
    those recorded), ``V`` (and ``mach``, ``qbar`` in proportion), recomputes ``alpha``/``beta``
    at the CG from the corrected vanes (the vane channels themselves keep their measured values), α̇, β̇ and the stability-axis
    quantities, and adds ``wind_n wind_e wind_d`` channels (the block wind, plus the maneuver's
    estimated deviation when the calibration has one).  Estimated time skews are
    removed from their channels.

    A failed calibration returns *data*'s history unchanged, with a ``RuntimeWarning``.
    """
    th = data.data if isinstance(data, Maneuver) else data
    mid = maneuver_id or (data.id if isinstance(data, Maneuver) else th.name)
    if not calibration.success:
        msg = (f"calibration of block {calibration.block or '-'} failed ({calibration.message}); "
               f"{mid or 'maneuver'} left uncorrected")
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
        log.warning(msg)
        return th
    lon = longitudinal_only(th)
    th.require(list(LON_REQUIRED if lon else REQUIRED), needed_by="apply_calibration")
    if th.channel("q").provenance == STAGE:
        raise DataError(f"{mid}: channels are already corrected by a calibration (provenance {STAGE!r}); "
                        "apply calibrations to the preprocessed revision")
    P = calibration.sensor_values(mid)
    cg = weight_and_balance(th, aircraft, constants_of(data)).cg
    new: dict[str, Channel] = {}

    def put(name: str, values: np.ndarray, unit: str, source: str | None = None) -> None:
        old = th.channel(name) if name in th else None
        v = np.asarray(values, dtype=float)
        bad = ~np.isfinite(v)
        new[name] = Channel(v, unit, STAGE, source=(old.source if old and source is None else (source or "")),
                            dropouts=bad if bad.any() else None)

    def shifted(name: str) -> np.ndarray:
        tau = P.get(f"tau_{name}", 0.0)
        x = np.asarray(th[name])
        if not tau:
            return x
        if name == "psi":  # shift the unwrapped heading, keep the record's own wrapping
            u = x.copy()
            ok = np.isfinite(u)
            u[ok] = np.unwrap(u[ok])
            return x + (delayed(th.t, u, -tau) - u)
        return delayed(th.t, x, -tau)

    acc, _ = accelerations_at_cg(th, aircraft, cg, accel_at=accel_at)
    for i, c in enumerate(("ax", "ay", "az")):
        if c in th:  # a longitudinal-only record has no ay (preprocess.axes)
            put(c, acc[:, i] - P[f"b_{c}"], "m/s**2", AT_CG)
    for c in ("p", "q", "r"):
        if c in th:
            put(c, th[c] - P[f"b_{c}"], "rad/s")
    for c in ("phi", "theta", "psi"):
        if c in th:
            put(c, shifted(c) - P[f"b_{c}"], "rad")
    if "V" in th:
        V = (shifted("V") - P["b_V"]) / (1.0 + P["k_V"])
        ratio = V / np.asarray(th["V"])
        put("V", V, "m/s")
        if "mach" in th:
            put("mach", np.asarray(th["mach"]) * ratio, "1")
        if "qbar" in th:
            put("qbar", np.asarray(th["qbar"]) * ratio**2, "Pa")
    av = (shifted("alpha_vane") - P["b_alpha"]) / (1.0 + P["k_alpha"]) if "alpha_vane" in th else None
    bv = (shifted("beta_vane") - P["b_beta"]) / (1.0 + P["k_beta"]) if "beta_vane" in th else None
    th1 = th.with_channels(new)
    if av is not None or bv is not None:
        new.update(flow_angle_channels(th1, aircraft, cg, alpha_vane=av, beta_vane=bv, stage=STAGE))
        th1 = th.with_channels(new)
    if "V" in th1 and "alpha" in th1 and ("beta" in th1 or lon):
        new.update(stability_channels(th1, aircraft, derivative, stage=STAGE))
    W = calibration.wind_history(np.asarray(th.t), mid)
    for i, k in enumerate(("wind_n", "wind_e", "wind_d")):
        new[k] = Channel(np.ascontiguousarray(W[:, i]), "m/s", STAGE)
    return th.with_channels(new)
