"""Fixed array layouts shared by the compiled kernels and the Python API.

The kernels pass plain float arrays; these constants name their columns.  Keeping every index
in one module means the numba code, the input builder and the result object cannot disagree.
"""

from __future__ import annotations

# ---- state vector (13) --------------------------------------------------------------------
# NED position [m], inertial velocity in body axes [m/s], quaternion earth→body (scalar first),
# body rates [rad/s].
STATE_NAMES = ("x_north", "y_east", "z_down", "u", "v", "w", "q0", "q1", "q2", "q3", "p", "q", "r")
N_STATE = len(STATE_NAMES)
S_POS, S_VEL, S_QUAT, S_RATE = 0, 3, 6, 10

# ---- aerodynamic variables (must equal aerofit.aero.model.VARIABLES) -----------------------
VARIABLES = (
    "alpha", "beta", "mach", "phat", "qhat", "rhat", "pshat", "rshat", "adothat", "bdothat",
    "de", "da", "dr", "dsp", "dH", "det", "dtr", "dF", "dLG", "dpylon", "V", "qbar", "h",
    "p", "q", "r",
)
N_VAR = len(VARIABLES)
V_ALPHA, V_BETA, V_MACH, V_PHAT, V_QHAT, V_RHAT, V_PSHAT, V_RSHAT, V_ADOT, V_BDOT = range(10)
V_CTRL = 10  # first control variable; controls occupy V_CTRL .. V_CTRL + N_CTRL - 1
V_V, V_QBAR, V_H = 20, 21, 22
V_P, V_Q, V_R = 23, 24, 25  # body rates [rad/s], for expressions on the raw rates (q*1.215/104.67)

# ---- input columns (per sample, linearly interpolated at RK4 stage times) ------------------
CONTROLS = ("de", "da", "dr", "dsp", "dH", "det", "dtr", "dF", "dLG", "dpylon")
N_CTRL = len(CONTROLS)
NE_MAX = 4  # engines supported by the compiled engine model
I_CTRL = 0
I_N1 = I_CTRL + N_CTRL  # N1 of each engine [%]
I_FT = I_N1 + NE_MAX  # applied body forces [N] and moments about the CG [N m] (recorded thrust, external)
I_MASS = I_FT + 6  # mass [kg], CG x y z [m], Ixx Iyy Izz Ixz [kg m^2]
I_WIND = I_MASS + 8  # wind velocity in NED [m/s] (air-mass motion)
I_GUST = I_WIND + 3  # turbulence velocity in body axes [m/s]
I_DTEMP = I_GUST + 3  # ISA temperature offset [K]
N_MEAS = 4  # aero variables taken from the record instead of the simulated state (AC_MEAS)
I_MEAS = I_DTEMP + 1  # their recorded values, one column each
N_IN = I_MEAS + N_MEAS
FT_NAMES = ("Fx_T", "Fy_T", "Fz_T", "L_T", "M_T", "N_T")
MASS_NAMES = ("mass", "x_cg", "y_cg", "z_cg", "Ixx", "Iyy", "Izz", "Ixz")
INPUT_NAMES = (
    CONTROLS + tuple(f"n1_engine{i}" for i in range(NE_MAX)) + FT_NAMES + MASS_NAMES
    + ("wind_n", "wind_e", "wind_d", "gust_u", "gust_v", "gust_w", "delta_T")
    + tuple(f"measured_{i}" for i in range(N_MEAS))
)
assert len(INPUT_NAMES) == N_IN

