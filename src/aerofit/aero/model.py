"""Aerodynamic model structure: coefficients as sums of (nodal spline × regressor) terms.

One representation serves the truth model of the reference campaign, the baseline (OFT)
database, and identified models (paper Eqs. 1-2 and 14; the TOML format in docs/FORMATS.md).  A term is

    value(x_1[, x_2]) · regressor(variables)     [· 1 if the configuration matches `when`]

where ``value`` is a scalar or a nodal spline (linear or natural cubic) in one or two
variables, so the parameters are the term's values at its knots — a table.

TOML form::

    name = "s3b-identified"
    force_axes = "lift_drag"      # CL, CD, CY   (or "body": CX, CY, CZ)
    moment_axes = "stability"     # Cl, Cn about stability axes (or "body"); Cm either way
    [coefficient.Cm]
    terms = [
      { name = "Cm_0", regressor = "1", spline = { mach = { knots = [0.23, 0.4, 0.6], degree = 1 } } },
      { name = "Cm_alpha", regressor = "alpha", value = -1.1 },
      { name = "Cm_adot", regressor = "adothat", fixed = -4.0 },
      { name = "dCm_dF25", regressor = "1", when = { flap_deg = 25 } },
    ]

Angles in knots may be given in degrees with ``unit = "deg"`` in the spline dimension; they are
stored in radians and displayed in the unit given.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..errors import ChannelError, ModelSpecError, missing_channel, suggest
from ..units import to_si
from .basis import NodalBasis
from .expr import Polynomial, evaluate_polynomial, parse_regressor, variables_of

VARIABLES: tuple[str, ...] = (
    "alpha", "beta", "mach", "phat", "qhat", "rhat", "pshat", "rshat", "adothat", "bdothat",
    "de", "da", "dr", "dsp", "dH", "det", "dtr", "dF", "dLG", "dpylon", "V", "qbar", "h",
    "p", "q", "r",
)
VAR_INDEX = {v: i for i, v in enumerate(VARIABLES)}
NV = len(VARIABLES)

FORCE_AXES = {"lift_drag": ("CD", "CY", "CL"), "body": ("CX", "CY", "CZ")}
MOMENTS = ("Cl", "Cm", "Cn")
_TERM_KEYS = {"name", "regressor", "spline", "value", "fixed", "prior", "when", "info"}
_WHEN_KEYS = {"flap_deg", "gear", "configuration", "spoiler_interconnect", "maneuver_type", "block", "pylon"}


@dataclass(frozen=True)
class SplineDim:
    variable: str
    basis: NodalBasis
    unit: str = ""  # display unit of the knots ("deg" or "")

    @property
    def display_knots(self) -> list[float]:
        k = np.asarray(self.basis.knots)
        return list(np.rad2deg(k)) if self.unit == "deg" else list(k)


@dataclass(frozen=True)
class Term:
    """One model term.  ``value``/``prior_value``/``prior_std`` have one entry per parameter."""

    name: str
    coefficient: str
    regressor: str
    poly: Polynomial
    dims: tuple[SplineDim, ...] = ()
    value: np.ndarray = field(default_factory=lambda: np.zeros(1))
    fixed: bool = False
    prior_value: np.ndarray | None = None
    prior_std: np.ndarray | None = None
    when: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(d.basis.size for d in self.dims)

    @property
    def n_params(self) -> int:
        return int(np.prod(self.shape)) if self.dims else 1

    def parameter_names(self) -> list[str]:
        if not self.dims:
            return [self.name]
        grids = np.meshgrid(*[d.display_knots for d in self.dims], indexing="ij")
        names = []
        for idx in np.ndindex(*self.shape):
            label = ",".join(f"{d.variable}={float(g[idx]):g}" for d, g in zip(self.dims, grids, strict=True))
            names.append(f"{self.name}[{label}]")
        return names

    def applies(self, meta: Mapping[str, Any] | None) -> bool:
        """Whether the term is active for a maneuver with metadata *meta*."""
        if not self.when:
            return True
        if meta is None:
            return False
        for key, allowed in self.when:
            have = meta.get(key, meta.get("extra", {}).get(key) if isinstance(meta.get("extra"), Mapping) else None)
            if have is None:
                return False
            if key == "flap_deg":
                if not any(abs(float(have) - float(a)) < 0.5 for a in allowed):
                    return False
            elif have not in allowed and str(have) not in [str(a) for a in allowed]:
                return False
        return True

    def basis_matrix(self, variables: Mapping[str, np.ndarray], n: int) -> np.ndarray:
        """Spline basis values (n, n_params) (ones for a scalar term)."""
        if not self.dims:
            return np.ones((n, 1))
        mats = [d.basis.design_matrix(variables[d.variable]) for d in self.dims]
        if len(mats) == 1:
            return mats[0]
        return np.einsum("ni,nj->nij", mats[0], mats[1]).reshape(n, -1)  # C order, first dim major


class CompiledAero(NamedTuple):
    """Flat arrays of a model's structure for the numba kernel (see aero.compiled)."""

    force_mode: int  # 0 body (CX CY CZ), 1 lift/drag (CD CY CL)
    moment_mode: int  # 0 body, 1 stability axes
    t_slot: np.ndarray  # int64[T] output slot 0..5 (X-like, CY, Z-like, Cl, Cm, Cn)
    t_poff: np.ndarray  # int64[T] offset of the term's parameters in theta
    t_dim_var: np.ndarray  # int64[T, 2] variable index of spline dims, -1 unused
    t_nk: np.ndarray  # int64[T, 2] knots per dim (1 when unused)
    knots: np.ndarray  # float64[T, 2, KMAX]
    poly: np.ndarray  # float64[T, 2, KMAX-1, 4, KMAX] interval polynomials of the bases
    m_term: np.ndarray  # int64[M] term of each monomial
    m_coef: np.ndarray  # float64[M]
    m_atoms: np.ndarray  # int64[M, AMAX] atom codes func*NV + var, -1 unused


