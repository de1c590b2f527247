"""Trim: steady flight at a maneuver's recorded initial condition.

Trim is solved in the air-mass frame (winds and gusts set to zero at t0): a constant wind is a
uniformly moving inertial frame, so the trimmed air-relative motion is the same with or without
it; the initial state :attr:`TrimResult.x0` then adds the wind and gust at t0 to the inertial
velocity.

* :func:`trim_longitudinal` -- wings level, β = 0, p = q = r = 0, θ = α + γ; solves α, the
  pitch control (δe or δH) and thrust for u̇ = ẇ = q̇ = 0 at V, h, γ.  The lateral controls stay at
  their recorded values; the lateral residual (v̇, ṗ, ṙ) is reported, not solved.
* :func:`trim_general` -- adds β, δa, δr, φ: solves α, θ, φ, pitch control, δa, δr, thrust for
  all six accelerations zero and the flight-path angle, at a given sideslip β and heading rate ψ̇
  (body rates ψ̇ (-sinθ, sinφ cosθ, cosφ cosθ)): a steady sideslip (β ≠ 0, ψ̇ = 0) or a steady
  turn (ψ̇ ≠ 0).

Thrust is the common N1 of all engines with the engine model, else a constant body-x force
``thrust_dx`` added to the recorded thrust.  Unknowns are bounded by the aircraft's control
limits, the thrust table's N1 range and the envelope; when the equations cannot be satisfied
within them :class:`~aerofit.errors.TrimError` says which limit stops it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.optimize import least_squares

from ..errors import TrimError
from ..frames import body_velocity, euler_to_dcm
from ._integrate import derivative_at
from ._layout import CONTROLS, I_CTRL, I_FT, I_GUST, I_N1, I_WIND
from .eom import initial_state
from .inputs import SimInputs, TrimCondition
from .model import SimModel
from .simulate import kernel_array

PitchControl = Literal["de", "dH"]
_LABEL = {"de": "elevator", "dH": "stabilizer", "da": "aileron", "dr": "rudder", "alpha": "angle of attack",
          "theta": "pitch angle", "phi": "bank angle", "n1": "N1", "thrust_dx": "thrust correction"}


@dataclass(frozen=True)
class TrimResult:
    """A trimmed flight condition.

    Attributes
    ----------
    kind : "longitudinal" or "general"
    condition : the TrimCondition trimmed to
    x0 : ndarray (13,) -- initial state for :func:`~aerofit.sim.simulate` (wind and gust at t0
        included in the inertial velocity)
    controls : dict -- the controls the trim solved for [rad]
    n1 : float or None -- common engine N1 [%] (engine model) ; n_engines : int
    thrust_dx : float [N] -- constant body-x force added to the recorded thrust
    alpha, beta, phi, theta, psi [rad], p, q, r [rad/s]
    residual : ndarray (6,) -- u̇ v̇ ẇ [m/s²], ṗ q̇ ṙ [rad/s²] at the trim (air-mass frame)
    residual_norm : float -- norm of the solved equations' residuals (incl. the γ equation)
    lateral_residual : float -- norm of (v̇, ṗ, ṙ), not solved by a longitudinal trim
    nfev : int -- derivative evaluations used
    """

    kind: str
    condition: TrimCondition
    x0: np.ndarray
    controls: dict[str, float]
    n1: float | None
    n_engines: int
    thrust_dx: float
    alpha: float
    beta: float
    phi: float
    theta: float
    psi: float
    p: float
    q: float
    r: float
    residual: np.ndarray
    residual_norm: float
    lateral_residual: float
    nfev: int = 0
    unknowns: dict[str, float] = field(default_factory=dict)

    def summary(self) -> str:
        c = ", ".join(f"{k} = {np.rad2deg(v):.3f}°" for k, v in self.controls.items())
        thr = f"N1 = {self.n1:.2f} %" if self.n1 is not None else f"thrust_dx = {self.thrust_dx:.1f} N"
        return (f"{self.kind} trim at V = {self.condition.V:.2f} m/s, h = {self.condition.h:.1f} m, "
                f"γ = {np.rad2deg(self.condition.gamma):.3f}°: α = {np.rad2deg(self.alpha):.3f}°, "
                f"β = {np.rad2deg(self.beta):.3f}°, φ = {np.rad2deg(self.phi):.3f}°, θ = {np.rad2deg(self.theta):.3f}°, "
                f"{c}, {thr}; |residual| = {self.residual_norm:.2e}")


class _Problem:
    """Residual evaluation shared by both trims."""

    def __init__(self, model: SimModel, inputs: SimInputs, cond: TrimCondition, theta: np.ndarray | None,
                 active: np.ndarray | None) -> None:
        self.model, self.inputs, self.cond = model, inputs, cond
        # writable C arrays: one compiled signature for every caller (simulate.kernel_array)
        self.theta = kernel_array(model.theta0 if theta is None else theta)
        self.active = kernel_array(model.active(inputs.meta) if active is None else model.check_active(active), np.bool_)
        self.ac = kernel_array(model.pack(model.uses_angle_rates(self.theta)))
        self.tt = tuple(kernel_array(a) for a in model.thrust_arrays())
        row = np.array(inputs.U[0])
        row[I_WIND:I_WIND + 3] = 0.0
        row[I_GUST:I_GUST + 3] = 0.0
        self.row0 = row
        self.n_eng = len(model.aircraft.engines)
        self.nfev = 0

    def bounds(self, name: str) -> tuple[float, float]:
        a = self.model.aircraft
        if name in CONTROLS:
            lim = a.controls.get(name)
            return (lim.min, lim.max) if lim is not None else (-np.pi / 2, np.pi / 2)
        if name == "alpha":
            return a.envelope.alpha
        if name == "theta":
            return (-np.pi / 2 + 1e-6, np.pi / 2 - 1e-6)
        if name == "phi":
            return (-np.pi / 2 + 1e-6, np.pi / 2 - 1e-6)
        if name == "n1":
            return self.model.n1_limits()
        return (-np.inf, np.inf)

    def thrust_name(self) -> str:
        return "n1" if self.model.engine_model else "thrust_dx"

    def evaluate(self, alpha: float, beta: float, phi: float, theta: float, rates: tuple[float, float, float],
                 controls: dict[str, float], thrust: float) -> tuple[np.ndarray, np.ndarray]:
        """(xdot, state) in the air mass for the given unknowns."""
        row = self.row0.copy()
        for k, v in controls.items():
            row[I_CTRL + CONTROLS.index(k)] = v
        if self.inputs.dsp_from_da and self.inputs.interconnect is not None and "da" in controls:
            row[I_CTRL + CONTROLS.index("dsp")] = float(self.inputs.interconnect.spoiler(np.array(controls["da"])))
        if self.model.engine_model:
            row[I_N1:I_N1 + self.n_eng] = thrust
        else:
            row[I_FT] += thrust
        U2 = np.vstack([row, row])
        c = self.cond
        x = initial_state(c.V, alpha, beta, phi, theta, c.psi, *rates, h=c.h)
        xdot, _, _ = derivative_at(kernel_array(x), U2, 0, 0.0, 2, self.inputs.dt, self.theta, self.active, self.model.ca,
                                   self.ac, *self.tt)
        self.nfev += 1
        return xdot, x

    def solve(self, fun, z0: np.ndarray, names: list[str], scale: np.ndarray, tol: float, kind: str):  # type: ignore[no-untyped-def]
        lo = np.array([self.bounds(n)[0] for n in names])
        hi = np.array([self.bounds(n)[1] for n in names])
        z0 = np.clip(z0, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo)) if np.all(np.isfinite(hi - lo)) else np.clip(z0, lo, hi)
        try:
            sol = least_squares(fun, z0, bounds=(lo, hi), x_scale=scale, method="trf", ftol=1e-15, xtol=1e-15,
                                gtol=1e-15, max_nfev=400 * len(names))
        except (ValueError, FloatingPointError) as exc:
            raise TrimError(self._where(kind) + f": the trim equations cannot be evaluated ({exc})") from None
        z = sol.x
        # Newton polish without bounds when the solution is interior (TRF stops a little short)
        for _ in range(3):
            r = fun(z)
            if not np.all(np.isfinite(r)) or np.linalg.norm(r) < 1e-13:
                break
            J = np.empty((len(r), len(z)))
            for j in range(len(z)):
                dz = 1e-7 * max(scale[j], abs(z[j]))
                zp = z.copy()
                zp[j] += dz
                zm = z.copy()
                zm[j] -= dz
                J[:, j] = (fun(zp) - fun(zm)) / (2 * dz)
            try:
                step = np.linalg.lstsq(J, -r, rcond=None)[0]
            except np.linalg.LinAlgError:
                break
            zn = z + step
            if np.any(zn < lo) or np.any(zn > hi) or not np.linalg.norm(fun(zn)) < np.linalg.norm(r):
                break
            z = zn
        res = fun(z)
        norm = float(np.linalg.norm(res)) if np.all(np.isfinite(res)) else np.inf
        if not norm < tol:
            span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
            at = [n for n, v, a, b, s in zip(names, z, lo, hi, span, strict=True) if min(v - a, b - v) < 1e-6 * s]
            lim = "; ".join(f"{_LABEL.get(n, n)} at its limit "
                            f"({self._fmt(n, z[names.index(n)])}, range {self._fmt(n, lo[names.index(n)])} .. "
                            f"{self._fmt(n, hi[names.index(n)])})" for n in at)
            vals = ", ".join(f"{n} = {self._fmt(n, v)}" for n, v in zip(names, z, strict=True))
            raise TrimError(
                self._where(kind) + f": no trim found: residual {norm:.3g} (tolerance {tol:g}) with {vals}"
                + (f"; {lim}" if lim else "; the equations have no solution near this condition")
            )
        return z, norm

    def _where(self, kind: str) -> str:
        c = self.cond
        s = (f"{kind} trim of {self.inputs.name or 'maneuver'!r} at V = {c.V:.2f} m/s, h = {c.h:.1f} m, "
             f"gamma = {np.rad2deg(c.gamma):.2f} deg")
        if kind == "general":
            s += f", beta = {np.rad2deg(c.beta):.2f} deg, turn rate = {np.rad2deg(c.turn_rate):.2f} deg/s"
        return s

    @staticmethod
    def _fmt(name: str, v: float) -> str:
        if name in ("n1",):
            return f"{v:.2f} %"
        if name == "thrust_dx":
            return f"{v:.1f} N"
        return f"{np.rad2deg(v):.3f} deg"


def _result(kind: str, pb: _Problem, alpha: float, beta: float, phi: float, theta: float,
            rates: tuple[float, float, float], controls: dict[str, float], thrust: float, norm: float,
            unknowns: dict[str, float]) -> TrimResult:
    xdot, _ = pb.evaluate(alpha, beta, phi, theta, rates, controls, thrust)
    resid = np.concatenate([xdot[3:6], xdot[10:13]])
    c = pb.cond
    U0 = pb.inputs.U[0]
    x0 = initial_state(c.V, alpha, beta, phi, theta, c.psi, *rates, h=c.h, wind_ned=U0[I_WIND:I_WIND + 3],
                       gust_body=U0[I_GUST:I_GUST + 3])
    engine = pb.model.engine_model
    x0.setflags(write=False)
    resid.setflags(write=False)
    return TrimResult(
        kind=kind, condition=c, x0=x0, controls=dict(controls), n1=float(thrust) if engine else None,
        n_engines=pb.n_eng, thrust_dx=0.0 if engine else float(thrust), alpha=alpha, beta=beta, phi=phi,
        theta=theta, psi=c.psi, p=rates[0], q=rates[1], r=rates[2], residual=resid, residual_norm=norm,
        lateral_residual=float(np.linalg.norm(resid[[1, 3, 5]])), nfev=pb.nfev, unknowns=unknowns,
    )


def _thrust_start(pb: _Problem) -> tuple[float, float]:
    if pb.model.engine_model:
        lo, hi = pb.model.n1_limits()
        return 0.5 * (lo + hi), 0.1 * (hi - lo)
    m = float(pb.row0[I_CTRL + len(CONTROLS) + 4 + 6])  # mass column
    return 0.0, 0.1 * m * pb.model.gravity


def trim_longitudinal(
    model: SimModel, inputs: SimInputs, condition: TrimCondition | None = None, *,
    theta: np.ndarray | None = None, active: np.ndarray | None = None, pitch: PitchControl = "de",
    tol: float = 1e-10,
) -> TrimResult:
    """Wings-level trim: α, pitch control and thrust for u̇ = ẇ = q̇ = 0 at V, h, γ.

    *condition* defaults to ``inputs.initial`` (the recorded initial condition); mass, the other
    controls and the recorded thrust come from the inputs at t0.  Raises
    :class:`~aerofit.errors.TrimError` when no trim exists within the limits.
    """
    cond = _condition(inputs, condition)
    pb = _Problem(model, inputs, cond, theta, active)
    thr0, thr_scale = _thrust_start(pb)
    tname = pb.thrust_name()

    def fun(z: np.ndarray) -> np.ndarray:
        xdot, _ = pb.evaluate(z[0], 0.0, 0.0, z[0] + cond.gamma, (0.0, 0.0, 0.0), {pitch: z[1]}, z[2])
        return np.array([xdot[3], xdot[5], xdot[11]])

    z, norm = pb.solve(fun, np.array([0.05, 0.0, thr0]), ["alpha", pitch, tname],
                       np.array([0.05, 0.05, thr_scale]), tol, "longitudinal")
    return _result("longitudinal", pb, z[0], 0.0, 0.0, z[0] + cond.gamma, (0.0, 0.0, 0.0), {pitch: z[1]}, z[2], norm,
                   {"alpha": z[0], pitch: z[1], tname: z[2]})


def trim_general(
    model: SimModel, inputs: SimInputs, condition: TrimCondition | None = None, *,
    theta: np.ndarray | None = None, active: np.ndarray | None = None, pitch: PitchControl = "de",
    tol: float = 1e-10,
) -> TrimResult:
    """Six-degree-of-freedom trim at V, h, γ, β and heading rate ψ̇ (steady sideslip or turn).

    Solves α, θ, φ, the pitch control, δa, δr and thrust so that all six body accelerations
    vanish and the air-mass flight-path angle equals γ.  Starts from the longitudinal trim.
    """
    cond = _condition(inputs, condition)
    try:
        lon = trim_longitudinal(model, inputs, TrimCondition(cond.V, cond.h, cond.gamma, psi=cond.psi), theta=theta,
                                active=active, pitch=pitch, tol=np.inf)
        a0, th0, p0, thr0 = lon.alpha, lon.theta, lon.controls[pitch], (lon.n1 if lon.n1 is not None else lon.thrust_dx)
    except TrimError:
        a0, th0, p0 = 0.05, 0.05 + cond.gamma, 0.0
        thr0 = _thrust_start(_Problem(model, inputs, cond, theta, active))[0]
    pb = _Problem(model, inputs, cond, theta, active)
    _, thr_scale = _thrust_start(pb)
    tname = pb.thrust_name()
    psidot = cond.turn_rate
    sg = np.sin(cond.gamma)

    def unpack(z: np.ndarray) -> tuple[float, float, float, tuple[float, float, float], dict[str, float], float]:
        alpha, theta_, phi = z[0], z[1], z[2]
        rates = (-psidot * np.sin(theta_), psidot * np.sin(phi) * np.cos(theta_), psidot * np.cos(phi) * np.cos(theta_))
        return alpha, theta_, phi, rates, {pitch: z[3], "da": z[4], "dr": z[5]}, z[6]

    def fun(z: np.ndarray) -> np.ndarray:
        alpha, theta_, phi, rates, ctrls, thr = unpack(z)
        xdot, _ = pb.evaluate(alpha, cond.beta, phi, theta_, rates, ctrls, thr)
        v_air = body_velocity(np.asarray(cond.V, float), np.asarray(alpha, float), np.asarray(cond.beta, float))
        v_ned = euler_to_dcm(np.asarray(phi, float), np.asarray(theta_, float), np.asarray(cond.psi, float)).T @ v_air
        return np.array([xdot[3], xdot[4], xdot[5], xdot[10], xdot[11], xdot[12], -v_ned[2] / cond.V - sg])

    # bank guess: coordinated-turn relation tan φ = ψ̇ V / g
    phi0 = float(np.arctan(psidot * cond.V / model.gravity)) if psidot else cond.phi * 0.0
    z0 = np.array([a0, th0, phi0, p0, 0.0, 0.0, thr0])
    names = ["alpha", "theta", "phi", pitch, "da", "dr", tname]
    z, norm = pb.solve(fun, z0, names, np.array([0.05, 0.05, 0.1, 0.05, 0.05, 0.05, thr_scale]), tol, "general")
    alpha, theta_, phi, rates, ctrls, thr = unpack(z)
    return _result("general", pb, alpha, cond.beta, phi, theta_, rates, ctrls, thr, norm, dict(zip(names, z, strict=True)))


def _condition(inputs: SimInputs, condition: TrimCondition | None) -> TrimCondition:
    if condition is not None:
        return condition
    if inputs.initial is None:
        raise TrimError(f"inputs {inputs.name!r} carry no recorded initial condition (V, h); pass condition=TrimCondition(...)")
    return inputs.initial
