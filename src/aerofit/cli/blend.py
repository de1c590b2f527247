"""``aerofit blend`` and ``aerofit export`` (docs/CLI.md).

A model argument is a file (``.toml``, ``.json`` as written by ``AeroModel.to_json``, or a
DAVE-ML ``.dml``/``.xml``) or a model record in the database (``NAME`` or ``NAME@VERSION``).
"""

from __future__ import annotations

import argparse
import json
import logging
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .._cliutil import add_json_option, console, write_json, write_text_atomic
from ..errors import ModelSpecError
from ._stage import add_campaign_options, options_from, refuse_selection, run_campaign_stage

if TYPE_CHECKING:
    from ..aero.model import AeroModel

log = logging.getLogger(__name__)

DEFAULT_BANDS = ("alpha=2deg", "mach=0.04")
BLENDED_RECORD = "blended"


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "blend", help="blend an identified model into the baseline: the full-envelope model",
        description="Identified model inside the envelope of the data that supported each term, baseline outside, "
                    "a smooth (C1 or C2) transition across a blend band; tables on the baseline's breakpoints.  "
                    "Continuity, agreement and no-new-extrema checks are printed and stored in the model metadata.",
    )
    p.add_argument("--baseline", required=True, metavar="BASE", help="baseline model (file or stored record)")
    p.add_argument("--model", metavar="MODEL", help="identified model (file or stored record; with --campaign NAME: NAME-oe)")
    p.add_argument("--band", action="append", metavar="VAR=WIDTH",
                   help=f"blend band width per grid variable, e.g. alpha=2deg mach=0.04 (default {' '.join(DEFAULT_BANDS)})")
    p.add_argument("--group", action="append", metavar="G",
                   help="analysis group(s) whose data set the terms' envelopes (else the model must carry them)")
    p.add_argument("--min-count", type=int, default=20, help="samples a knot interval needs to count as supported")
    p.add_argument("--grid", choices=("baseline", "refined"), default="baseline",
                   help="output breakpoints: the baseline's (default) or refined through the bands")
    p.add_argument("--smoothness", type=int, choices=(1, 2), default=1, help="1: C1 cubic step, 2: C2 quintic step")
    p.add_argument("--placement", choices=("inside", "outside", "center"), default="inside",
                   help="band inside the envelope edge (default), outside, or centred on it")
    p.add_argument("--out", metavar="FILE.json", help="write the blended model as JSON")
    p.add_argument("--save", metavar="NAME", default=BLENDED_RECORD,
                   help=f"model record name in the database (default {BLENDED_RECORD!r})")
    p.add_argument("--no-save", action="store_true", help="do not store the blended model in the database")
    add_campaign_options(p, "blend")
    add_json_option(p)
    p.set_defaults(func=cmd_blend)

    e = sub.add_parser(
        "export", help="export a model: DAVE-ML (AIAA S-119), JSBSim aerodynamics XML, or CSV/JSON tables",
        description="Write what a simulator flies: linear tables (cubic splines resampled), coefficient = "
                    "sum of table x regressor, configuration terms as tests on flap/gear/pylon.",
    )
    e.add_argument("--format", required=True, choices=("daveml", "jsbsim", "csv"), help="output format")
    e.add_argument("--model", default=BLENDED_RECORD, metavar="MODEL",
                   help=f"model file or stored record (default {BLENDED_RECORD!r}, written by aerofit blend)")
    e.add_argument("--out", metavar="PATH", help="output file (daveml, jsbsim) or directory (csv)")
    e.add_argument("--resample", type=int, default=4, help="points per knot interval for cubic splines (default 4)")
    e.add_argument("--frame", choices=("wind", "stability"), default="wind",
                   help="jsbsim: DRAG/SIDE/LIFT wind axes (default) or X/Y/Z frame=STABILITY")
    e.add_argument("--aircraft", metavar="AIRCRAFT",
                   help="jsbsim: also write a loadable aircraft (aircraft TOML or stored aircraft) under --out DIR")
    e.add_argument("--allow-empty", action="store_true",
                   help="write a coefficient the model has no terms for as 0 (refused by default: a simulator "
                        "would fly with, e.g., CD = 0)")
    add_json_option(e)
    e.set_defaults(func=cmd_export)


