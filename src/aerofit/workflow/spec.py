"""What to run: a campaign definition (``aerofit run CAMPAIGN.toml``) and the bundled demo's.

A campaign file names the aircraft, the model structure, the baseline, the data (files and
their mapping, or the bundled synthetic campaign), the analysis groups, and one section of
options per stage (:mod:`aerofit.workflow.options`); the file format is described in
docs/FORMATS.md.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import SchemaError
from .options import (
    DEFAULT_HOLDOUT_TYPES,
    SECTIONS,
    BlendStageOptions,
    EquationErrorStageOptions,
    OutputErrorStageOptions,
    ValidateStageOptions,
    check_keys,
    read_toml,
    stage_options,
)

# the [output_error] keys CampaignSpec keeps in fields of their own (oe_*); the others go to oe_more
_OE_FIELDS = ("estimate", "outputs", "maneuver_types", "uncertainty", "turbulence_draws", "solver")


@dataclass(frozen=True)
class CampaignSpec:
    """A campaign definition (``aerofit run CAMPAIGN.toml``; the demo builds one in code).

    TOML layout (paths relative to the file)::

        name = "my-campaign"
        aircraft = "aircraft.toml"
        model = "model.toml"              # equation-error model structure (docs/FORMATS.md)
        baseline = "baseline.toml"        # the original aero database, same TOML model format
        [data]
        files = ["raw/*.csv"]             # globs
        mapping = "map.toml"
        [groups.CCGU-lon]                 # analysis groups as stored queries
        configuration = ["CCGU"]
        maneuver_type = ["elevator_doublet", "elevator_3211"]
        [estimation]
        base_groups = { longitudinal = "CCGU-lon", lateral = "CCGU-lat" }
        holdout_types = ["elevator_doublet", "bank_to_bank_aileron"]
        uncertainty = ["calibration"]     # the σ also carry the calibration's covariance (std_total)
        band_hz = 1.5                     # fit in the band below 1.5 Hz (EquationError.band_hz)
        [output_error]
        estimate = ["Cn_beta", "Cn_rs", "Cn_dr"]
        outputs = ["beta", "p", "r", "phi", "ay"]
        maneuver_types = ["rudder_doublet", "rudder_3211"]
        [blend]
        band = { alpha = 0.035, mach = 0.03 }
        [calibration]                     # aerofit.preprocess.CompatibilityOptions fields
        estimate = ["b_ax", "b_ay", "b_az", "b_p", "b_q", "b_r", "k_alpha", "b_alpha", "k_beta", "b_beta", "b_V"]
        time_skew = ["alpha_vane", "beta_vane"]
        [preprocess]                      # aerofit.preprocess.PreprocessOptions fields (optional)
        [reconstruct]                     # aerofit.reconstruct.ReconstructOptions fields (optional)
        [validation]                      # holdout_types (default: [estimation]'s), thrust (optional)

    Each section holds the keys of its stage's options object (aerofit.workflow.options); the
    same keys make a stand-alone ``--options FILE.toml`` for the stage's subcommand.
    """

    name: str
    aircraft: Path | None
    model: Path
    baseline: Path
    files: tuple[Path, ...] = ()
    mapping: Path | None = None
    generate_seed: int | None = None  # the bundled synthetic campaign instead of files
    generate_blocks: tuple[str, ...] = ()  # a subset of its blocks (tests, quick looks); () = all
    groups: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    base_groups: Mapping[str, str] = field(default_factory=lambda: {"longitudinal": "CCGU-lon",
                                                                     "lateral": "CCGU-lat"})
    # Held out of estimation, flown in validation.  Not the roll captures without the interconnect:
    # they are the only maneuvers in which aileron and spoiler move independently (paper), so
    # the equation error needs them to separate Cl_da from Cl_dsp.
    holdout_types: tuple[str, ...] = DEFAULT_HOLDOUT_TYPES
    oe_estimate: tuple[str, ...] = ("Cn_beta", "Cn_rs", "Cn_dr")
    oe_outputs: tuple[str, ...] = ("beta", "p", "r", "phi", "ay")
    oe_types: tuple[str, ...] = ("rudder_doublet", "rudder_3211")
    # what the output-error standard errors also carry (std_total): "calibration" (the sensor
    # calibration's covariance), "turbulence" (gusts the fit does not model, simulated,
    # oe_turbulence_draws histories per maneuver); see OutputErrorStageOptions
    oe_uncertainty: tuple[str, ...] = ()
    oe_turbulence_draws: int = 16
    # the output-error solver ("nl2sol", "gauss-newton"...); see OutputErrorStageOptions
    oe_solver: str = "nl2sol"
    # the section's other keys (method and filter-error settings, initial_states, output_biases),
    # as written; see OutputErrorStageOptions
    oe_more: Mapping[str, Any] = field(default_factory=dict)
    # what the equation-error standard errors also carry (std_total): "calibration" (the sensor
    # calibration's covariance); see EquationErrorStageOptions
    ee_uncertainty: tuple[str, ...] = ()
    # equation error fitted in the band below this frequency [Hz] (EquationError.band_hz): the
    # reconstruction's smoothing then does not bias the control and rate derivatives; None (or
    # "auto"): chosen per fit from the data's noise spectrum; "none": every frequency
    ee_band_hz: float | str | None = None
    blend_band: Mapping[str, float] = field(default_factory=lambda: dict(BlendStageOptions().band))
    thrust: str = "recorded"
    calibration_key: str = "block"
    calibration: Mapping[str, Any] = field(default_factory=dict)  # CompatibilityOptions fields
    preprocess: Mapping[str, Any] = field(default_factory=dict)  # PreprocessOptions fields
    reconstruct: Mapping[str, Any] = field(default_factory=dict)  # ReconstructOptions fields
    validation_holdout_types: tuple[str, ...] | None = None  # None: holdout_types

    _KEYS = {"name", "aircraft", "model", "baseline", "data", "groups", "estimation", "output_error", "blend",
             "thrust", "generate", "calibration", "preprocess", "reconstruct", "validation"}

    @classmethod
    def from_toml(cls, path: str | Path) -> CampaignSpec:
        p = Path(path)
        return cls.from_dict(read_toml(p, "campaign file"), base=p.parent, where=str(p))

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], base: Path = Path("."), where: str = "campaign") -> CampaignSpec:
        check_keys(doc, cls._KEYS, f"[top level] of {where}")
        for req in ("name", "model", "baseline"):
            if req not in doc:
                raise SchemaError(f"{where}: missing required key {req!r}")
        data = dict(doc.get("data", {}))
        check_keys(data, {"files", "mapping"}, f"[data] of {where}")
        gen = doc.get("generate")
        if not data.get("files") and gen is None:
            raise SchemaError(f"{where}: give [data] files = [...] (with a mapping) or generate = {{ seed = N }}")
        files: list[Path] = []
        for pattern in data.get("files", []):
            hits = sorted(base.glob(pattern))
            if not hits:
                raise SchemaError(f"{where}: [data] files pattern {pattern!r} matches no file under {base}")
            files.extend(hits)

        def section(stage: str) -> Any:
            return stage_options(stage, dict(doc.get(SECTIONS[stage], {})), where)

        ee: EquationErrorStageOptions = section("fit-ee")
        oe: OutputErrorStageOptions = section("fit-oe")
        bl: BlendStageOptions = section("blend")
        for stage in ("preprocess", "calibrate", "reconstruct"):
            section(stage)  # names and values checked now, not when the stage runs
        val_doc = dict(doc.get("validation", {}))
        if "thrust" in doc and "thrust" not in val_doc:
            val_doc["thrust"] = doc["thrust"]
        val: ValidateStageOptions = stage_options("validate", val_doc, where)
        return cls(
            name=str(doc["name"]),
            aircraft=(base / doc["aircraft"]) if "aircraft" in doc else None,
            model=base / doc["model"],
            baseline=base / doc["baseline"],
            files=tuple(files),
            mapping=(base / data["mapping"]) if "mapping" in data else None,
            generate_seed=int(gen.get("seed", 0)) if isinstance(gen, Mapping) else None,
            groups={str(k): dict(v) for k, v in dict(doc.get("groups", {})).items()},
            base_groups=dict(ee.base_groups),
            holdout_types=ee.holdout_types,
            oe_estimate=oe.estimate,
            oe_outputs=oe.outputs,
            oe_types=oe.maneuver_types,
            oe_uncertainty=oe.uncertainty,
            oe_turbulence_draws=oe.turbulence_draws,
            oe_solver=oe.solver,
            oe_more={k: v for k, v in dict(doc.get("output_error", {})).items() if k not in _OE_FIELDS},
            ee_uncertainty=ee.uncertainty,
            ee_band_hz=ee.band_hz,
            blend_band=dict(bl.band),
            thrust=val.thrust,
            calibration=dict(doc.get("calibration", {})),
            preprocess=dict(doc.get("preprocess", {})),
            reconstruct=dict(doc.get("reconstruct", {})),
            validation_holdout_types=(val.holdout_types if "holdout_types" in val_doc else None),
        )

    # ---- the stages' options ------------------------------------------------------------------
    def stage_options(self, stage: str) -> Any:
        """The options object of *stage* (``preprocess``, ``calibrate``, ``reconstruct``,
        ``fit-ee``, ``fit-oe``, ``blend``, ``validate``) this campaign runs it with."""
        return stage_options(stage, self.section(stage), f"campaign {self.name!r}")

    def section(self, stage: str) -> dict[str, Any]:
        """The campaign-file section of *stage*, as written to an ``--options`` file."""
        hold = self.holdout_types if self.validation_holdout_types is None else self.validation_holdout_types
        sections: dict[str, Callable[[], dict[str, Any]]] = {
            "preprocess": lambda: dict(self.preprocess),
            "calibrate": lambda: dict(self.calibration),
            "reconstruct": lambda: dict(self.reconstruct),
            "fit-ee": lambda: {"base_groups": dict(self.base_groups), "holdout_types": list(self.holdout_types),
                               "uncertainty": list(self.ee_uncertainty),
                               **({"band_hz": self.ee_band_hz} if self.ee_band_hz is not None else {})},
            "fit-oe": lambda: {"estimate": list(self.oe_estimate), "outputs": list(self.oe_outputs),
                               "maneuver_types": list(self.oe_types), "uncertainty": list(self.oe_uncertainty),
                               "turbulence_draws": self.oe_turbulence_draws, "solver": self.oe_solver,
                               **dict(self.oe_more)},
            "blend": lambda: {"band": dict(self.blend_band)},
            "validate": lambda: {"holdout_types": list(hold), "thrust": self.thrust},
        }
        if stage in sections:
            return sections[stage]()
        raise SchemaError(f"stage {stage!r} has no campaign section; stages: {list(SECTIONS)}")

    def settings(self) -> dict[str, Any]:
        return {"name": self.name, "calibration": dict(self.calibration), "base_groups": dict(self.base_groups),
                "holdout_types": list(self.holdout_types),
                "oe_estimate": list(self.oe_estimate), "oe_outputs": list(self.oe_outputs),
                "oe_types": list(self.oe_types), "oe_uncertainty": list(self.oe_uncertainty),
                "oe_turbulence_draws": self.oe_turbulence_draws, "oe_solver": self.oe_solver,
                **({"oe_more": dict(self.oe_more)} if self.oe_more else {}),
                "ee_uncertainty": list(self.ee_uncertainty),
                "ee_band_hz": self.ee_band_hz,
                "blend_band": dict(self.blend_band),
                "thrust": self.thrust}


# The reference campaign's instruments have air-data and attitude time skews and attitude biases
# (docs/CAMPAIGN.md), so its calibration estimates them: without the vane skew the lag of β
# (≈ τ·r in the Dutch roll) biases every r-derivative of the equation-error fit; left out, the
# heading's bias and skew rotate the GPS ground velocity against the body axes and the
# accelerometer and sideslip biases take the error up.
DEMO_CALIBRATION: dict[str, Any] = {
    "estimate": ["b_ax", "b_ay", "b_az", "b_p", "b_q", "b_r", "k_alpha", "b_alpha", "k_beta", "b_beta", "b_V",
                 "b_phi", "b_theta", "b_psi", "w_n", "w_e"],
    "time_skew": ["alpha_vane", "beta_vane", "phi", "theta", "psi"],
    "input_noise_draws": 30,
    # the campaign is flown in light turbulence: without wind deviation splines the gust sideslip
    # biases the β-vane scale factor.  The knots must be close enough for the splines to follow
    # the gusts up to the Dutch-roll band: the aircraft weathervanes into a side gust with a lag,
    # so a gust the splines leave in the residual reads as vane time skew
    "wind_variation": ["w_n", "w_e", "w_d"],
    "wind_knot_spacing": 1.5,
    "wind_variation_sigma": 0.5,
    # gusts in the short-period band, which no such spline follows, correlate with the aircraft's
    # response and bias the vane skews: the vanes are fitted by instrumental variables, the
    # open-loop control inputs being independent of the gust
    "instrumented": ["alpha_vane", "beta_vane"],
    "instruments": ["de", "da", "dr"],
    # each vane by the control that drives it: with many weak instruments (the lateral controls
    # barely drive angle of attack) an instrumental-variable estimate slides back towards the
    # ordinary one (benchmarks/calibration.py measures both choices)
    "output_instruments": {"alpha_vane": ["de"], "beta_vane": ["dr"]},
}


def demo_spec(seed: int = 0, blocks: Sequence[str] = ()) -> CampaignSpec:
    """The bundled S-3B-class campaign: generated, not imported (docs/CAMPAIGN.md)."""
    from ..campaign import s3b

    return CampaignSpec(name="s3b-demo", aircraft=None, model=s3b.data_path("s3b_ee_model.toml"),
                        baseline=s3b.data_path("s3b_baseline_model.toml"), generate_seed=seed,
                        generate_blocks=tuple(blocks), calibration=dict(DEMO_CALIBRATION),
                        # flown in light turbulence: its effect belongs in the corrections' error bars
                        oe_uncertainty=("calibration", "turbulence"), ee_uncertainty=("calibration",),
                        # R re-estimated at every iterate: the relaxation's optimum (0.02 σ) in 4-6
                        # iterations instead of 9-15 (benchmarks/oe_small.py)
                        oe_solver="gauss-newton",
                        # below the smoothers' roll-off of the reconstructed coefficients (0.4-4 Hz)
                        # and above the maneuvers' content
                        ee_band_hz=1.5)


__all__ = ["DEMO_CALIBRATION", "CampaignSpec", "demo_spec"]
