"""Benchmark: a campaign of N synthetic maneuvers through preprocess → reconstruct → equation error
→ output error, in process and on a local Dask cluster, and how the cost grows with N.

Data: the bundled reference campaign (seed 0) is generated once; its raw maneuvers are then
replicated with fresh, independent sensor noise (the campaign's own noise levels, from the truth
folder) until there are N of them — each replica is a distinct maneuver to every stage, and this
costs seconds instead of flying N maneuvers.  The N raw maneuvers are imported into a benchmark
database (not timed).

Stages, as the pipeline runs them on a database (the per-maneuver ones map over
:class:`aerofit.parallel.Engine`; a task carries a maneuver id and the revision to read, loads
its data through :func:`aerofit.parallel.local_database` and stores its own revision; the
aircraft and the model go to each worker once through ``common=``):

* preprocess   every maneuver: load raw, preprocess, store the revision
* reconstruct  every maneuver: load the preprocessed revision, reconstruct, store (no calibration:
  the issue's chain; calibration is per block)
* equation error  the cruise base models (CL, CD, Cm on the longitudinal replicas; CY, Cl, Cn on
  the lateral ones) in one regression per coefficient over every replica, in memory (loading the
  reconstructed revisions included)
* output error  the paper's directional corrections (Cn_beta, Cn_rs, Cn_dr) on every rudder
  maneuver, from its reconstructed revision; a small result comes back

Both paths run the same task functions on the same database, so both pay for loading and storing;
the Dask results are checked against the in-process ones (revision content hashes, output-error
increments).  Printed: wall time per stage and N, throughput (maneuvers/s), and for the largest N
the Dask speed-up and parallel efficiency  E = T_in_process / (workers × T_dask)  (cluster start-up
not timed; printed separately), beside the efficiency of a pure CPU-bound reference task on the
same cluster (what the machine allows at the moment); the load average before each part.
Medians of ``--repeat`` runs.

    .venv/bin/python benchmarks/campaign.py [--n 50 100 200 500] [--workers 2] [--repeat 1] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

OE_PARAMS = ["Cn_beta", "Cn_rs", "Cn_dr"]
OE_OUTPUTS = ["beta", "p", "r", "phi", "ay"]


# ---- the per-maneuver tasks: an id (and the revision to read) in, a revision number or small result out
def _preprocess_id(mid: str, db_path: str, run_id: str, ac: Any) -> int:
    from aerofit.parallel import local_database, revision_of_run
    from aerofit.preprocess import preprocess

    db = local_database(db_path)
    done = revision_of_run(db, mid, run_id, "preprocess")  # a rerun after a lost worker
    if done is not None:
        return done
    return db.add_derived(mid, preprocess(db.maneuver(mid, "raw"), ac).data, "raw", run_id, "preprocess")


def _reconstruct_id(item: tuple[str, int], db_path: str, run_id: str, ac: Any) -> int:
    from aerofit.parallel import local_database, revision_of_run
    from aerofit.reconstruct import reconstruct

    mid, parent = item
    db = local_database(db_path)
    done = revision_of_run(db, mid, run_id, "reconstruct")
    if done is not None:
        return done
    return db.add_derived(mid, reconstruct(db.maneuver(mid, parent).data, ac).data, parent, run_id, "reconstruct")


def _oe_id(item: tuple[str, int], db_path: str, model: Any, ac: Any) -> tuple[bool, list[float]]:
    from aerofit.estimate.output_error import fit_output_error
    from aerofit.parallel import local_database

    mid, rev = item
    man = local_database(db_path).maneuver(mid, rev)
    r = fit_output_error(model, [man], ac, OE_PARAMS, OE_OUTPUTS, sim_options={"trim": "general"})
    return (bool(r.success), [float(v) for v in r.increment])


def _spin(k: int) -> float:
    """A pure CPU-bound reference task (~0.2 s): what two processes can do on this machine now."""
    s = 0.0
    for i in range(1, 1_500_000):
        s += (k % 7 + 1) / i
    return s


# ---- data
def campaign_maneuvers(out: Path) -> tuple[list[Any], Any, dict[str, float]]:
    """Raw maneuvers of the reference campaign (generated once into *out*), aircraft, noise std."""
    from aerofit.campaign.generate import generate_campaign
    from aerofit.store import Database

    db_dir = out / "db"
    if not (db_dir / "catalog.sqlite").exists():
        t0 = time.perf_counter()
        generate_campaign(out, seed=0, db=db_dir)
        print(f"generated the reference campaign in {time.perf_counter() - t0:.1f} s")
    db = Database.open(db_dir)
    ms = [db.maneuver(i, "raw") for i in db.ids()]
    ac = db.aircraft()
    noise = json.loads((out / "truth" / "sensors.json").read_text())["noise_std"]
    db.close()
    return ms, ac, {k: float(v) for k, v in noise.items()}


def replicate(ms: list[Any], noise: dict[str, float], n: int, seed: int = 1) -> list[Any]:
    """*n* maneuvers: the originals, then copies with independent noise of the same std."""
    from aerofit.store.records import Channel, Maneuver, TimeHistory

    rng = np.random.default_rng(seed)
    out = list(ms[:n])
    k = 0
    while len(out) < n:
        base = ms[k % len(ms)]
        rep = k // len(ms) + 1
        chans = {}
        for name in base.data:
            c = base.data.channel(name)
            v = np.array(c.values, dtype=float)
            s = noise.get(name, 0.0)
            if s > 0:
                v = v + rng.normal(0.0, s, v.size)
            chans[name] = Channel(v, c.unit, c.provenance, c.source, c.dropouts)
        mid = f"{base.id}-r{rep}"
        meta = type(base.meta)(**{**base.meta.__dict__, "maneuver_id": mid})
        out.append(Maneuver(meta, TimeHistory(base.data.t, chans, name=mid)))
        k += 1
    return out


def bench_database(path: Path, ms: list[Any]) -> Path:
    """A fresh database holding *ms* as raw maneuvers."""
    from aerofit.store import Database

    shutil.rmtree(path, ignore_errors=True)
    with Database.init(path) as db:
        for m in ms:
            db.import_maneuver(m.meta, m.data)
    return path


# ---- the chain
def run_chain(db_path: Path, ac: Any, engine: Any, ee_model: Any) -> tuple[dict[str, float], dict[str, Any]]:
    """Times per stage, and what the stages produced (for comparing the two paths)."""
    from aerofit.estimate.equation_error import EquationError, maneuver_data
    from aerofit.estimate.increments import fit_groups
    from aerofit.parallel import TaskFailure
    from aerofit.store import Database

    db = Database.open(db_path)
    ids = db.ids()
    metas = {r.id: r.meta for r in db.list_maneuvers()}
    times: dict[str, float] = {}
    out: dict[str, Any] = {}
    ac_h = engine.share(ac)
    path = str(db_path)

    t0 = time.perf_counter()
    run = db.start_run("preprocess")
    pre = engine.map(_preprocess_id, ids, keys=ids, common=(path, run, ac_h))
    times["preprocess"] = time.perf_counter() - t0
    good = [(m, r) for m, r in zip(ids, pre, strict=True) if not isinstance(r, TaskFailure)]

    t0 = time.perf_counter()
    run = db.start_run("reconstruct")
    rec = engine.map(_reconstruct_id, good, keys=[m for m, _ in good], common=(path, run, ac_h))
    times["reconstruct"] = time.perf_counter() - t0
    done = [(m, r) for (m, _), r in zip(good, rec, strict=True) if not isinstance(r, TaskFailure)]
    out["revisions"] = {m: db.revisions(m)[r].data_sha256 for m, r in done}

    t0 = time.perf_counter()
    cruise = [(m, r) for m, r in done if metas[m].configuration == "CCGU"]
    lon = [db.maneuver(m, r) for m, r in cruise if metas[m].maneuver_type.startswith("elevator")]
    lat = [db.maneuver(m, r) for m, r in cruise if metas[m].maneuver_type.startswith(("aileron", "rudder"))]
    est = EquationError(drop_nonfinite=True)  # samples of long unrepaired gaps
    data = {"CCGU": {c: maneuver_data(group, ee_model, c, b=ac.geometry.b, cbar=ac.geometry.cbar)
                     for coefs, group in ((("CL", "CD", "Cm"), lon), (("CY", "Cl", "Cn"), lat)) if group
                     for c in coefs}}
    fitted = fit_groups(ee_model, data, base_group="CCGU", estimator=est).model
    times["equation_error"] = time.perf_counter() - t0

    rud = [(m, r) for m, r in done if metas[m].maneuver_type.startswith("rudder")]
    t0 = time.perf_counter()
    oe = engine.map(_oe_id, rud, keys=[m for m, _ in rud], common=(path, engine.share(fitted), ac_h))
    times["output_error"] = time.perf_counter() - t0
    out["oe"] = {m: r for (m, _), r in zip(rud, oe, strict=True) if not isinstance(r, TaskFailure)}
    times["n_rudder"] = float(len(rud))
    times["oe_converged"] = float(sum(1 for r in out["oe"].values() if r[0]))
    times["failed"] = float(len(ids) - len(done) + len(rud) - len(out["oe"]))
    db.close()
    return times, out


def _load() -> str:
    return "load average " + " ".join(f"{v:.2f}" for v in os.getloadavg())


def main() -> None:
    from aerofit.aero.model import AeroModel
    from aerofit.campaign import s3b
    from aerofit.parallel import Engine

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[50, 100, 200, 500])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("/tmp/aerofit-bench-campaign"))
    args = ap.parse_args()

    ms, ac, noise = campaign_maneuvers(args.out)
    ee_model = AeroModel.from_toml(s3b.data_path("s3b_ee_model.toml"))
    ee_model = AeroModel([t for t in ee_model.terms if not t.when], ee_model.force_axes, ee_model.moment_axes,
                         ee_model.name)  # the cruise base structure
    stages = ("preprocess", "reconstruct", "equation_error", "output_error")
    work = args.out / "bench"
    # warm-up: compile (or load from numba's cache) every stage's kernels outside the timings, on one
    # cruise maneuver of each kind (elevator, aileron, rudder: so equation and output error run too)
    kinds = {m.meta.maneuver_type.split("_")[0]: m for m in reversed(ms) if m.meta.configuration == "CCGU"}
    warm = [kinds[k] for k in ("elevator", "aileron", "rudder")]
    run_chain(bench_database(work / "warm", warm), ac, Engine(), ee_model)

    print(f"\nin process (1 core), medians of {args.repeat}; {_load()}")
    print(f"{'N':>5} " + " ".join(f"{s:>15}" for s in stages) + f" {'total':>9} {'s/maneuver':>11}")
    results: dict[int, dict[str, float]] = {}
    produced: dict[int, dict[str, Any]] = {}
    for n in args.n:
        db_path = bench_database(work / f"n{n}", replicate(ms, noise, n))
        runs = [run_chain(db_path, ac, Engine(), ee_model) for _ in range(args.repeat)]
        med = {k: statistics.median(r[0][k] for r in runs) for k in runs[0][0]}
        results[n] = med
        produced[n] = runs[-1][1]
        tot = sum(med[s] for s in stages)
        print(f"{n:>5} " + " ".join(f"{med[s]:>14.2f}s" for s in stages) + f" {tot:>8.1f}s {tot / n:>10.3f}s"
              f"   (output error: {int(med['oe_converged'])}/{int(med['n_rudder'])} rudder maneuvers converged)")
    n = max(args.n)
    db_path = work / f"n{n}"
    spin = list(range(8 * args.workers))
    t0 = time.perf_counter()
    spin_ref = Engine().map(_spin, spin)
    spin_in = time.perf_counter() - t0
    print(f"\nlocal Dask cluster, {args.workers} workers; {_load()}")
    t0 = time.perf_counter()
    with Engine(workers=args.workers) as eng:
        startup = time.perf_counter() - t0
        run_chain(bench_database(work / "warm", replicate(warm, noise, 2 * len(warm))), ac, eng,
                  ee_model)  # warm the workers' kernels
        t0 = time.perf_counter()
        spin_got = eng.map(_spin, spin, chunk_size=1)
        spin_dask = time.perf_counter() - t0
        druns = [run_chain(db_path, ac, eng, ee_model) for _ in range(args.repeat)]
    assert spin_got == spin_ref
    dmed = {k: statistics.median(r[0][k] for r in druns) for k in druns[0][0]}
    dprod = druns[-1][1]
    same_rev = dprod["revisions"] == produced[n]["revisions"]
    same_oe = dprod["oe"] == produced[n]["oe"]
    print(f"N = {n}: in process vs local Dask cluster ({args.workers} workers; start-up {startup:.1f} s, not "
          f"counted); {_load()}")
    print(f"same results on both paths: reconstructed revisions {'yes' if same_rev else 'NO'} "
          f"({len(produced[n]['revisions'])} content hashes), output-error increments {'yes' if same_oe else 'NO'}")
    print(f"{'stage':>15} {'in process':>11} {'dask':>9} {'speed-up':>9} {'efficiency':>11} {'maneuvers/s (dask)':>19}")
    for s in stages:
        t1, t2 = results[n][s], dmed[s]
        count = results[n]["n_rudder"] if s == "output_error" else n
        par = s != "equation_error"
        eff = f"{100 * t1 / (args.workers * t2):>10.0f}%" if par else f"{'(serial)':>11}"
        print(f"{s:>15} {t1:>10.2f}s {t2:>8.2f}s {t1 / t2:>8.2f}x {eff} {count / t2:>19.1f}")
    t1 = sum(results[n][s] for s in stages if s != "equation_error")
    t2 = sum(dmed[s] for s in stages if s != "equation_error")
    print(f"{'per-maneuver':>15} {t1:>10.2f}s {t2:>8.2f}s {t1 / t2:>8.2f}x {100 * t1 / (args.workers * t2):>10.0f}%")
    print(f"{'CPU reference':>15} {spin_in:>10.2f}s {spin_dask:>8.2f}s {spin_in / spin_dask:>8.2f}x "
          f"{100 * spin_in / (args.workers * spin_dask):>10.0f}%   ({len(spin)} pure-Python tasks, what the cores allow now)")


if __name__ == "__main__":
    main()