def parse_band(items: list[str] | None) -> dict[str, float]:
    """``["alpha=2deg", "mach=0.04"]`` -> ``{"alpha": 0.0349, "mach": 0.04}`` (SI)."""
    from ..units import to_si

    out: dict[str, float] = {}
    for item in items or list(DEFAULT_BANDS):
        m = re.fullmatch(r"\s*(\w+)\s*=\s*([-+0-9.eE]+)\s*([A-Za-z/]*)\s*", item)
        if not m:
            raise ModelSpecError(f"--band {item!r}: expected VAR=WIDTH[unit], e.g. alpha=2deg or mach=0.04")
        var, num, unit = m.groups()
        try:
            val = float(num)
        except ValueError:
            raise ModelSpecError(f"--band {item!r}: {num!r} is not a number") from None
        out[var] = float(to_si(val, unit, expect="rad")) if unit else val
    return out


def load_model(spec: str, db_path: str) -> AeroModel:
    """A model from a file (.toml, .json, .dml/.xml) or a stored record ``NAME[@VERSION]``."""
    from ..aero.model import AeroModel

    path = Path(spec)
    if path.is_file():
        suf = path.suffix.lower()
        if suf == ".toml":
            return AeroModel.from_toml(path)
        if suf == ".json":
            try:
                doc = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise ModelSpecError(f"{path}: cannot read model JSON: {exc}") from None
            return AeroModel.from_dict(doc.get("model", doc) if "coefficient" not in doc else doc, where=str(path))
        if suf in (".dml", ".xml"):
            from ..aero.export import import_daveml

            return import_daveml(path)
        raise ModelSpecError(f"{path}: unknown model file type {suf!r} (expected .toml, .json, .dml or .xml)")
    from ..store.database import Database
    from ..workflow.models import load_model_record

    if not Path(db_path).exists():
        raise ModelSpecError(f"model {spec!r}: no such file, and no database at {db_path!r} to look it up in")
    with Database.open(db_path) as db:
        return load_model_record(db, spec)


def _envelope_datasets(db_path: str, model: AeroModel, groups: list[str]) -> list[tuple[dict[str, Any], Any]]:
    from ..aero.blend import datasets_from_group_data
    from ..store.database import Database
    from ..workflow.models import group_data

    with Database.open(db_path) as db:
        return datasets_from_group_data(*[group_data(db, model, g) for g in groups])


def cmd_blend(args: argparse.Namespace) -> int:
    from ..aero.blend import attach_envelopes, blend

    if args.campaign:
        return _campaign_blend(args)
    if not args.model:
        raise ModelSpecError("aerofit blend: give --model MODEL (or --campaign NAME: the blend stage of `aerofit run`)")
    if args.options:
        raise ModelSpecError("--options holds the campaign section [blend]: use it with --campaign NAME")
    base = load_model(args.baseline, args.db)
    ident = load_model(args.model, args.db)
    band = parse_band(args.band)
    if args.group:
        ident = attach_envelopes(ident, _envelope_datasets(args.db, ident, args.group), min_count=args.min_count)
    res = blend(base, ident, band, grid=args.grid, smoothness=args.smoothness, placement=args.placement)
    console.print(res.summary())
    if args.out:
        write_text_atomic(args.out, res.model.to_json() + "\n")
        console.print(f"blended model written to {args.out}")
    version = None
    if not args.no_save and Path(args.db).exists():
        from ..store.database import Database
        from ..workflow.models import save_model_record

        with Database.open(args.db) as db:
            version = save_model_record(db, args.save, res.model, baseline=args.baseline, identified=args.model,
                                        band=band)
        console.print(f"stored as model record {args.save}@{version}")
    write_json(args.json, {"method": "blend", "baseline": args.baseline, "identified": args.model, "band": band,
                           "record": None if version is None else f"{args.save}@{version}",
                           "checks": res.checks, "notes": list(res.notes), "n_terms": len(res.model.terms)})
    return 0 if res.checks.get("passed") else 1


def _campaign_blend(args: argparse.Namespace) -> int:
    """``blend --campaign NAME --baseline BASE [--options FILE]``: the blend stage of ``aerofit run``."""
    from ..workflow.options import BlendStageOptions
    from ..workflow.stages import blend as runner

    if args.model:
        raise ModelSpecError(f"--campaign {args.campaign} blends the stored model {args.campaign}-oe: drop --model")
    refuse_selection(args, "group", "out", "no_save")
    if args.save != BLENDED_RECORD or args.grid != "baseline" or args.smoothness != 1 or args.placement != "inside" \
            or args.min_count != 20:
        raise ModelSpecError("--campaign blends as `aerofit run` does: drop --save, --grid, --smoothness, "
                             "--placement and --min-count")
    merged = options_from(args, "blend", {"band": parse_band(args.band)} if args.band else {})
    options = BlendStageOptions.from_dict(merged)
    baseline = load_model(args.baseline, args.db)
    return run_campaign_stage(args, "blend", lambda ws, engine: runner.run(ws, baseline, options), merged)