class AeroModel:
    """A complete aerodynamic model (see module docstring)."""

    def __init__(
        self,
        terms: Sequence[Term],
        force_axes: str = "lift_drag",
        moment_axes: str = "stability",
        name: str = "model",
        metadata: Mapping[str, Any] | None = None,
    ) -> None:
        if force_axes not in FORCE_AXES:
            raise ModelSpecError(f"force_axes must be one of {sorted(FORCE_AXES)}, got {force_axes!r}")
        if moment_axes not in ("stability", "body"):
            raise ModelSpecError(f"moment_axes must be 'stability' or 'body', got {moment_axes!r}")
        self.force_axes = force_axes
        self.moment_axes = moment_axes
        self.name = name
        self.metadata = dict(metadata or {})
        allowed = self.coefficients
        seen: set[str] = set()
        for t in terms:
            if t.coefficient not in allowed:
                raise ModelSpecError(
                    f"term {t.name!r}: coefficient {t.coefficient!r} not in {allowed} for force_axes={force_axes!r}"
                )
            if t.name in seen:
                raise ModelSpecError(f"duplicate term name {t.name!r}")
            seen.add(t.name)
        self.terms: tuple[Term, ...] = tuple(terms)
        offs = np.cumsum([0] + [t.n_params for t in self.terms])
        self._offsets = offs
        self.parameter_names: list[str] = [n for t in self.terms for n in t.parameter_names()]

    # ---- structure --------------------------------------------------------------------
    @property
    def coefficients(self) -> tuple[str, ...]:
        f = FORCE_AXES[self.force_axes]
        return (f[2], f[0], f[1]) + MOMENTS if self.force_axes == "lift_drag" else f + MOMENTS

    @property
    def n_params(self) -> int:
        return int(self._offsets[-1])

    def term(self, name: str) -> Term:
        for t in self.terms:
            if t.name == name:
                return t
        raise ModelSpecError(f"model {self.name!r} has no term {name!r}{suggest(name, [t.name for t in self.terms])}")

    def term_slice(self, name: str) -> slice:
        i = [t.name for t in self.terms].index(self.term(name).name)
        return slice(int(self._offsets[i]), int(self._offsets[i + 1]))

    def terms_of(self, coef: str) -> list[Term]:
        if coef not in self.coefficients:
            raise ModelSpecError(f"model {self.name!r} has no coefficient {coef!r}; it has {self.coefficients}")
        return [t for t in self.terms if t.coefficient == coef]

    def parameters_of(self, coef: str) -> list[str]:
        return [n for t in self.terms_of(coef) for n in t.parameter_names()]

    def parameter_indices(self, names: Sequence[str]) -> np.ndarray:
        index = {n: i for i, n in enumerate(self.parameter_names)}
        out = []
        for n in names:
            if n not in index:
                raise ModelSpecError(f"model {self.name!r} has no parameter {n!r}{suggest(n, index)}")
            out.append(index[n])
        return np.array(out, dtype=np.int64)

    @property
    def theta(self) -> np.ndarray:
        return np.concatenate([np.asarray(t.value, float).ravel() for t in self.terms]) if self.terms else np.zeros(0)

    @property
    def fixed_mask(self) -> np.ndarray:
        return np.concatenate([np.full(t.n_params, t.fixed) for t in self.terms]) if self.terms else np.zeros(0, bool)

    def prior(self) -> tuple[np.ndarray, np.ndarray]:
        """A-priori values and standard deviations per parameter (NaN where none)."""
        pv, ps = [], []
        for t in self.terms:
            pv.append(np.full(t.n_params, np.nan) if t.prior_value is None else np.asarray(t.prior_value, float).ravel())
            ps.append(np.full(t.n_params, np.nan) if t.prior_std is None else np.asarray(t.prior_std, float).ravel())
        return (np.concatenate(pv), np.concatenate(ps)) if pv else (np.zeros(0), np.zeros(0))

    def with_theta(self, theta: np.ndarray, name: str | None = None) -> AeroModel:
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (self.n_params,):
            raise ModelSpecError(f"theta has shape {theta.shape}, model {self.name!r} has {self.n_params} parameters")
        terms = [
            replace(t, value=theta[self._offsets[i]:self._offsets[i + 1]].copy()) for i, t in enumerate(self.terms)
        ]
        return AeroModel(terms, self.force_axes, self.moment_axes, name or self.name, self.metadata)

    def with_terms(self, terms: Sequence[Term], name: str | None = None) -> AeroModel:
        """A model with *terms* replacing same-named terms and the rest appended."""
        new = {t.name: t for t in terms}
        merged = [new.pop(t.name, t) for t in self.terms] + list(new.values())
        return AeroModel(merged, self.force_axes, self.moment_axes, name or self.name, self.metadata)

    def frozen(self, name: str | None = None) -> AeroModel:
        """All terms fixed at their current values (the paper's frozen base model)."""
        return AeroModel([replace(t, fixed=True) for t in self.terms], self.force_axes, self.moment_axes,
                         name or self.name, self.metadata)

    def active_mask(self, meta: Mapping[str, Any] | None) -> np.ndarray:
        return np.array([t.applies(meta) for t in self.terms], dtype=bool)

    def required_variables(self) -> set[str]:
        names = set()
        for t in self.terms:
            names |= {VARIABLES[i] for i in variables_of(t.poly)}
            names |= {d.variable for d in t.dims}
        return names

    # ---- evaluation (NumPy) -------------------------------------------------------------
    def _columns(self, variables: Mapping[str, np.ndarray], needed: set[str]) -> tuple[dict[int, np.ndarray], int]:
        n = None
        cols = {}
        for v in needed:
            if v not in variables:
                raise missing_channel(v, variables, where="model variables", needed_by=f"aero model {self.name!r}")
            a = np.atleast_1d(np.asarray(variables[v], dtype=float))
            n = a.size if n is None else n
            cols[VAR_INDEX[v]] = a
        if n is None:
            n = len(next(iter(variables.values()))) if variables else 1
        return cols, n

    def term_regressor(self, term: Term, variables: Mapping[str, np.ndarray], meta: Mapping[str, Any] | None) -> np.ndarray:
        """Design-matrix columns of one term, shape (n, n_params) (zeros if inactive)."""
        needed = {VARIABLES[i] for i in variables_of(term.poly)} | {d.variable for d in term.dims}
        cols, n = self._columns(variables, needed)
        if not term.applies(meta):
            return np.zeros((n, term.n_params))
        reg = evaluate_polynomial(term.poly, cols, n)
        return term.basis_matrix(variables, n) * reg[:, None]

    def design_matrix(
        self, coef: str, variables: Mapping[str, np.ndarray], meta: Mapping[str, Any] | None
    ) -> tuple[np.ndarray, list[str]]:
        """Regressor matrix A of Eq. (3) for *coef*: columns = :meth:`parameters_of`."""
        blocks = [self.term_regressor(t, variables, meta) for t in self.terms_of(coef)]
        if not blocks:
            n = len(next(iter(variables.values())))
            return np.zeros((n, 0)), []
        return np.hstack(blocks), self.parameters_of(coef)

    def evaluate(
        self, variables: Mapping[str, np.ndarray], meta: Mapping[str, Any] | None = None, theta: np.ndarray | None = None
    ) -> dict[str, np.ndarray]:
        """Coefficient histories in the model's own axes."""
        model = self if theta is None else self.with_theta(theta)
        out = {}
        for coef in model.coefficients:
            X, _ = model.design_matrix(coef, variables, meta)
            sl = [model.term_slice(t.name) for t in model.terms_of(coef)]
            th = np.concatenate([model.theta[s] for s in sl]) if sl else np.zeros(0)
            out[coef] = X @ th if X.shape[1] else np.zeros(X.shape[0])
        return out

    def body_coefficients(
        self, variables: Mapping[str, np.ndarray], meta: Mapping[str, Any] | None = None, theta: np.ndarray | None = None
    ) -> np.ndarray:
        """(n, 6) body-axis CX CY CZ Cl Cm Cn."""
        from ..frames import lift_drag_to_body, stability_to_body_moments

        c = self.evaluate(variables, meta, theta)
        alpha = np.asarray(variables["alpha"], float) if ("alpha" in variables) else np.zeros_like(c["Cm"])
        if self.force_axes == "lift_drag":
            CX, CZ = lift_drag_to_body(c["CL"], c["CD"], alpha)
        else:
            CX, CZ = c["CX"], c["CZ"]
        Cl, Cn = (stability_to_body_moments(c["Cl"], c["Cn"], alpha) if self.moment_axes == "stability"
                  else (c["Cl"], c["Cn"]))
        return np.stack([CX, c["CY"], CZ, Cl, c["Cm"], Cn], axis=-1)

    # ---- compiled form --------------------------------------------------------------------
    def compile(self) -> CompiledAero:
        T = len(self.terms)
        kmax = max([1] + [d.basis.size for t in self.terms for d in t.dims])
        slots = {c: i for i, c in enumerate(FORCE_AXES[self.force_axes] + MOMENTS)}
        t_slot = np.array([slots[t.coefficient] for t in self.terms], dtype=np.int64)
        t_poff = np.asarray(self._offsets[:-1], dtype=np.int64)
        t_dim_var = -np.ones((T, 2), dtype=np.int64)
        t_nk = np.ones((T, 2), dtype=np.int64)
        knots = np.zeros((T, 2, kmax))
        poly = np.zeros((T, 2, max(kmax - 1, 1), 4, kmax))
        monos: list[tuple[int, float, list[int]]] = []
        for i, t in enumerate(self.terms):
            if len(t.dims) > 2:
                raise ModelSpecError(f"term {t.name!r}: at most two spline dimensions")
            for j, d in enumerate(t.dims):
                K = d.basis.size
                t_dim_var[i, j] = VAR_INDEX[d.variable]
                t_nk[i, j] = K
                knots[i, j, :K] = d.basis.knots
                if K > 1:
                    poly[i, j, : K - 1, :, :K] = d.basis.interval_polynomials()
            for mono, c in t.poly.items():
                monos.append((i, c, [f * NV + v for f, v in mono]))
        amax = max([1] + [len(a) for _, _, a in monos])
        m_atoms = -np.ones((len(monos), amax), dtype=np.int64)
        for k, (_, _, a) in enumerate(monos):
            m_atoms[k, : len(a)] = a
        return CompiledAero(
            force_mode=1 if self.force_axes == "lift_drag" else 0,
            moment_mode=1 if self.moment_axes == "stability" else 0,
            t_slot=t_slot, t_poff=t_poff, t_dim_var=t_dim_var, t_nk=t_nk, knots=knots, poly=poly,
            m_term=np.array([m[0] for m in monos], dtype=np.int64),
            m_coef=np.array([m[1] for m in monos], dtype=float),
            m_atoms=m_atoms,
        )

    # ---- serialization ----------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-able description (round-trips through :meth:`from_dict`)."""
        coefs: dict[str, Any] = {}
        for t in self.terms:
            d: dict[str, Any] = {"name": t.name, "regressor": t.regressor}
            if t.dims:
                d["spline"] = {
                    s.variable: {"knots": [float(k) for k in s.display_knots], "degree": s.basis.degree,
                                 **({"unit": s.unit} if s.unit else {})}
                    for s in t.dims
                }
            val = np.asarray(t.value, float).ravel()
            d["value"] = float(val[0]) if not t.dims else [float(v) for v in val]
            if t.fixed:
                d["fixed"] = True
            if t.prior_value is not None:
                pv = np.asarray(t.prior_value, float).ravel()
                d["prior"] = {"value": float(pv[0]) if not t.dims else [float(v) for v in pv]}
                if t.prior_std is not None:
                    ps = np.asarray(t.prior_std, float).ravel()
                    d["prior"]["std"] = float(ps[0]) if not t.dims else [float(v) for v in ps]
            if t.when:
                d["when"] = {k: (list(v) if len(v) > 1 else v[0]) for k, v in t.when}
            if t.info:
                d["info"] = t.info
            coefs.setdefault(t.coefficient, {"terms": []})["terms"].append(d)
        return {"name": self.name, "force_axes": self.force_axes, "moment_axes": self.moment_axes,
                "metadata": self.metadata, "coefficient": coefs}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    @classmethod
    def from_toml(cls, path: str | Path) -> AeroModel:
        from ..tomlfile import load_toml

        path = Path(path)
        model = cls.from_dict(load_toml(path, "model file", ModelSpecError), where=str(path))
        if not model.terms:
            raise ModelSpecError(f"{path}: the model has no terms; expected at least one table [coefficient.C] "
                                 "with terms = [{ name = ..., regressor = ... }]")
        return model

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], where: str = "model") -> AeroModel:
        allowed = {"name", "force_axes", "moment_axes", "coefficient", "metadata"}
        for k in doc:
            if k not in allowed:
                raise ModelSpecError(f"unknown key {k!r} in {where}{suggest(k, allowed)}")
        terms = []
        for coef, body in dict(doc.get("coefficient", {})).items():
            if not isinstance(body, Mapping) or set(body) - {"terms"}:
                raise ModelSpecError(f"[coefficient.{coef}] in {where} must contain only 'terms'")
            for i, td in enumerate(body.get("terms", [])):
                terms.append(_term_from_dict(td, coef, f"{where} [coefficient.{coef}] terms[{i}]"))
        return cls(terms, str(doc.get("force_axes", "lift_drag")), str(doc.get("moment_axes", "stability")),
                   str(doc.get("name", "model")), doc.get("metadata"))


