"""Flight vs simulation: fly each maneuver with a model and score it against the flight record.

The paper validates the upgraded model by flying the 6-DOF simulation, trimmed at each maneuver's
recorded initial condition and driven by the recorded surface deflections (as increments about
the trim), and overlaying flight, original model and updated model (Figs. 4–6).  This module does
that for any number of models at once:

* :func:`fly_maneuver` -- one maneuver, one model → simulated output histories (or the reason the
  trim or the simulation failed: a diverging run is reported, never hidden);
* :func:`compare_models` -- every maneuver × every model, with per-channel Theil statistics and
  RMS errors (:class:`ChannelScore`), per-axis means, and the Part 60 style objective checks of
  :mod:`aerofit.validate.qualification`.

Axes: longitudinal channels ``alpha q theta az V``; lateral-directional ``beta p r phi ay``.
A maneuver is scored on the axis of its type (elevator → longitudinal, aileron/rudder/bank →
lateral-directional) so that an unexcited axis's noise does not dilute the comparison.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..aero.model import AeroModel
from ..aircraft import Aircraft
from ..errors import AerofitError, SimulationError, TrimError, missing_channel
from ..estimate.statistics import theil
from .qualification import CheckResult, qualify

LONGITUDINAL_CHANNELS: tuple[str, ...] = ("alpha", "q", "theta", "az", "V")
LATERAL_CHANNELS: tuple[str, ...] = ("beta", "p", "r", "phi", "ay")
AXES: dict[str, tuple[str, ...]] = {"longitudinal": LONGITUDINAL_CHANNELS, "lateral-directional": LATERAL_CHANNELS}


def axis_of(maneuver_type: str) -> str:
    """The axis a maneuver type excites (``"longitudinal"`` or ``"lateral-directional"``)."""
    mt = maneuver_type.lower()
    if any(k in mt for k in ("elevator", "longitudinal", "pitch", "stabilizer")):
        return "longitudinal"
    return "lateral-directional"


@dataclass(frozen=True)
class FlownManeuver:
    """Simulated outputs of one maneuver with one model (``ok`` False: ``message`` says why)."""

    maneuver_id: str
    model: str
    ok: bool
    message: str
    t: np.ndarray
    outputs: dict[str, np.ndarray]
    trim: dict[str, float] = field(default_factory=dict)
    diverged_at: float = float("nan")


def fly_maneuver(model: AeroModel, aircraft: Aircraft, th: Any, meta: Mapping[str, Any], *, label: str = "",
                 channels: Sequence[str] = LONGITUDINAL_CHANNELS + LATERAL_CHANNELS,
                 thrust: Literal["recorded", "engine", "none"] = "recorded",
                 wind_ned: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0), n_avg: int = 5, substeps: int = 1,
                 sim_model: Any = None) -> FlownManeuver:
    """Trim *model* at the recorded initial condition of *th* and fly the recorded surfaces.

    Parameters
    ----------
    th : TimeHistory with the standard channels (``V``, ``h``, Euler angles, rates, controls, thrust
        or N1, mass properties or ``fuel_mass``).
    meta : maneuver metadata (configuration, flap, gear, interconnect).
    thrust : ``"recorded"`` (thrust channels) or ``"engine"`` (N1 and the engine table).
    wind_ned : the wind estimate [m/s] from the calibration, (3,) or per sample (n, 3) (the
        block's wind plus the maneuver's estimated gusts, :func:`calibrated_wind_histories`),
        so that the simulated inertial and air-relative motion differ as in flight.
    sim_model : a :class:`aerofit.sim.SimModel` of *model* to reuse (its compiled aero tables are
        built once per model, not once per maneuver).
    """
    from ..sim import SimModel, TrimCondition, build_inputs, simulate
    from ..sim.trim import trim_general, trim_longitudinal

    mid = str(meta.get("maneuver_id", "") or getattr(th, "name", ""))
    name = label or model.name
    t = np.asarray(th.t, float)
    try:
        sm = sim_model if sim_model is not None else SimModel(aircraft, aero=model, engine_model=(thrust == "engine"))
        # the day's ISA temperature deviation sets the speed of sound and hence Mach and q̄ (~3 % at
        # 10 K); the campaign metadata carries it as extra.isa_delta_T
        extra = meta.get("extra") or {}
        delta_T = float(extra.get("isa_delta_T", meta.get("isa_delta_T", 0.0)) or 0.0)
        ins = build_inputs(aircraft, th, meta=dict(meta), thrust=thrust, wind_ned=wind_ned, n_avg=n_avg, name=mid,
                           delta_T=delta_T)
        cond = ins.initial if ins.initial is not None else TrimCondition.from_history(th, n_avg=n_avg)
        # lateral-directional maneuvers: six-degree-of-freedom trim (aileron and rudder against the
        # model's own roll/yaw biases, recorded sideslip and turn rate); longitudinal: wings level
        lateral = (axis_of(str(meta.get("maneuver_type") or "")) == "lateral-directional"
                   or abs(cond.beta) > np.deg2rad(0.5) or abs(cond.turn_rate) > np.deg2rad(0.2))
        trim = (trim_general if lateral else trim_longitudinal)(sm, ins, cond)
        res = simulate(sm, ins, trim, mode="increments", substeps=substeps, names=[mid])
    except (TrimError, SimulationError) as exc:
        return FlownManeuver(mid, name, False, f"{type(exc).__name__}: {exc}", t, {})
    n = res.valid_length(0)
    outs = {}
    for c in channels:
        y = np.full(t.size, np.nan)
        y[:n] = res.output(c)[0, :n]
        outs[c] = y
    msg = "" if not res.diverged[0] else f"simulation diverged at t = {res.diverged_at[0]:.2f} s: {res.reasons[0]}"
    return FlownManeuver(mid, name, not bool(res.diverged[0]), msg, t, outs,
                         {k: float(v) for k, v in trim.controls.items()}, float(res.diverged_at[0]))


@dataclass(frozen=True)
class ChannelScore:
    channel: str
    F: float
    U: float
    Ub: float
    Uv: float
    Uc: float
    rms: float

    def to_dict(self) -> dict[str, float | str]:
        return {"channel": self.channel, "F": self.F, "U": self.U, "Ub": self.Ub, "Uv": self.Uv, "Uc": self.Uc,
                "rms": self.rms}


def score(flight: np.ndarray, sim: np.ndarray, channel: str) -> ChannelScore:
    """Theil statistics and RMS error of a simulated channel against flight (finite samples only)."""
    ok = np.isfinite(flight) & np.isfinite(sim)
    if ok.sum() < 3:
        return ChannelScore(channel, float("nan"), float("nan"), float("nan"), float("nan"), float("nan"), float("nan"))
    s = theil(flight[ok], sim[ok])
    return ChannelScore(channel, s.F, s.U, s.Ub, s.Uv, s.Uc, float(np.sqrt(np.mean((flight[ok] - sim[ok]) ** 2))))


@dataclass
class ManeuverValidation:
    """One maneuver: flight beside every model."""

    maneuver_id: str
    maneuver_type: str
    axis: str
    mach: float
    configuration: str
    holdout: bool
    t: np.ndarray
    flight: dict[str, np.ndarray]
    controls: dict[str, np.ndarray]
    flown: dict[str, FlownManeuver]
    scores: dict[str, list[ChannelScore]]
    checks: dict[str, list[CheckResult]]

    def axis_F(self, model: str) -> float:
        """Mean Theil F [%] over the maneuver's axis channels (NaN when the model failed)."""
        v = [s.F for s in self.scores.get(model, ())]
        return float(np.mean(v)) if v and np.all(np.isfinite(v)) else float("nan")

    def passed(self, model: str) -> tuple[int, int]:
        cs = self.checks.get(model, [])
        return sum(c.passed for c in cs), len(cs)

    def to_dict(self) -> dict[str, Any]:
        return {
            "maneuver": self.maneuver_id, "maneuver_type": self.maneuver_type, "axis": self.axis, "mach": self.mach,
            "configuration": self.configuration, "holdout": self.holdout,
            "models": {m: {"ok": f.ok, "message": f.message, "axis_F": self.axis_F(m),
                           "channels": [s.to_dict() for s in self.scores.get(m, [])],
                           "checks": [{"test": c.test, "name": c.name, "passed": c.passed, "message": c.message,
                                       "criteria": c.criteria} for c in self.checks.get(m, [])]}
                       for m, f in self.flown.items()},
        }


