"""One options object per stage, and the files that carry them.

Each stage of the workflow reads one options object.  The same keys come from three places,
all checked against it:

* the stage's section of a campaign file (``aerofit run CAMPAIGN.toml``),
* a stand-alone ``--options FILE.toml`` holding the section's keys at its top level,
* the stage's command-line flags, which override the file.

=============  ===================  ==============================================================
stage          campaign section     options object
=============  ===================  ==============================================================
preprocess     ``[preprocess]``     :class:`aerofit.preprocess.PreprocessOptions`
calibrate      ``[calibration]``    :class:`aerofit.preprocess.CompatibilityOptions`
reconstruct    ``[reconstruct]``    :class:`aerofit.reconstruct.ReconstructOptions`
fit-ee         ``[estimation]``     :class:`EquationErrorStageOptions`
fit-oe         ``[output_error]``   :class:`OutputErrorStageOptions`
blend          ``[blend]``          :class:`BlendStageOptions`
validate       ``[validation]``     :class:`ValidateStageOptions`
=============  ===================  ==============================================================

An unknown key is an error that names the file, the section and the key, with the allowed
keys; a value of the wrong kind names the key and what was expected.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import SchemaError, suggest

# Held out of estimation, flown in validation.  Not the roll captures without the interconnect:
# they are the only maneuvers in which aileron and spoiler move independently (paper), so the
# equation error needs them to separate Cl_da from Cl_dsp.
DEFAULT_HOLDOUT_TYPES: tuple[str, ...] = ("elevator_doublet", "bank_to_bank_interconnect")
DEFAULT_BASE_GROUPS: dict[str, str] = {"longitudinal": "CCGU-lon", "lateral": "CCGU-lat"}
UNCERTAINTY_SOURCES_EE: tuple[str, ...] = ("calibration",)


def check_keys(d: Mapping[str, Any], allowed: set[str] | frozenset[str], where: str) -> None:
    """Every key of *d* in *allowed*, else a SchemaError naming *where*, the key and the allowed list."""
    for k in d:
        if k not in allowed:
            raise SchemaError(f"unknown key {k!r} in {where}{suggest(str(k), allowed)}; allowed: {sorted(allowed)}")


def check_types(cls: Any, d: Mapping[str, Any], where: str) -> None:
    """Each value of *d* of the kind of its field's default in dataclass *cls* (a number where the
    default is a number, a list where it is a list, ...); a SchemaError naming the key otherwise.
    Fields whose default is None take any value (their own checks apply)."""
    kinds = ((bool, (bool,), "true or false"), (float, (int, float), "a number"), (int, (int,), "an integer"),
             (str, (str,), "a string"), (tuple, (list, tuple), "a list"), (list, (list, tuple), "a list"),
             (dict, (Mapping,), "a table"))
    for f in dataclasses.fields(cls):
        if f.name not in d:
            continue
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
        v = d[f.name]
        for kind, accepted, said in kinds:
            if isinstance(default, kind):
                if not isinstance(v, accepted) or (kind is not bool and isinstance(v, bool)):
                    raise SchemaError(f"{where}: {f.name} must be {said}, got {v!r}")
                break


def _str_tuple(v: Any, key: str, where: str) -> tuple[str, ...]:
    if isinstance(v, str) or not isinstance(v, (list, tuple)) or not all(isinstance(x, str) for x in v):
        raise SchemaError(f"{where} {key} must be a list of names, got {v!r}")
    return tuple(v)


@dataclass(frozen=True)
class EquationErrorStageOptions:
    """The equation-error stage (``[estimation]``).

    base_groups : analysis group of the base model per axis (``longitudinal``, ``lateral``);
        the other groups of an axis (names ending ``-lon`` / ``-lat``) are fitted as
        configuration increments against it, the base frozen.
    holdout_types : maneuver types kept out of estimation and flown in validation only.
    uncertainty : what the standard errors also carry (``std_total``): ``"calibration"``, the
        sensor calibration's covariance propagated through correction and reconstruction.
    band_hz : fit in the band below this frequency [Hz]; not given (``None``) or ``"auto"``: the
        band chosen per fit from the data's noise spectrum (``EquationError(band_hz="auto")``);
        ``"none"``: every frequency.  Below the smoothers' roll-off of the reconstructed
        coefficients and above the maneuvers' content, the smoothing does not bias the control
        and rate derivatives.
    """

    base_groups: Mapping[str, str] = field(default_factory=lambda: dict(DEFAULT_BASE_GROUPS))
    holdout_types: tuple[str, ...] = DEFAULT_HOLDOUT_TYPES
    uncertainty: tuple[str, ...] = ()
    band_hz: float | str | None = None

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], origin: str = "options") -> EquationErrorStageOptions:
        where = f"{origin}: [estimation]"
        check_keys(d, {f.name for f in dataclasses.fields(cls)}, f"[estimation] of {origin}")
        band = d.get("band_hz")
        if band is not None and band not in ("auto", "none") and not (
                isinstance(band, (int, float)) and not isinstance(band, bool) and band > 0 and math.isfinite(band)):
            raise SchemaError(f"{where} band_hz must be a positive frequency in Hz, \"auto\" or \"none\", "
                              f"got {band!r}")
        unc = d.get("uncertainty", [])
        if not isinstance(unc, (list, tuple)) or any(u not in UNCERTAINTY_SOURCES_EE for u in unc):
            raise SchemaError(f"{where} uncertainty must be a list of sources from "
                              f"{list(UNCERTAINTY_SOURCES_EE)}, got {unc!r}")
        bg = d.get("base_groups", DEFAULT_BASE_GROUPS)
        if not isinstance(bg, Mapping) or set(bg) - {"longitudinal", "lateral"} or \
                not all(isinstance(v, str) for v in bg.values()):
            raise SchemaError(f"{where} base_groups must map 'longitudinal' and 'lateral' to group names, got {bg!r}")
        return cls(base_groups={**DEFAULT_BASE_GROUPS, **dict(bg)},
                   holdout_types=_str_tuple(d.get("holdout_types", list(DEFAULT_HOLDOUT_TYPES)), "holdout_types", where),
                   uncertainty=tuple(unc),
                   band_hz=band if band is None or isinstance(band, str) else float(band))

    def to_dict(self) -> dict[str, Any]:
        return {"base_groups": dict(self.base_groups), "holdout_types": list(self.holdout_types),
                "uncertainty": list(self.uncertainty), "band_hz": self.band_hz}


#: Solvers of the output-error stage and of ``aerofit fit-oe --solver``.
OE_SOLVERS: tuple[str, ...] = ("nl2sol", "gauss-newton", "trf", "lm")
#: How the output-error stage starts each maneuver, and how it applies the recorded controls.
OE_TRIMS: tuple[str, ...] = ("general", "longitudinal", "none")
OE_CONTROLS: tuple[str, ...] = ("about_trim", "recorded")


@dataclass(frozen=True)
class OutputErrorStageOptions:
    """The output-error stage (``[output_error]``): per-maneuver corrections, averaged per Mach.

    estimate : the model parameters corrected (each an additive increment to the
        equation-error value).
    outputs : the measured outputs matched by the simulation.
    maneuver_types : the maneuver types fitted.
    uncertainty : what the standard errors also carry (``std_total``): ``"calibration"`` (the
        sensor calibration's covariance), ``"turbulence"`` (gusts the fit does not model,
        simulated, ``turbulence_draws`` histories per maneuver).
    turbulence_draws : gust histories simulated per maneuver for ``"turbulence"`` (at least 2).
    solver : ``"nl2sol"`` (adaptive trust-region solver, the ML noise covariance re-estimated
        between solves) or ``"gauss-newton"`` (the noise covariance re-estimated at every
        iterate: the same optimum in fewer simulations).
    method : ``"output-error"`` (the simulation fits the outputs) or ``"filter-error"`` (a
        Kalman filter on the simulation, turbulence estimated as process noise: docs/FILTER_ERROR.md).
    process_noise : filter error: the states carrying process noise (gust states ``u_g v_g
        w_g``, or physical states); empty: chosen from the outputs (``v_g`` lateral, ``w_g``
        longitudinal, ``u_g`` with ``V``).
    gust_scale_length : filter error: the gust states' scale length [m] (time constant L/V).
    gust_model : filter error: ``"dryden"`` (u first order, v and w second order) or
        ``"first-order"`` shaping filters of the gust states.
    filter_gain : filter error: ``"steady"`` (one gain per maneuver, from the simulation
        linearized at its start) or ``"time-varying"`` (a gain per sample, the covariance
        propagated along the simulation linearized at every predicted state).
    initial_states : states whose initial values are estimated per maneuver as offsets from the
        stage's trim at the first sample (``V alpha beta theta phi p q r ...``: a record that
        does not start in trim); default none.
    output_biases : outputs with a bias estimated per maneuver; default none.
    trim : how each maneuver starts: ``"general"`` (default: a six-degree-of-freedom trim at
        its first sample), ``"longitudinal"`` (a longitudinal trim) or ``"none"`` (the first
        recorded samples as they are, for a record that does not start in trim; with
        ``initial_states`` to estimate their offsets).
    controls : ``"about_trim"`` (default: the recorded control histories about their trimmed
        values) or ``"recorded"`` (as recorded).
    """

    estimate: tuple[str, ...] = ("Cn_beta", "Cn_rs", "Cn_dr")
    outputs: tuple[str, ...] = ("beta", "p", "r", "phi", "ay")
    maneuver_types: tuple[str, ...] = ("rudder_doublet", "rudder_3211")
    uncertainty: tuple[str, ...] = ()
    turbulence_draws: int = 16
    solver: str = "nl2sol"
    method: str = "output-error"
    process_noise: tuple[str, ...] = ()
    gust_scale_length: float = 533.4
    gust_model: str = "dryden"
    filter_gain: str = "steady"
    initial_states: tuple[str, ...] = ()
    output_biases: tuple[str, ...] = ()
    trim: str = "general"
    controls: str = "about_trim"

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], origin: str = "options") -> OutputErrorStageOptions:
        from ..errors import EstimationError
        from ..estimate.uncertainty.oe_uncertainty import check_sources

        where = f"{origin}: [output_error]"
        check_keys(d, {f.name for f in dataclasses.fields(cls)}, f"[output_error] of {origin}")
        default = cls()
        unc = d.get("uncertainty", [])
        if unc:
            try:
                check_sources(unc, f"{where} uncertainty")
            except EstimationError as exc:
                raise SchemaError(str(exc)) from None
        draws = d.get("turbulence_draws", default.turbulence_draws)
        if not isinstance(draws, int) or isinstance(draws, bool) or draws < 2:
            raise SchemaError(f"{where} turbulence_draws must be an integer >= 2, got {draws!r}")
        solver = d.get("solver", default.solver)
        if solver not in OE_SOLVERS:
            raise SchemaError(f"{where} solver must be one of {list(OE_SOLVERS)}, got {solver!r}")
        method = d.get("method", default.method)
        if method not in ("output-error", "filter-error"):
            raise SchemaError(f"{where} method must be 'output-error' or 'filter-error', got {method!r}")
        pn = _str_tuple(d.get("process_noise", []), "process_noise", where)
        from ..estimate.filter_error.nonlinear import PROCESS_NOISE_NAMES

        for name in pn:
            if name not in PROCESS_NOISE_NAMES:
                raise SchemaError(f"{where} process_noise: {name!r} is not a filter state{suggest(name, PROCESS_NOISE_NAMES)}; "
                                  f"choose from {list(PROCESS_NOISE_NAMES)}")
        L = d.get("gust_scale_length", default.gust_scale_length)
        if not isinstance(L, (int, float)) or isinstance(L, bool) or not (L > 0 and math.isfinite(L)):
            raise SchemaError(f"{where} gust_scale_length must be a positive length [m], got {L!r}")
        if method == "filter-error" and "turbulence" in unc:
            raise SchemaError(f"{where} uncertainty 'turbulence' is output error's: filter error estimates the "
                              "turbulence as process noise (its σ already hold it); leave it out")
        gm = d.get("gust_model", default.gust_model)
        if gm not in ("dryden", "first-order"):
            raise SchemaError(f"{where} gust_model must be 'dryden' or 'first-order', got {gm!r}")
        from ..estimate.output_error._sim import INITIAL_STATE_NAMES
        from ..estimate.output_error.estimator import FILTER_GAINS

        x0s = _str_tuple(d.get("initial_states", []), "initial_states", where)
        trim = d.get("trim", default.trim)
        if trim not in OE_TRIMS:
            raise SchemaError(f"{where} trim must be one of {list(OE_TRIMS)}, got {trim!r}")
        controls = d.get("controls", default.controls)
        if controls not in OE_CONTROLS:
            raise SchemaError(f"{where} controls must be one of {list(OE_CONTROLS)}, got {controls!r}")
        for name in x0s:
            if name not in INITIAL_STATE_NAMES:
                raise SchemaError(f"{where} initial_states: {name!r} is not a state{suggest(name, INITIAL_STATE_NAMES)}; "
                                  f"choose from {list(INITIAL_STATE_NAMES)}")

        fg = d.get("filter_gain", default.filter_gain)
        if fg not in FILTER_GAINS:
            raise SchemaError(f"{where} filter_gain must be one of {list(FILTER_GAINS)}, got {fg!r}")
        return cls(estimate=_str_tuple(d.get("estimate", list(default.estimate)), "estimate", where),
                   outputs=_str_tuple(d.get("outputs", list(default.outputs)), "outputs", where),
                   maneuver_types=_str_tuple(d.get("maneuver_types", list(default.maneuver_types)),
                                             "maneuver_types", where),
                   uncertainty=_str_tuple(list(unc), "uncertainty", where), turbulence_draws=draws,
                   solver=solver, method=method, process_noise=pn, gust_scale_length=float(L),
                   gust_model=gm, filter_gain=fg,
                   initial_states=x0s, output_biases=_str_tuple(d.get("output_biases", []), "output_biases", where),
                   trim=trim, controls=controls)

    def to_dict(self) -> dict[str, Any]:
        return {"estimate": list(self.estimate), "outputs": list(self.outputs),
                "maneuver_types": list(self.maneuver_types), "uncertainty": list(self.uncertainty),
                "turbulence_draws": self.turbulence_draws, "solver": self.solver, "method": self.method,
                "process_noise": list(self.process_noise), "gust_scale_length": self.gust_scale_length,
                "gust_model": self.gust_model, "filter_gain": self.filter_gain,
                "initial_states": list(self.initial_states), "output_biases": list(self.output_biases),
                "trim": self.trim, "controls": self.controls}

    def estimator_options(self) -> dict[str, Any]:
        """The keywords of :class:`~aerofit.estimate.output_error.estimator.OutputErrorEstimator`
        these options set besides the estimate and the outputs."""
        kw: dict[str, Any] = {"solver": self.solver}
        if self.initial_states:
            kw["initial_states"] = self.initial_states
        if self.output_biases:
            kw["output_biases"] = self.output_biases
        if self.method == "filter-error":
            kw.update(method=self.method, process_noise=self.process_noise or None,
                      gust_scale_length=self.gust_scale_length, gust_model=self.gust_model)
            if self.filter_gain != "steady":
                kw["filter_gain"] = self.filter_gain
        return kw


@dataclass(frozen=True)
class BlendStageOptions:
    """The blend stage (``[blend]``).

    band : width of the transition band from the identified model to the baseline at the edge
        of the flown envelope, per variable (``alpha`` [rad], ``mach``).
    """

    band: Mapping[str, float] = field(default_factory=lambda: {"alpha": math.radians(2.0), "mach": 0.03})

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], origin: str = "options") -> BlendStageOptions:
        where = f"{origin}: [blend]"
        check_keys(d, {"band"}, f"[blend] of {origin}")
        band = d.get("band", cls().band)
        if not isinstance(band, Mapping) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0
                                                    for v in band.values()):
            raise SchemaError(f"{where} band must map variables to positive widths, got {band!r}")
        return cls(band={str(k): float(v) for k, v in band.items()})

    def to_dict(self) -> dict[str, Any]:
        return {"band": dict(self.band)}


@dataclass(frozen=True)
class ValidateStageOptions:
    """The validation stage (``[validation]``).

    holdout_types : maneuver types scored apart as held out (flown, never fitted); default the
        equation-error stage's.
    thrust : ``"recorded"`` (the thrust channels of each maneuver) or ``"engine"`` (the
        aircraft's engine model).
    """

    holdout_types: tuple[str, ...] = DEFAULT_HOLDOUT_TYPES
    thrust: str = "recorded"

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], origin: str = "options") -> ValidateStageOptions:
        where = f"{origin}: [validation]"
        check_keys(d, {"holdout_types", "thrust"}, f"[validation] of {origin}")
        thrust = d.get("thrust", "recorded")
        if thrust not in ("recorded", "engine"):
            raise SchemaError(f"{where} thrust must be 'recorded' or 'engine', got {thrust!r}")
        return cls(holdout_types=_str_tuple(d.get("holdout_types", list(DEFAULT_HOLDOUT_TYPES)), "holdout_types",
                                            where), thrust=str(thrust))

    def to_dict(self) -> dict[str, Any]:
        return {"holdout_types": list(self.holdout_types), "thrust": self.thrust}


# stage -> campaign-file section
SECTIONS: dict[str, str] = {"preprocess": "preprocess", "calibrate": "calibration", "reconstruct": "reconstruct",
                            "fit-ee": "estimation", "fit-oe": "output_error", "blend": "blend",
                            "validate": "validation"}


def stage_options(stage: str, d: Mapping[str, Any], origin: str) -> Any:
    """The options object of *stage* from the mapping *d*: the stage's section of the campaign
    file or the options file *origin* (named in every error)."""
    section = SECTIONS.get(stage)
    if section is None:
        raise SchemaError(f"stage {stage!r} has no options{suggest(stage, SECTIONS)}; stages: {list(SECTIONS)}")
    where = f"[{section}] of {origin}"
    if stage == "preprocess":
        from ..preprocess.pipeline import PreprocessOptions

        check_keys(d, {f.name for f in dataclasses.fields(PreprocessOptions)}, where)
        check_types(PreprocessOptions, d, where)
        try:
            return PreprocessOptions.from_dict(d)
        except (TypeError, ValueError) as exc:
            raise SchemaError(f"{origin}: [{section}] {exc}") from None
    if stage == "calibrate":
        from ..preprocess.compatibility import CompatibilityOptions

        try:
            opts = CompatibilityOptions.from_dict(d)
        except SchemaError as exc:
            raise SchemaError(f"{origin} [{section}]: {exc}") from None
        check_types(CompatibilityOptions, d, where)
        return opts
    if stage == "reconstruct":
        from ..reconstruct.coefficients import ReconstructOptions

        check_keys(d, {f.name for f in dataclasses.fields(ReconstructOptions)}, where)
        check_types(ReconstructOptions, d, where)
        try:
            return ReconstructOptions(**dict(d))
        except (TypeError, ValueError) as exc:
            raise SchemaError(f"{origin}: [{section}] {exc}") from None
    cls = {"fit-ee": EquationErrorStageOptions, "fit-oe": OutputErrorStageOptions, "blend": BlendStageOptions,
           "validate": ValidateStageOptions}[stage]
    return cls.from_dict(d, origin)  # type: ignore[attr-defined]


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """The parsed TOML file *path* (:func:`aerofit.tomlfile.load_toml`, errors as SchemaError)."""
    from ..tomlfile import load_toml

    return load_toml(path, what)


def read_options_file(path: str | Path, stage: str) -> dict[str, Any]:
    """The keys of an ``--options FILE.toml`` for *stage*, checked (the file names itself in errors)."""
    p = Path(path)
    doc = read_toml(p, "options file")
    if stage not in SECTIONS:
        raise SchemaError(f"stage {stage!r} takes no options file; stages that do: {list(SECTIONS)}")
    stage_options(stage, doc, f"options file {p}")
    return doc


def toml_text(d: Mapping[str, Any]) -> str:
    """An options mapping as TOML (strings, numbers, booleans, lists and one level of tables)."""

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, Mapping):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        raise SchemaError(f"cannot write {v!r} as TOML")

    return "".join(f"{k} = {value(v)}\n" for k, v in d.items() if v is not None)


__all__ = ["SECTIONS", "BlendStageOptions", "EquationErrorStageOptions", "OutputErrorStageOptions",
           "ValidateStageOptions", "check_keys", "read_options_file", "stage_options", "toml_text"]