def make_term(
    name: str,
    coefficient: str,
    regressor: str = "1",
    spline: Mapping[str, Mapping[str, Any]] | None = None,
    value: Any = 0.0,
    fixed: bool = False,
    prior: Mapping[str, Any] | None = None,
    when: Mapping[str, Any] | None = None,
    info: Mapping[str, Any] | None = None,
) -> Term:
    """Python API equivalent of one TOML term table."""
    d: dict[str, Any] = {"name": name, "regressor": regressor, "value": value}
    if spline:
        d["spline"] = spline
    if fixed:
        d["fixed"] = fixed
    if prior:
        d["prior"] = prior
    if when:
        d["when"] = when
    if info:
        d["info"] = dict(info)
    return _term_from_dict(d, coefficient, f"term {name!r}")


def _term_from_dict(td: Mapping[str, Any], coef: str, where: str) -> Term:
    if not isinstance(td, Mapping):
        raise ModelSpecError(f"{where} must be a table, got {td!r}")
    for k in td:
        if k not in _TERM_KEYS:
            raise ModelSpecError(f"unknown key {k!r} in {where}{suggest(k, _TERM_KEYS)}")
    if "name" not in td:
        raise ModelSpecError(f"{where} needs a 'name'")
    name = str(td["name"])
    regressor = str(td.get("regressor", "1"))
    poly = parse_regressor(regressor, VARIABLES)
    dims = []
    for var, sd in dict(td.get("spline", {})).items():
        if var not in VAR_INDEX:
            raise ModelSpecError(f"{where}: spline variable {var!r} unknown{suggest(var, VARIABLES)}")
        if not isinstance(sd, Mapping) or "knots" not in sd or set(sd) - {"knots", "degree", "unit"}:
            raise ModelSpecError(f"{where}: spline.{var} must be {{knots = [...], degree = 1|3, unit = 'deg'}}")
        unit = str(sd.get("unit", ""))
        kn = np.asarray(sd["knots"], dtype=float)
        if unit:
            kn = to_si(kn, unit, expect="rad")
        dims.append(SplineDim(var, NodalBasis(tuple(float(k) for k in kn), int(sd.get("degree", 1))), unit))
    if len(dims) > 2:
        raise ModelSpecError(f"{where}: at most two spline dimensions (got {len(dims)})")
    n = int(np.prod([d.basis.size for d in dims])) if dims else 1

    def vec(v: Any, what: str) -> np.ndarray:
        a = np.asarray(v, dtype=float).ravel()
        if a.size == 1:
            a = np.full(n, a[0])
        if a.size != n or not np.all(np.isfinite(a)):
            raise ModelSpecError(f"{where}: {what} must be a finite number or a list of {n} numbers, got {v!r}")
        return a

    fixed_spec = td.get("fixed", False)
    value = vec(td.get("value", 0.0), "value")
    fixed = False
    if isinstance(fixed_spec, bool):
        fixed = fixed_spec
        if fixed and "value" not in td:  # held at what?  Not silently at 0
            raise ModelSpecError(f"{where}: term {name!r} has fixed = true but no value; give the value it is "
                                 "held at (value = ..., or fixed = VALUE)")
    else:
        value, fixed = vec(fixed_spec, "fixed"), True
    pv = ps = None
    if "prior" in td:
        pr = td["prior"]
        if isinstance(pr, Mapping):
            if set(pr) - {"value", "std"} or "value" not in pr:
                raise ModelSpecError(f"{where}: prior must be {{value = ..., std = ...}}")
            pv = vec(pr["value"], "prior value")
            ps = vec(pr["std"], "prior std") if "std" in pr else None
            if ps is not None and np.any(ps <= 0):
                raise ModelSpecError(f"{where}: prior std must be positive")
        else:
            pv = vec(pr, "prior")
        if "value" not in td and not fixed:
            value = pv.copy()
    when = []
    for k, v in dict(td.get("when", {})).items():
        if k not in _WHEN_KEYS:
            raise ModelSpecError(f"{where}: unknown 'when' key {k!r}{suggest(k, _WHEN_KEYS)}")
        when.append((k, tuple(v) if isinstance(v, list | tuple) else (v,)))
    return Term(name, coef, regressor, poly, tuple(dims), value, fixed, pv, ps, tuple(when), dict(td.get("info", {})))


