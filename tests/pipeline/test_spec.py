"""Campaign definitions for ``aerofit run`` (aerofit.pipeline.CampaignSpec)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from aerofit.errors import SchemaError
from aerofit.pipeline import STAGES, CampaignSpec, PipelineOptions, demo_spec


def _write(tmp_path: Path, text: str) -> Path:
    (tmp_path / "raw").mkdir(exist_ok=True)
    (tmp_path / "raw" / "m1.csv").write_text("t[s],alpha[deg]\n0,1\n0.02,1\n")
    p = tmp_path / "campaign.toml"
    p.write_text(text)
    return p


GOOD = """
name = "c1"
aircraft = "ac.toml"
model = "model.toml"
baseline = "base.toml"
[data]
files = ["raw/*.csv"]
mapping = "map.toml"
[groups.G-lon]
configuration = ["CCGU"]
[estimation]
base_groups = { longitudinal = "G-lon", lateral = "G-lat" }
holdout_types = ["elevator_doublet"]
[output_error]
estimate = ["Cn_beta"]
[blend]
band = { alpha = 0.05 }
"""


def test_spec_from_toml_resolves_paths_and_defaults(tmp_path: Path) -> None:
    spec = CampaignSpec.from_toml(_write(tmp_path, GOOD))
    assert spec.name == "c1"
    assert spec.files == (tmp_path / "raw" / "m1.csv",)
    assert spec.mapping == tmp_path / "map.toml" and spec.model == tmp_path / "model.toml"
    assert spec.base_groups == {"longitudinal": "G-lon", "lateral": "G-lat"}
    assert spec.holdout_types == ("elevator_doublet",)
    assert spec.oe_estimate == ("Cn_beta",)
    assert spec.oe_outputs == ("beta", "p", "r", "phi", "ay")  # default kept
    assert spec.oe_uncertainty == () and spec.oe_turbulence_draws == 16  # plain output error unless asked
    unc = CampaignSpec.from_toml(_write(tmp_path, GOOD.replace('estimate = ["Cn_beta"]', 'estimate = ["Cn_beta"]\n'
                                                              'uncertainty = ["turbulence"]\nturbulence_draws = 8')))
    assert unc.oe_uncertainty == ("turbulence",) and unc.oe_turbulence_draws == 8
    assert spec.ee_uncertainty == ()  # plain equation-error σ unless asked
    ee = CampaignSpec.from_toml(_write(tmp_path, GOOD.replace('holdout_types = ["elevator_doublet"]',
                                                             'holdout_types = ["elevator_doublet"]\n'
                                                             'uncertainty = ["calibration"]')))
    assert ee.ee_uncertainty == ("calibration",) and ee.settings()["ee_uncertainty"] == ["calibration"]
    assert spec.ee_band_hz is None and demo_spec(0).ee_band_hz == 1.5
    band = CampaignSpec.from_toml(_write(tmp_path, GOOD.replace('holdout_types = ["elevator_doublet"]',
                                                               'holdout_types = ["elevator_doublet"]\nband_hz = 2')))
    assert band.ee_band_hz == 2.0 and band.settings()["ee_band_hz"] == 2.0
    assert spec.blend_band == {"alpha": 0.05}
    assert dict(spec.groups) == {"G-lon": {"configuration": ["CCGU"]}}


@pytest.mark.parametrize("bad, needle", [
    (GOOD.replace("[blend]", "[blnd]"), "unknown key 'blnd' in [top level]"),
    (GOOD.replace("estimate = ", "estimat = "), "unknown key 'estimat' in [output_error]"),
    (GOOD.replace('files = ["raw/*.csv"]', 'files = ["nothing/*.csv"]'), "matches no file"),
    (GOOD.replace('name = "c1"\n', ""), "missing required key 'name'"),
    (GOOD.replace('[data]\nfiles = ["raw/*.csv"]\nmapping = "map.toml"\n', ""), "generate"),
    ("name = [", "not valid TOML"),
    (GOOD.replace('estimate = ["Cn_beta"]', 'estimate = ["Cn_beta"]\nuncertainty = ["turbulenc"]'),
     "uncertainty 'turbulenc' (did you mean 'turbulence'"),
    (GOOD.replace('estimate = ["Cn_beta"]', 'estimate = ["Cn_beta"]\nturbulence_draws = 1'), "turbulence_draws"),
    (GOOD.replace('holdout_types = ["elevator_doublet"]', 'holdout_types = ["elevator_doublet"]\nuncertainty = ["turbulence"]'),
     "[estimation] uncertainty must be a list of sources from ['calibration']"),
    (GOOD.replace('holdout_types = ["elevator_doublet"]', 'holdout_types = ["elevator_doublet"]\nband_hz = 0'),
     '[estimation] band_hz must be a positive frequency in Hz, "auto" or "none", got 0'),
])
def test_bad_campaign_files_name_the_problem(tmp_path: Path, bad: str, needle: str) -> None:
    with pytest.raises(SchemaError) as exc:
        CampaignSpec.from_toml(_write(tmp_path, bad))
    assert needle in str(exc.value)
    assert "campaign.toml" in str(exc.value) or needle == "not valid TOML"


def test_demo_spec_uses_bundled_files() -> None:
    spec = demo_spec(3)
    assert spec.generate_seed == 3 and spec.model.is_file() and spec.baseline.is_file()
    assert spec.blend_band["alpha"] == pytest.approx(np.deg2rad(2.0))
    assert spec.oe_uncertainty == ("calibration", "turbulence")  # the campaign is flown in light turbulence
    assert spec.ee_uncertainty == ("calibration",)


def test_recompute_selection() -> None:
    opt = PipelineOptions(db=Path("db"), out=Path("out"), recompute=frozenset({"blend"}))
    assert opt.recompute_stage("blend") and not opt.recompute_stage("ingest")
    assert all(PipelineOptions(db=Path("d"), out=Path("o"), recompute=True).recompute_stage(s) for s in STAGES)


def test_every_output_error_key_of_the_campaign_reaches_the_stage(tmp_path: Path) -> None:
    """The [output_error] keys beyond the six CampaignSpec has fields for (the method, the
    filter-error settings, estimated initial states and output biases, the start) are the stage's
    options too: they were once validated and then dropped."""
    text = GOOD.replace('estimate = ["Cn_beta"]', 'estimate = ["Cn_beta"]\nmethod = "filter-error"\n'
                        'process_noise = ["v_g"]\nfilter_gain = "time-varying"\ninitial_states = ["beta", "r"]\n'
                        'output_biases = ["ay"]\ntrim = "none"\ncontrols = "recorded"')
    spec = CampaignSpec.from_toml(_write(tmp_path, text))
    oe = spec.stage_options("fit-oe")
    assert (oe.method, oe.process_noise, oe.filter_gain) == ("filter-error", ("v_g",), "time-varying")
    assert (oe.initial_states, oe.output_biases, oe.trim, oe.controls) == (("beta", "r"), ("ay",), "none", "recorded")
    kw = oe.estimator_options()
    assert kw["method"] == "filter-error" and kw["initial_states"] == ("beta", "r") and kw["output_biases"] == ("ay",)
    assert spec.settings()["oe_more"]["method"] == "filter-error"
    with pytest.raises(SchemaError, match="initial_states: 'bta' is not a state.*beta"):
        CampaignSpec.from_toml(_write(tmp_path, GOOD.replace('estimate = ["Cn_beta"]',
                                                             'estimate = ["Cn_beta"]\ninitial_states = ["bta"]')))
    with pytest.raises(SchemaError, match="trim must be one of"):
        CampaignSpec.from_toml(_write(tmp_path, GOOD.replace('estimate = ["Cn_beta"]',
                                                             'estimate = ["Cn_beta"]\ntrim = "level"')))