@dataclass
class ValidationResult:
    models: tuple[str, ...]
    maneuvers: list[ManeuverValidation]

    def summary(self, holdout_only: bool = False) -> dict[str, dict[str, dict[str, float]]]:
        """axis → model → {F (mean Theil F %), checks_passed, checks_total, n, failed}."""
        out: dict[str, dict[str, dict[str, float]]] = {}
        for axis in AXES:
            items = [v for v in self.maneuvers if v.axis == axis and (v.holdout or not holdout_only)]
            out[axis] = {}
            for m in self.models:
                Fs = [v.axis_F(m) for v in items]
                good = [f for f in Fs if np.isfinite(f)]
                passed = sum(v.passed(m)[0] for v in items)
                total = sum(v.passed(m)[1] for v in items)
                out[axis][m] = {"F": float(np.mean(good)) if good else float("nan"), "checks_passed": float(passed),
                                "checks_total": float(total), "n": float(len(items)),
                                "failed": float(len(Fs) - len(good))}
        return out

    def _repr_html_(self) -> str:
        """Jupyter: per axis, all maneuvers and those held out, each model's mean Theil F and the
        qualification checks passed."""
        from ..htmlrepr import result_html

        rows = []
        for label, only in (("all", False), ("held out", True)):
            for axis, by_model in self.summary(only).items():
                rows.append([f"{label}: {axis}", *(f"{s['F']:.1f} % ({int(s['checks_passed'])}/{int(s['checks_total'])})"
                                                   if s["n"] else "-" for s in by_model.values())])
        stats: list[tuple[str, Any]] = [("maneuvers", len(self.maneuvers)),
                                        ("held out", sum(bool(v.holdout) for v in self.maneuvers))]
        return result_html("validation: mean Theil F (checks passed)", ["set: axis", *self.models], rows, stats)

    def to_dict(self) -> dict[str, Any]:
        return {"models": list(self.models), "summary": self.summary(), "summary_holdout": self.summary(True),
                "maneuvers": [v.to_dict() for v in self.maneuvers]}