def compute_variables(
    channels: Mapping[str, np.ndarray],
    b: float,
    cbar: float,
    meta: Mapping[str, Any] | None = None,
    needed: set[str] | None = None,
) -> dict[str, np.ndarray]:
    """Model variables (VARIABLES) from standard channels.

    Nondimensional rates use V: ``phat = p b/(2V)``, ``qhat = q cbar/(2V)``, ``rhat = r b/(2V)``,
    ``pshat/rshat`` from stability-axis rates, ``adothat = alpha_dot cbar/(2V)`` (channel
    ``alpha_dot``), ``bdothat = beta_dot b/(2V)``.  ``dF`` and ``dLG`` come from channels when
    present, else from the metadata (``flap_deg``, ``gear``); ``dpylon`` from ``meta['extra']['pylon']``.
    """
    needed = set(VARIABLES) if needed is None else set(needed)
    out: dict[str, np.ndarray] = {}
    n = len(np.atleast_1d(channels["V"])) if "V" in channels else None

    def ch(name: str) -> np.ndarray:
        if name not in channels:
            raise missing_channel(name, channels, where="maneuver channels", needed_by="aero model variables")
        return np.asarray(channels[name], dtype=float)

    meta = meta or {}
    for v in needed:
        try:
            if v in ("phat", "rhat"):
                out[v] = ch(v[0]) * b / (2 * ch("V"))
            elif v == "qhat":
                out[v] = ch("q") * cbar / (2 * ch("V"))
            elif v in ("pshat", "rshat"):
                a = ch("alpha")
                p, r = ch("p"), ch("r")
                rate = p * np.cos(a) + r * np.sin(a) if v == "pshat" else r * np.cos(a) - p * np.sin(a)
                out[v] = rate * b / (2 * ch("V"))
            elif v == "adothat":
                out[v] = ch("alpha_dot") * cbar / (2 * ch("V"))
            elif v == "bdothat":
                out[v] = ch("beta_dot") * b / (2 * ch("V"))
            elif v == "dF" and "dF" not in channels and "flap_deg" in meta:
                out[v] = np.full(n or 1, np.deg2rad(float(meta["flap_deg"])))
            elif v == "dLG" and "dLG" not in channels and "gear" in meta:
                out[v] = np.full(n or 1, 1.0 if meta["gear"] == "down" else 0.0)
            elif v == "dpylon" and "dpylon" not in channels:
                extra = meta.get("extra", {}) if isinstance(meta.get("extra", {}), Mapping) else {}
                out[v] = np.full(n or 1, float(extra.get("pylon", meta.get("pylon", 0.0))))
            else:
                out[v] = ch(v)
        except ChannelError:
            raise
    return out
