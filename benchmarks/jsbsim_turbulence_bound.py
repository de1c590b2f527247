"""How much of a JSBSim example's misses is the turbulence, and how much its angular part?

One example's programme (``examples/<name>/generate.py``) flown three ways, each identified by
the example's own README walkthrough (``tests/examples/walkthrough.py``) and scored against
JSBSim's truth (the example's ``truth()`` at the variant's flown α and Mach):

* ``still``: the same sensor errors and noise (the same NumPy seed), turbulence off
  (``atmosphere/turb-type`` 0);
* ``shipped``: turbulence on, the example's own records (checked byte for byte);
* ``still-acc``, ``shipped-acc``, ``oracle-acc``: the same, the records also carrying JSBSim's
  inertial angular accelerations (PDOT_RPS2 ..., mapped as ``pdot qdot rdot``), which
  ``reconstruct`` then takes for the moment equations instead of the gyros' derivatives: in
  ``oracle-acc`` only the rate regressors (and the kinematics) see the air-relative rates;
* ``oracle-air``: as ``oracle-acc``, and the boom's vanes and pitot see the CG's air-relative
  velocity plus ω_air × r (ω_air the air-relative rates): aerofit's transfer of the vanes to
  the CG with the (air-relative) gyros then gives JSBSim's own ``aero/alpha-rad``, ``beta``; every
  model variable the fits see is then the one JSBSim's aerodynamics used;
* ``clean``: still air, no sensor errors and a hundredth of the example's noise: what the
  example's model structure and the identification make of near-perfect data;
* ``oracle``: turbulence on, the rate channels (P_DPS, Q_DPS, R_DPS) recording JSBSim's
  air-relative rates (``velocities/[pqr]-aero-rad_sec`` = p − ``atmosphere/p-turb-rad_sec`` ...),
  the rates the aerodynamic damping terms use, with the same errors and noise; every other
  channel as shipped (the boom's ω × r uses the inertial rates, as the vanes do).  These rates
  are not the attitude's kinematic rates: the Euler angles are the inertial rates' integral, so
  the calibration sees the integrated turbulence rates as a gyro inconsistency (printed).

Per record it prints the RMS of the turbulence rates against the RMS of the inertial rates,
and the largest |∫ turbulence rate dt| over the record.  Per variant: estimate ± σ, truth, error
in % and in σ for every primary derivative, by equation error and output error, and the count
within 3 σ and 5 %.

    python benchmarks/jsbsim_turbulence_bound.py --example global5000 --out /tmp/bound
    python benchmarks/jsbsim_turbulence_bound.py --example global5000 --out /tmp/bound --variants still

Each variant's results are written to ``OUT/<variant>/scores.json``; the summary at the end reads
every variant found in OUT, so the variants can be run one at a time.

``--hold-calibration SCORES`` (a ``scores.json`` of an earlier run, e.g. OUT/still/scores.json):
every variant's ``calibrate`` holds the sensor parameters (``b_* k_*``) at that run's estimates
and estimates only the steady wind ``w_n w_e`` (with the example's wind variation) and the
initial states, so that the variants differ in the data the fits see and not in what the
calibration makes of the turbulence.

    python benchmarks/jsbsim_turbulence_bound.py --example global5000 --out /tmp/bound-held \
        --hold-calibration /tmp/bound/still/scores.json
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples"))
sys.path.insert(0, str(ROOT / "tests" / "examples"))
import jsbsim_flight_test as ft  # noqa: E402
import walkthrough  # noqa: E402

INERTIAL, AIR = ("p", "q", "r"), ("pa", "qa", "ra")
VARIANTS = {  # name → (turbulence, the raw rates the gyros record, those of the boom's ω × r,
    #                    the inertial angular accelerations recorded)
    "still": (False, INERTIAL, INERTIAL, False),
    "shipped": (True, INERTIAL, INERTIAL, False),
    "oracle": (True, AIR, INERTIAL, False),
    "still-acc": (False, INERTIAL, INERTIAL, True),
    "shipped-acc": (True, INERTIAL, INERTIAL, True),
    "oracle-acc": (True, AIR, INERTIAL, True),
    "oracle-air": (True, AIR, AIR, True),
    "clean": (False, INERTIAL, INERTIAL, False),  # still air, no sensor errors, 1 % of the noise (CLEAN)
    "clean-now": (False, INERTIAL, INERTIAL, False),  # as clean, the gyros of the aerodynamics' frame (RATES_NOW)
    "still-now": (False, INERTIAL, INERTIAL, False),  # as still, the gyros of the aerodynamics' frame
    "shipped-now": (True, INERTIAL, INERTIAL, False),  # as shipped, the gyros of the aerodynamics' frame
}
CLEAN = ("clean", "clean-now")  # variants whose sensors have no errors and a hundredth of the example's noise
# variants whose gyros record the rates of the frame whose aerodynamics the sample's air data and
# forces belong to (JSBSim's aero uses the frame's own rates; the examples read them a frame later)
RATES_NOW = ("clean-now", "still-now", "shipped-now")
EXTRA = ({f"{a}a": f"velocities/{a}-aero-rad_sec" for a in "pqr"} | {f"{a}t": f"atmosphere/{a}-turb-rad_sec" for a in "pqr"}
         | {f"{a}d": f"accelerations/{a}dot-rad_sec2" for a in "pqr"})
ACC_COLUMNS = {"PDOT_RPS2": "pd", "QDOT_RPS2": "qd", "RDOT_RPS2": "rd"}  # inertial angular accelerations
ACC_NOISE = 0.002  # rad/s², 1 σ, from a NumPy generator of its own (the other channels' noise unchanged)
ACC_MAPPING = "".join(f'{c[0].lower()}dot = {{ column = "{c}", unit = "rad/s**2" }}\n' for c in ACC_COLUMNS)


def deliver(gen, out: Path, turbulence: bool, gyros: tuple[str, str, str],  # type: ignore[no-untyped-def]
            boom: tuple[str, str, str] = INERTIAL, acc: bool = False, clean: bool = False,
            rates_at: str = "later") -> tuple[dict, list[dict]]:
    """:func:`jsbsim_flight_test.deliver` with the variant's options; also the turbulence statistics.

    *acc*: the records also carry JSBSim's inertial angular accelerations (``accelerations/[pqr]dot-rad_sec2``,
    the frame of the gyro sample), which ``reconstruct`` then uses instead of differentiating the gyros.
    *clean*: no sensor errors and a hundredth of the noise (what the model structure and the
    identification make of near-perfect still-air data)."""
    prog = gen.PROGRAMME
    if clean:
        import dataclasses

        prog = dataclasses.replace(prog, errors={}, noise={k: 0.01 * v for k, v in prog.noise.items()})
    rng = np.random.default_rng(prog.seed)
    rng_acc = np.random.default_rng(prog.seed + 1000)
    mp = ft.mass_properties(prog)
    cg = np.array([mp["x_cg"], mp["y_cg"], mp["z_cg"]])
    alphas, machs, stats = [], [], []
    digits = ft.DIGITS | {k: 1 for k in prog.thrust} | prog.digits
    for i, (mid, mtype, heading, control, command) in enumerate(prog.maneuvers):
        raw = ft.fly(prog, heading, control, command, seed=prog.seed + i, turbulence=turbulence, extra=EXTRA)
        for a in "pqr":  # JSBSim: air-relative = inertial − turbulence, frame by frame
            assert np.allclose(raw[f"{a}a"], raw[a] - raw[f"{a}t"], rtol=0, atol=1e-12), a
        cols = ft.sensors(prog, raw, cg, rng, gyros=gyros, boom=boom, rates_at=rates_at)
        if acc:
            later = np.arange(0, raw["t"].size - 1, ft.HZ_SIM // ft.HZ_REC) + 1  # as the gyros (sensors())
            for c, k in ACC_COLUMNS.items():
                cols[c] = raw[k][later] + ACC_NOISE * rng_acc.standard_normal(later.size)
            digits |= {c: 5 for c in ACC_COLUMNS}
        if control == "elevator":
            alphas.append(float(np.mean(raw["alpha"])))
            machs.append(float(np.mean(raw["mach"])))
        meta = {"test_point": f'"{mid}"', "maneuver_type": f'"{mtype}"', "heading_deg": f"{heading:g}",
                "block": '"F1"'}
        ft.write_csv(out / f"{mid}.csv", cols, meta, digits)
        rms = {a: float(np.sqrt(np.mean(raw[a] ** 2))) for a in "pqr"}
        rms_t = {a: float(np.sqrt(np.mean(raw[f"{a}t"] ** 2))) for a in "pqr"}
        drift = {a: float(np.degrees(np.max(np.abs(np.cumsum(raw[f"{a}t"]) / ft.HZ_SIM)))) for a in "pqr"}
        stats.append({"record": mid, "rms_inertial_dps": {a: np.degrees(v) for a, v in rms.items()},
                      "rms_turb_dps": {a: np.degrees(v) for a, v in rms_t.items()},
                      "max_int_turb_deg": drift})
    alpha, mach = float(np.mean(alphas)), float(np.mean(machs))
    return {"alpha_flown_rad": alpha, "mach_flown": mach, "derivatives": gen.truth(alpha, mach)}, stats


def scores(results: dict, method: str, truth: dict[str, float]) -> tuple[dict, dict]:
    """:func:`walkthrough.scores` without the convergence assertion: (scores, converged per fit)."""
    key = "std" if method == "ee" else "std_colored"
    est: dict[str, tuple[float, float]] = {}
    conv = {}
    for f in (f"{method}-lon", f"{method}-lat"):
        if f not in results:
            conv[f] = None
            continue
        conv[f] = results[f]["converged"]
        est |= {k: (p["value"], p[key]) for r in results[f]["results"] for k, p in r["parameters"].items()
                if not p["fixed"]}
    return {k: (est[k][0], est[k][1], truth[k]) for k in walkthrough.PRIMARY if k in est}, conv


def ok(value: float, std: float, truth: float) -> bool:
    return abs(value - truth) <= 0.05 * abs(truth) and abs(value - truth) <= 3 * std


def _toml(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(float(value))
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    raise TypeError(value)


def hold_calibration(path: Path, held: dict[str, float]) -> None:
    """The calibration options at *path* with the sensor parameters held at *held*."""
    opts = tomllib.loads(path.read_text())
    opts["estimate"] = ["w_n", "w_e"]
    opts["fixed"] = opts.get("fixed", {}) | held
    path.write_text("# benchmarks/jsbsim_turbulence_bound.py: sensor parameters held\n"
                    + "".join(f"{k} = {_toml(v)}\n" for k, v in opts.items()))


def run_variant(gen, ex: Path, out: Path, name: str, held: dict[str, float] | None = None) -> dict:  # type: ignore[no-untyped-def]
    turbulence, gyros, boom, acc = VARIANTS[name]
    vdir = out / name
    if vdir.exists():
        shutil.rmtree(vdir)
    vex = vdir / "examples" / ex.name
    shutil.copytree(ex, vex, ignore=shutil.ignore_patterns("*.csv", "truth.json", "__pycache__"))
    if held is not None:
        hold_calibration(vex / "calibration.toml", held)
    if acc:
        m = (vex / "mapping.toml").read_text()
        assert m.count("[channels]\n") == 1
        (vex / "mapping.toml").write_text(m.replace("[channels]\n", "[channels]\n" + ACC_MAPPING))
    truth, stats = deliver(gen, vex, turbulence, gyros, boom, acc, clean=name in CLEAN,
                           rates_at="now" if name in RATES_NOW else "later")
    (vex / "truth.json").write_text(json.dumps(truth, indent=1) + "\n")
    same = [p.name for p in sorted(ex.glob("*.csv")) if (vex / p.name).read_bytes() == p.read_bytes()]
    print(f"[{name}] records written; identical to the shipped ones: {same or 'none'}", flush=True)
    for s in stats:
        print(f"[{name}] {s['record']:24s} " + "  ".join(
            f"{a}: turb {s['rms_turb_dps'][a]:.3f} / inertial {s['rms_inertial_dps'][a]:.3f} dps "
            f"(|int| {s['max_int_turb_deg'][a]:.2f} deg)" for a in "pqr"), flush=True)
    (vdir / "run").mkdir()
    walkthrough.ROOT = vdir  # the README's examples/<name>/... paths → this variant's copy
    error = None
    try:
        results = walkthrough.run(vex, vdir / "run")
    except AssertionError as e:  # a stage exited non-zero: score what was written
        error = repr(e)
        results = {p.stem: json.loads(p.read_text()) for p in (vdir / "run").glob("*.json")}
    calib = {}
    if "calibrate" in results:
        for block in results["calibrate"]["blocks"]:
            calib = {k: (v["value"], v["std"]) for k, v in block["parameters"].items()}
    doc = {"variant": name, "truth": truth, "turbulence_stats": stats, "error": error, "calibration": calib,
           "seconds": results.get("seconds", {})}
    for method in ("ee", "oe"):
        sc, conv = scores(results, method, truth["derivatives"])
        doc[method] = {"scores": sc, "converged": conv}
    (vdir / "scores.json").write_text(json.dumps(doc, indent=1) + "\n")
    return doc


def table(doc: dict) -> None:
    print(f"\n=== {doc['variant']}" + (f"  (stage failed: {doc['error']})" if doc["error"] else ""))
    cal = doc["calibration"]
    if cal:
        print("calibration: " + ", ".join(f"{k} {v:.4g}±{s:.2g}" for k, (v, s) in cal.items()))
    for method in ("ee", "oe"):
        sc, conv = doc[method]["scores"], doc[method]["converged"]
        n = sum(ok(*v) for v in sc.values())
        print(f"--- {method.upper()} (converged: {conv}): {n}/{len(walkthrough.PRIMARY)} within 3σ & 5 %")
        print(f"{'':10s} {'estimate':>10s} {'σ':>9s} {'truth':>9s} {'err %':>8s} {'err/σ':>7s}")
        for k in walkthrough.PRIMARY:
            if k not in sc:
                print(f"{k:10s} (not estimated)")
                continue
            v, s, t = sc[k]
            print(f"{k:10s} {v:10.4f} {s:9.4f} {t:9.4f} {100 * (v - t) / abs(t):+8.1f} {(v - t) / s:+7.1f}"
                  f" {'ok' if ok(v, s, t) else ''}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--example", choices=["global5000", "c172x", "737"], required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    ap.add_argument("--hold-calibration", type=Path, metavar="SCORES",
                    help="hold the calibration's sensor parameters at this scores.json's estimates")
    args = ap.parse_args(argv)
    ex = ROOT / "examples" / args.example
    gen = walkthrough.generate_module(ex)
    args.out.mkdir(parents=True, exist_ok=True)
    held = None
    if args.hold_calibration is not None:
        cal = json.loads(args.hold_calibration.read_text())["calibration"]
        held = {k: v for k, (v, _) in cal.items() if k.startswith(("b_", "k_"))}
        print("calibration held at: " + ", ".join(f"{k} {v:.4g}" for k, v in held.items()))
    for name in args.variants:
        table(run_variant(gen, ex, args.out, name, held))
    print(f"\n##### summary: every variant in {args.out}")
    docs = [json.loads((args.out / v / "scores.json").read_text()) for v in VARIANTS
            if (args.out / v / "scores.json").exists()]
    for doc in docs:
        table(doc)
    print(f"\n{'variant':10s} {'EE':>6s} {'OE':>6s}")
    for doc in docs:
        n = [sum(ok(*v) for v in doc[m]["scores"].values()) for m in ("ee", "oe")]
        print(f"{doc['variant']:10s} {n[0]:>3d}/10 {n[1]:>3d}/10")


if __name__ == "__main__":
    main()