def calibrated_wind_histories(maneuvers: Sequence[Any], calibrations: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Maneuver id → NED wind [m/s] at each of its samples, (n, 3): the block wind of its
    successful calibration (*calibrations*: maneuver id → Calibration; maneuvers without one
    are left out) plus that calibration's estimate of the maneuver's own slow gusts (option
    ``wind_variation``; without it, the block wind on every sample).  The gusts come from the
    air data and the inertial data alone, not from any aerodynamic model, so every model
    validated is flown in the same air."""
    out: dict[str, np.ndarray] = {}
    for m in maneuvers:
        cal = calibrations.get(str(m.id))
        if cal is not None:
            out[str(m.id)] = cal.wind_history(np.asarray(m.data.t, float), str(m.id))
    return out


def compare_models(models: Mapping[str, AeroModel], maneuvers: Sequence[Any], aircraft: Aircraft, *,
                   holdout: Sequence[str] = (), winds: Mapping[str, Sequence[float] | np.ndarray] | None = None,
                   thrust: Literal["recorded", "engine", "none"] = "recorded") -> ValidationResult:
    """Fly every maneuver with every model and score them against flight.

    Parameters
    ----------
    models : label → AeroModel (e.g. ``{"baseline": ..., "updated": ...}``)
    maneuvers : Maneuver objects (``.meta``, ``.data``) carrying the corrected standard channels
    holdout : ids of maneuvers not used in estimation (flagged in the result and its summary)
    winds : maneuver id → wind NED [m/s] from the calibration, (3,) or (n, 3) (default calm)
    """
    from ..sim import SimModel

    out: list[ManeuverValidation] = []
    sims = {label: SimModel(aircraft, aero=model, engine_model=(thrust == "engine")) for label, model in models.items()}
    for m in maneuvers:
        meta = m.meta.to_dict() if hasattr(m.meta, "to_dict") else dict(m.meta)
        th = m.data
        mid = str(m.id)
        mtype = str(meta.get("maneuver_type") or "")
        axis = axis_of(mtype)
        chans = AXES[axis]
        for c in chans + ("V", "h"):
            if c not in th:
                raise missing_channel(c, list(th), where=f"maneuver {mid!r}", needed_by="validation")
        flight = {c: np.asarray(th[c], float) for c in LONGITUDINAL_CHANNELS + LATERAL_CHANNELS if c in th}
        controls = {c: np.asarray(th[c], float) for c in ("de", "da", "dr", "dsp") if c in th}
        wind = np.asarray((winds or {}).get(mid, (0.0, 0.0, 0.0)), dtype=float)
        flown: dict[str, FlownManeuver] = {}
        scores: dict[str, list[ChannelScore]] = {}
        checks: dict[str, list[CheckResult]] = {}
        for label, model in models.items():
            try:
                fm = fly_maneuver(model, aircraft, th, meta, label=label, thrust=thrust, wind_ned=wind,
                                  sim_model=sims[label])
            except AerofitError as exc:  # bad inputs for this maneuver: report, go on with the others
                fm = FlownManeuver(mid, label, False, f"{type(exc).__name__}: {exc}", np.asarray(th.t), {})
            flown[label] = fm
            if fm.outputs:
                scores[label] = [score(flight[c], fm.outputs[c], c) for c in chans]
                if fm.ok:
                    try:
                        checks[label] = qualify(mtype, np.asarray(th.t), flight, fm.outputs, controls)
                    except (ValueError, np.linalg.LinAlgError) as exc:
                        checks[label] = [CheckResult("-", "objective tests", False, [], f"could not evaluate: {exc}")]
        out.append(ManeuverValidation(mid, mtype, axis, float(meta.get("mach_nominal", meta.get("mach", np.nan))),
                                      str(meta.get("configuration") or ""), mid in set(holdout), np.asarray(th.t),
                                      flight, controls, flown, scores, checks))
    return ValidationResult(tuple(models), out)


__all__ = ["AXES", "LATERAL_CHANNELS", "LONGITUDINAL_CHANNELS", "ChannelScore", "FlownManeuver", "ManeuverValidation",
           "ValidationResult", "axis_of", "calibrated_wind_histories", "compare_models",
           "fly_maneuver", "score"]
