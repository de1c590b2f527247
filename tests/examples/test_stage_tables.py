"""The stage commands' summary tables print every maneuver id in full on a narrow console.

docs/CLI.md: "Tables are never cut to the terminal's width".  ``db list`` did so; the tables of
``preprocess``, ``calibrate`` and ``reconstruct`` were printed at the console's width, and on an
80-column terminal (or a pipe, which rich takes as 80 columns) cut the ids of the c172x example
to ``tp01_e…``, so that the summary no longer said which maneuver a row was.
"""

from __future__ import annotations

import pytest
from walkthrough import ROOT

from aerofit import _cliutil
from aerofit.cli import main

EX = ROOT / "examples" / "c172x"


def test_stage_tables_print_ids_in_full(tmp_path, capsys: pytest.CaptureFixture[str],
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(_cliutil.console, "width", 80)
    db = str(tmp_path / "db")
    files = [str(p) for p in sorted(EX.glob("tp0[12]_*.csv"))]
    assert main(["-q", "--db", db, "db", "init"]) == 0
    assert main(["-q", "--db", db, "db", "import", *files, "--map", str(EX / "mapping.toml"),
                 "--aircraft", str(EX / "aircraft.toml")]) == 0
    ids = ["tp01_elevator_3211", "tp02_elevator_doublet"]
    capsys.readouterr()
    for argv in (["preprocess"], ["calibrate", "--options", str(EX / "calibration.toml")], ["reconstruct"]):
        assert main(["--db", db, *argv, "--maneuver", *ids]) == 0, argv
        out = capsys.readouterr().out
        for mid in ids:
            assert mid in out, (argv[0], mid)
