"""Run an example's README walkthrough through aerofit's command line and score it.

Each example's README (``examples/<name>/README.md``) holds its walkthrough as the first
``bash`` block: command lines ``aerofit --db <name>-db ...`` run from the repository root.  They
are run here as they stand, in a temporary directory (the database and the ``--json`` files are
relative paths), through ``aerofit.cli.main``; the shell's part (expanding the file globs) is
done here.  The scores are against the example's ``truth.json`` (for the JSBSim examples JSBSim's
own aerodynamics; for the others the model their generate.py flew).
"""

from __future__ import annotations

import glob
import json
import os
import re
import shlex
import time
from pathlib import Path

from aerofit.cli import main

ROOT = Path(__file__).resolve().parents[2]
PRIMARY = ("CL_alpha", "Cm_alpha", "Cm_qhat", "Cm_de", "Cl_beta", "Cl_phat", "Cl_da", "Cn_beta", "Cn_rhat", "Cn_dr")


def commands(example: Path) -> list[list[str]]:
    """The README's command lines (its first ``bash`` block), as argument lists without 'aerofit'."""
    block = re.search(r"```bash\n(.*?)```", (example / "README.md").read_text(), re.S)
    assert block is not None
    lines = [ln for ln in block.group(1).splitlines() if ln.strip()]
    assert all(re.match(r"aerofit --db [\w-]+-db ", ln) for ln in lines), lines
    return [shlex.split(ln)[1:] for ln in lines]


def _expand(argv: list[str]) -> list[str]:
    """What the shell does to the lines: globs of paths expanded (quoted patterns stay)."""
    out: list[str] = []
    for a in argv:
        if a.startswith("examples/"):
            a = str(ROOT / a)
            out += sorted(glob.glob(a)) if "*" in a else [a]
        else:
            out.append(a)
    return out


def run(example: Path, tmp: Path) -> dict:
    """Every command of the walkthrough (each must exit 0); the JSON files it wrote, by stem."""
    cwd = os.getcwd()
    os.chdir(tmp)
    seconds: dict[str, float] = {}
    try:
        for argv in commands(example):
            t0 = time.perf_counter()
            assert main(["-q", *_expand(argv)]) == 0, argv
            seconds[" ".join(argv[2:4])] = time.perf_counter() - t0
    finally:
        os.chdir(cwd)
    out: dict = {p.stem: json.loads(p.read_text()) for p in tmp.glob("*.json")}
    out["seconds"] = seconds
    return out


def scores(results: dict, method: str, truth: dict[str, float]) -> dict[str, tuple[float, float, float]]:
    """Primary derivative → (estimate, σ, truth); σ: equation error's colored σ, output error's std_colored."""
    key = "std" if method == "ee" else "std_colored"
    est: dict[str, tuple[float, float]] = {}
    for f in (f"{method}-lon", f"{method}-lat"):
        assert results[f]["converged"] is True, f
        est |= {k: (p["value"], p[key]) for r in results[f]["results"] for k, p in r["parameters"].items()
                if not p["fixed"]}
    return {k: (est[k][0], est[k][1], truth[k]) for k in PRIMARY if k in est}


def check(scores_: dict[str, tuple[float, float, float]], shortfall: dict[str, float]) -> None:
    """The criterion (within 5 % and 3 σ of the truth) for every primary derivative not in *shortfall*;
    for those, the relative error bound they meet.  The sign always."""
    assert set(scores_) == set(PRIMARY)
    for name, (value, std, truth) in scores_.items():
        rel = abs(value - truth) / abs(truth)
        assert std > 0, name
        assert value * truth > 0, name
        if name in shortfall:
            assert rel <= shortfall[name], (name, value, std, truth, rel)
        else:
            assert rel <= 0.05, (name, value, truth, rel)
            assert abs(value - truth) <= 3 * std, (name, value, std, truth)


def generate_module(example: Path):  # type: ignore[no-untyped-def]
    """The example's generate.py as a module."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"{example.name}_generate", example / "generate.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
