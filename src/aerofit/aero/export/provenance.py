"""What an exported term is: fitted (with its standard errors), held, blended or never estimated.

A simulator file says nothing about where its numbers came from unless the exporter writes it:
a coefficient that was never fitted looks just like one that was.  :func:`term_provenance`
classifies every term of a model from the fits stored with it (a model record's ``fits``:
``{coefficient: fit JSON}``, each with ``parameters: {name: {"value", "std", "fixed"[,
"std_calibration", "std_total"]}}`` as :class:`~aerofit.estimate.EquationErrorResult` writes it):

``fitted``
    every parameter of the term is a free parameter of a stored fit with a positive σ.  The σ
    exported is ``std_total`` (the calibration's covariance included) where the fit carries it
    for every parameter of the term, else ``std`` (colored-residual corrected); which one is
    said (``std_kind``).
``held``
    the term is fixed in the model (a frozen base model's or baseline value, or an a-priori
    value), or the fit held it: not estimated here, no σ.
``not_estimated``
    no stored fit estimated it: the model was exported without fits (a model file), the fit
    did not include it, or the fit had no data for it (σ 0, left at its starting value).
``blended``
    a term of a blended model (:mod:`aerofit.aero.blend`) with identified terms in it: those
    inside their envelope, the baseline's outside; a blend carries no σ.  A blended term with
    nothing identified in it is the baseline's everywhere: ``held``.

A model read from a DAVE-ML file written here keeps what the file said in
``Term.info["provenance"]`` (``status``, ``std``, ``std_kind``), so a re-export writes it again.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ..model import AeroModel, Term

Status = Literal["fitted", "held", "not_estimated", "blended"]
STATUSES: tuple[str, ...] = ("fitted", "held", "not_estimated", "blended")


@dataclass(frozen=True)
class TermProvenance:
    """Where one exported term's values came from.

    Attributes
    ----------
    name, coefficient : the term's
    status : ``"fitted"``, ``"held"``, ``"not_estimated"`` or ``"blended"`` (module docstring)
    std : the 1σ standard error of each parameter, in the term's parameter order (C order of
        its table, as the exported ``dataTable``); None where the term has no σ
    std_kind : ``"std_total"`` (calibration included) or ``"std"``; None without σ
    source : what set the values, in words (e.g. ``"equation_error on group CCGU-lat"``)
    """

    name: str
    coefficient: str
    status: Status
    std: np.ndarray | None
    std_kind: str | None
    source: str

    def describe(self) -> str:
        """One sentence for a file's description or comment."""
        if self.status == "fitted":
            kind = ("σ total, the calibration's uncertainty included" if self.std_kind == "std_total"
                    else "σ, colored-residual standard error")
            assert self.std is not None
            sig = (f"{float(self.std[0]):.6g}" if self.std.size == 1 else
                   f"{float(self.std.min()):.3g} to {float(self.std.max()):.3g} over the table")
            return f"fitted ({self.source}); 1{kind}: {sig}"
        if self.status == "held":
            return f"held at its given value, not estimated ({self.source})"
        if self.status == "blended":
            return f"blended ({self.source}); no σ"
        return f"never estimated ({self.source}); its value is the model's as given, no σ"

    def tag(self) -> str:
        """Machine-readable form for a file's description: ``aerofit: status=... std_kind=...``."""
        return f"aerofit: status={self.status}" + (f" std_kind={self.std_kind}" if self.std_kind else "")

    def to_dict(self) -> dict[str, Any]:
        std: Any = None
        if self.std is not None:
            std = float(self.std[0]) if self.std.size == 1 else [float(s) for s in self.std]
        return {"coefficient": self.coefficient, "status": self.status, "std": std, "std_kind": self.std_kind,
                "source": self.source}


def _finite_pos(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def _from_fit(t: Term, fit: Mapping[str, Any]) -> TermProvenance | None:
    params = fit.get("parameters") or {}
    names = t.parameter_names()
    if not names or not all(n in params for n in names):
        return None
    ps = [params[n] for n in names]
    where = f"{fit.get('method', 'fit')}" + (f" on group {fit['group']}" if fit.get("group") else "")
    if any(p.get("fixed") for p in ps):
        return TermProvenance(t.name, t.coefficient, "held", None, None, f"held in the {where}")
    if all(_finite_pos(p.get("std_total")) for p in ps):
        return TermProvenance(t.name, t.coefficient, "fitted",
                              np.array([float(p["std_total"]) for p in ps]), "std_total", where)
    if all(_finite_pos(p.get("std")) for p in ps):
        return TermProvenance(t.name, t.coefficient, "fitted", np.array([float(p["std"]) for p in ps]), "std", where)
    return TermProvenance(t.name, t.coefficient, "not_estimated", None, None,
                          f"no data for it in the {where}: left at its starting value")


def _from_info(t: Term) -> TermProvenance | None:
    pv = t.info.get("provenance")
    if not isinstance(pv, Mapping) or pv.get("status") not in STATUSES:
        return None
    std = pv.get("std")
    arr = None if std is None else np.atleast_1d(np.asarray(std, float))
    return TermProvenance(t.name, t.coefficient, pv["status"], arr, pv.get("std_kind") if arr is not None else None,
                          str(pv.get("source") or "as read from the imported file"))


def term_provenance(model: AeroModel, fits: Mapping[str, Mapping[str, Any]] | None = None
                    ) -> dict[str, TermProvenance]:
    """``{term name: TermProvenance}`` of every term of *model* (the rules: module docstring).

    *fits* is ``{coefficient: fit JSON}`` (a model record's ``fits``); None or {} for a model
    without stored fits.
    """
    out: dict[str, TermProvenance] = {}
    for t in model.terms:
        if t.fixed:
            out[t.name] = TermProvenance(t.name, t.coefficient, "held", None, None,
                                         "fixed in the model: a baseline, frozen-base or a-priori value")
            continue
        fit = (fits or {}).get(t.coefficient)
        got = _from_fit(t, fit) if isinstance(fit, Mapping) else None
        if got is None:
            got = _from_info(t)
        if got is None and isinstance(t.info.get("blend"), Mapping):
            b = t.info["blend"]
            ident, based = b.get("identified_terms") or [], b.get("baseline_terms") or []
            if ident:
                got = TermProvenance(t.name, t.coefficient, "blended", None, None,
                                     f"identified {', '.join(ident)} inside the envelope, baseline "
                                     f"{', '.join(based) or 'none'} outside")
            else:  # nothing identified for it: the baseline's value everywhere
                got = TermProvenance(t.name, t.coefficient, "held", None, None,
                                     f"the baseline's {', '.join(based) or 'value'}: nothing identified for it "
                                     "in the blend")
        if got is None:
            got = TermProvenance(t.name, t.coefficient, "not_estimated", None, None,
                                 "no fit stored with the model covers it")
        out[t.name] = got
    return out


def parse_tag(text: str) -> dict[str, str]:
    """The ``aerofit: status=... std_kind=...`` tag of a description written by :meth:`TermProvenance.tag`."""
    import re

    m = re.search(r"aerofit: status=(\w+)(?: std_kind=(\w+))?", text or "")
    if not m or m.group(1) not in STATUSES:
        return {}
    return {"status": m.group(1), **({"std_kind": m.group(2)} if m.group(2) else {})}


def counts(prov: Mapping[str, TermProvenance]) -> dict[str, int]:
    """``{status: number of terms}`` for every status."""
    return {s: sum(1 for p in prov.values() if p.status == s) for s in STATUSES}


__all__ = ["STATUSES", "TermProvenance", "counts", "parse_tag", "term_provenance"]
