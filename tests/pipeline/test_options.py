"""Stage options files (``--options FILE.toml``): checked against the stage's options object.

Provenance: constructed files; the demo's and the example campaign's sections must pass.
"""

from pathlib import Path

import pytest

from aerofit.errors import SchemaError
from aerofit.workflow.options import SECTIONS, read_options_file, stage_options, toml_text
from aerofit.workflow.spec import CampaignSpec, demo_spec

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("stage, text, needle", [
    ("calibrate", 'max_nfev = "many"\n', "max_nfev must be an integer, got 'many'"),
    ("calibrate", "estimat = []\n", "unknown compatibility option 'estimat'"),
    ("preprocess", "max_gap = true\n", "max_gap must be a number, got True"),
    ("reconstruct", 'engine_gyro = "yes"\n', "engine_gyro must be true or false"),
    ("fit-ee", "band_hz = -1\n", "band_hz must be a positive frequency"),
    ("fit-ee", 'band_hz = "every"\n', 'band_hz must be a positive frequency in Hz, "auto" or "none"'),
    ("fit-oe", "turbulence_draws = 1\n", "turbulence_draws must be an integer >= 2"),
    ("fit-oe", "solver = \"newton\"\n", "solver must be one of"),
    ("blend", "band = 0.03\n", "band must map variables to positive widths"),
    ("validate", 'thrust = "model"\n', "thrust must be 'recorded' or 'engine'"),
    ("fit-ee", "base_group = 'x'\n", "unknown key 'base_group'"),
    ("blend", "band = [\n", "not valid TOML"),
])
def test_a_bad_options_file_names_the_file_and_the_key(tmp_path: Path, stage: str, text: str, needle: str) -> None:
    f = tmp_path / "opts.toml"
    f.write_text(text)
    with pytest.raises(SchemaError) as exc:
        read_options_file(f, stage)
    assert needle in str(exc.value) and "opts.toml" in str(exc.value)


def test_the_demo_and_example_sections_are_valid_options_files(tmp_path: Path) -> None:
    specs = [demo_spec(0), CampaignSpec.from_dict(
        {**__import__("tomllib").loads((ROOT / "examples" / "campaign" / "campaign.toml").read_text()),
         "data": {}, "generate": {"seed": 0}}, base=ROOT / "examples" / "campaign")]
    for spec in specs:
        for stage in SECTIONS:
            f = tmp_path / f"{stage}.toml"
            f.write_text(toml_text(spec.section(stage)))
            # written and read back, the options object is the spec's own
            assert stage_options(stage, read_options_file(f, stage), str(f)) == spec.stage_options(stage)