# ---- aircraft constants packed into one float array ---------------------------------------
AC_S, AC_B, AC_CBAR = 0, 1, 2
AC_REF = 3  # aero reference point (3)
AC_IMU = 6  # IMU position (3); NaN = at the CG
AC_AVANE = 9  # alpha vane position (3); NaN = at the CG
AC_BVANE = 12  # beta vane position (3)
AC_PITOT = 15  # pitot position (3)
AC_ENV = 18  # alpha lo, hi, beta lo, hi, V lo, hi, h lo, hi, max rate
AC_G = 27  # gravity [m/s^2]
AC_QGAIN = 28  # quaternion norm-restoring gain [1/s]
AC_ADOT = 29  # 1: alpha-dot / beta-dot by one fixed-point pass; 0: aero model does not use them
AC_ENGINE = 30  # 1: thrust from the engine table with N1 inputs
AC_NENG = 31
AC_ENG0 = 32  # per engine: x, y, z, thrust angle [rad], spool momentum at 100 % N1, cos and sin of the angle
AC_ENG_STRIDE = 7
AC_MEAS = AC_ENG0 + NE_MAX * AC_ENG_STRIDE  # per I_MEAS column: the VARIABLES index it replaces, -1 none
AC_SIZE = AC_MEAS + N_MEAS

# ---- auxiliary quantities the derivative hands to the sensor model ------------------------
A_V, A_ALPHA, A_BETA, A_MACH, A_QBAR, A_PS, A_TS, A_RHO, A_ADOT, A_BDOT = range(10)
A_COEF = 10  # CX CY CZ Cl Cm Cn (body, about the reference point)
A_FT = 16  # propulsive + applied forces (3) and moments about the CG (3)
A_SF = 22  # specific force at the CG, body axes (3)
A_UA = 25  # air-relative body velocity at the CG (3)
A_MASS = 28
N_AUX = 29

# ---- simulated output channels (standard names, docs/FORMATS.md) --------------------------
OUTPUT_NAMES = (
    "V", "alpha", "beta", "p", "q", "r", "phi", "theta", "psi",
    "ax", "ay", "az", "ax_imu", "ay_imu", "az_imu", "pdot", "qdot", "rdot",
    "h", "mach", "qbar", "p_static", "p_total", "T_total", "alpha_vane", "beta_vane",
    "alpha_dot", "beta_dot", "u", "v", "w", "x_north", "y_east", "gamma",
    "CX", "CY", "CZ", "Cl", "Cm", "Cn", "Fx_T", "Fy_T", "Fz_T", "L_T", "M_T", "N_T", "mass",
)
N_OUT = len(OUTPUT_NAMES)
O = {name: i for i, name in enumerate(OUTPUT_NAMES)}
OUTPUT_UNITS = {
    "V": "m/s", "alpha": "rad", "beta": "rad", "p": "rad/s", "q": "rad/s", "r": "rad/s",
    "phi": "rad", "theta": "rad", "psi": "rad", "ax": "m/s^2", "ay": "m/s^2", "az": "m/s^2",
    "ax_imu": "m/s^2", "ay_imu": "m/s^2", "az_imu": "m/s^2", "pdot": "rad/s^2", "qdot": "rad/s^2",
    "rdot": "rad/s^2", "h": "m", "mach": "1", "qbar": "Pa", "p_static": "Pa", "p_total": "Pa",
    "T_total": "K", "alpha_vane": "rad", "beta_vane": "rad", "alpha_dot": "rad/s", "beta_dot": "rad/s",
    "u": "m/s", "v": "m/s", "w": "m/s", "x_north": "m", "y_east": "m", "gamma": "rad",
    "CX": "1", "CY": "1", "CZ": "1", "Cl": "1", "Cm": "1", "Cn": "1",
    "Fx_T": "N", "Fy_T": "N", "Fz_T": "N", "L_T": "N*m", "M_T": "N*m", "N_T": "N*m", "mass": "kg",
}

# ---- divergence reasons -------------------------------------------------------------------
ST_OK, ST_NONFINITE, ST_ALPHA, ST_BETA, ST_V, ST_H, ST_RATE = range(7)
REASONS = ("", "non-finite state", "alpha outside envelope", "beta outside envelope",
           "airspeed outside envelope", "altitude outside envelope", "body rate outside envelope")