def cmd_export(args: argparse.Namespace) -> int:
    import numpy as np

    from ..aero.export import export_daveml, export_jsbsim, export_tables, tabulate
    from ..aero.export.provenance import counts, term_provenance

    model = load_model(args.model, args.db)
    fits = stored_fits(args.model, args.db)
    prov = term_provenance(model, fits)
    empty = [c for c in model.coefficients if not model.terms_of(c)]
    if empty and not args.allow_empty:
        raise ModelSpecError(f"model {model.name!r} ({args.model}) has no terms for {', '.join(empty)}: the export "
                             "would write them as 0 and a simulator would fly with them at 0; blend the model into "
                             "a baseline that has them, or give --allow-empty to write them as 0")
    if empty:
        log.warning("export: %s written as 0 (no terms in model %r; --allow-empty)", ", ".join(empty), model.name)
    stem = re.sub(r"[^A-Za-z0-9_.-]", "_", model.name)
    if args.format == "daveml":
        out = export_daveml(model, args.out or f"{stem}.dml", resample=args.resample, fits=fits)
    elif args.format == "csv":
        out = export_tables(model, args.out or f"{stem}-tables", resample=args.resample)
    elif args.aircraft:
        from ..aero.export.jsbsim import write_jsbsim_aircraft
        from ..aircraft import Aircraft

        if Path(args.aircraft).is_file():
            ac = Aircraft.from_toml(args.aircraft)
        else:
            from ..store.database import Database

            with Database.open(args.db) as db:
                ac = db.aircraft(args.aircraft)
        out = write_jsbsim_aircraft(model, ac, args.out or f"{stem}-jsbsim", stem, frame=args.frame,
                                    resample=args.resample, fits=fits)
    else:
        out = export_jsbsim(model, args.out or f"{stem}-aero.xml", frame=args.frame, resample=args.resample,
                            fits=fits)
    res = [t for t in tabulate(model, args.resample) if t.resampled]
    worst = max((t.max_resample_error for t in res), default=0.0)
    console.print(f"model {model.name!r} ({len(model.terms)} terms) exported as {args.format} to {out}")
    if res:
        console.print(f"  {len(res)} cubic-spline terms resampled onto linear tables; largest error {worst:.3g}")
    n = counts(prov)
    kinds = sorted({p.std_kind for p in prov.values() if p.std_kind})
    console.print(f"  terms: {n['fitted']} fitted (1σ written{', ' + ' and '.join(kinds) if kinds else ''}), "
                  f"{n['held']} held at given values, {n['blended']} blended, {n['not_estimated']} never estimated")
    never = [k for k, p in prov.items() if p.status == "not_estimated"]
    if never:
        log.warning("export: %d terms of model %r were never estimated (%s): written at their given values, "
                    "marked so in the file", len(never), model.name,
                    ", ".join(never[:8]) + (", ..." if len(never) > 8 else ""))
    fixed = sum(1 for t in model.terms if t.fixed)
    write_json(args.json, {"format": args.format, "model": model.name, "path": str(out), "n_terms": len(model.terms),
                           # what was estimated, what was held (fixed: a-priori or baseline values), what is absent
                           "n_estimated_terms": len(model.terms) - fixed, "n_fixed_terms": fixed,
                           "empty_coefficients": empty,
                           "resampled_terms": [t.name for t in res], "max_resample_error": float(np.float64(worst)),
                           # additive: per term fitted / held / blended / never estimated, with the σ written
                           "terms": {k: p.to_dict() for k, p in prov.items()},
                           "n_fitted_terms": n["fitted"], "n_held_terms": n["held"],
                           "n_blended_terms": n["blended"], "n_never_estimated_terms": n["not_estimated"]})
    return 0


def stored_fits(spec: str, db_path: str) -> dict[str, Any]:
    """The fits stored with the model *spec* (``{coefficient: fit JSON}``): a model record's
    ``fits``, or those of a model-record JSON file (``{"model": ..., "fits": ...}``); {} for a
    model file without them (TOML, DAVE-ML, a plain model JSON)."""
    path = Path(spec)
    if path.is_file():
        if path.suffix.lower() != ".json":
            return {}
        try:
            doc = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            return {}
        fits = doc.get("fits") if isinstance(doc, dict) else None
        return dict(fits) if isinstance(fits, dict) else {}
    from ..store.database import Database

    with Database.open(db_path) as db:
        payload = db.find_model(spec).payload
    fits = payload.get("fits") if isinstance(payload, dict) else None
    return dict(fits) if isinstance(fits, dict) else {}
