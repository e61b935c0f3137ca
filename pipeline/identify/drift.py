"""Drift of the identified bench between campaigns: each coefficient's change against its combined uncertainty.

The fit reports each identified coefficient's 95 % interval on the log scale and the correlation of the
log estimates.  Two campaigns are independent experiments, so the covariance of the difference of their
log estimates is the sum of their covariances: for one coefficient the standard error of the difference
is sqrt(se_ref^2 + se^2) and its significance z = (ln p - ln p_ref) / that; jointly over the coefficients
both identified, d^2 = D^T (S_ref + S)^-1 D is chi-square with as many degrees of freedom, where the
correlation *within* each campaign enters through its S.  A coefficient one of the two campaigns did not
identify has no interval and is not judged.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.model.modal import mac, row_shape

#: The two-sided 95 % normal quantile the fit's intervals use (:data:`pipeline.identify.fit.Z95`, repeated here
#: so that the index does not import the fit's scipy).
Z95 = 1.959963984540054
#: The default significance beyond which a change is flagged (|z| > 3: about 0.3 % false alarms per coefficient).
DRIFT_THRESHOLD = 3.0


@dataclass(frozen=True, eq=False)
class IdentifiedSet:
    """A campaign's identified coefficients: values, log standard errors (NaN: not identified), correlation."""

    names: tuple[str, ...]
    values: np.ndarray
    log_se: np.ndarray
    correlation: np.ndarray

    @classmethod
    def from_fit(cls, arrays: Mapping[str, Any], attrs: Mapping[str, Any]) -> IdentifiedSet:
        """From ``fit.h5`` as the store loads it: ``values``, ``ci_low``/``ci_high`` (95 %), ``correlation``.

        Parameters
        ----------
        arrays, attrs : mapping
            The fit file's datasets and attributes.

        Returns
        -------
        IdentifiedSet
        """
        names = tuple(n.strip() for n in str(attrs["free"]).split(",") if n.strip())
        values = np.asarray(arrays["values"], dtype=float)
        lo, hi = np.asarray(arrays["ci_low"], dtype=float), np.asarray(arrays["ci_high"], dtype=float)
        ok = np.isfinite(lo) & np.isfinite(hi) & (lo > 0) & (hi > 0)
        if "identifiable" in arrays:
            ok &= np.asarray(arrays["identifiable"], dtype=bool)
        se = np.full(values.size, np.nan)
        se[ok] = (np.log(hi[ok]) - np.log(lo[ok])) / (2.0 * Z95)
        corr = np.asarray(arrays.get("correlation", np.eye(values.size)), dtype=float)
        return cls(names, values, se, corr)

    def identified(self) -> dict[str, float]:
        """The identified coefficients by name.

        Returns
        -------
        dict of str to float
            Name -> value (SI).
        """
        return {n: float(v) for n, v, s in zip(self.names, self.values, self.log_se, strict=True) if s == s}

    def log_covariance(self, names: list[str]) -> np.ndarray:
        """The covariance of the log estimates of ``names``.

        Parameters
        ----------
        names : list of str
            Coefficients of this set.

        Returns
        -------
        (len(names), len(names)) ndarray
        """
        idx = [self.names.index(n) for n in names]
        se = self.log_se[idx]
        R = self.correlation[np.ix_(idx, idx)]
        R = np.where(np.isfinite(R), R, 0.0)
        np.fill_diagonal(R, 1.0)
        return np.asarray(R * np.outer(se, se))


def coefficient_drift(ref: IdentifiedSet, cur: IdentifiedSet, threshold: float = DRIFT_THRESHOLD
                      ) -> list[dict[str, Any]]:
    """Per coefficient of both: the reference and current value, change [%], z and whether it is flagged.

    Parameters
    ----------
    ref, cur : IdentifiedSet
        The reference campaign's coefficients and another's.
    threshold : float
        |z| beyond which a change is flagged.

    Returns
    -------
    list of dict
    """
    rows = []
    for name in ref.names:
        if name not in cur.names:
            continue
        i, j = ref.names.index(name), cur.names.index(name)
        v0, v1, s0, s1 = float(ref.values[i]), float(cur.values[j]), float(ref.log_se[i]), float(cur.log_se[j])
        row: dict[str, Any] = {"coefficient": name, "reference": v0, "value": v1,
                               "change_pct": 100.0 * (v1 / v0 - 1.0) if v0 > 0 else math.nan,
                               "z": None, "flagged": False, "note": ""}
        if s0 == s0 and s1 == s1 and v0 > 0 and v1 > 0:
            row["z"] = (math.log(v1) - math.log(v0)) / math.hypot(s0, s1)
            row["flagged"] = abs(row["z"]) > threshold
        else:
            row["note"] = "not identified in " + " and ".join(
                w for w, s in (("the reference", s0), ("this campaign", s1)) if s != s)
        rows.append(row)
    return rows


def joint_drift(ref: IdentifiedSet, cur: IdentifiedSet) -> dict[str, Any]:
    """The joint change over the coefficients both identify: d^2, its degrees of freedom and p-value.

    Parameters
    ----------
    ref, cur : IdentifiedSet
        The reference campaign's coefficients and another's.

    Returns
    -------
    dict
        ``coefficients``, ``d2``, ``dof``, ``p_value``.
    """
    from scipy.special import gammaincc  # chi2.sf(x, k) = Q(k/2, x/2), without importing scipy.stats

    common = [n for n in ref.identified() if n in cur.identified()]
    if not common:
        return {"coefficients": [], "d2": None, "dof": 0, "p_value": None}
    d = np.array([math.log(cur.identified()[n]) - math.log(ref.identified()[n]) for n in common])
    S = ref.log_covariance(common) + cur.log_covariance(common)
    d2 = float(d @ np.linalg.lstsq(S, d, rcond=None)[0])
    p_value = float(gammaincc(len(common) / 2.0, d2 / 2.0))
    return {"coefficients": common, "d2": d2, "dof": len(common), "p_value": p_value}


def _shape(r: Mapping[str, Any]) -> np.ndarray | None:
    """A row's mode shape where it is whole (finite, not zero), else None (the row pairs by its index)."""
    try:
        shape = row_shape(r)
    except (KeyError, TypeError, ValueError):
        return None
    return shape if np.all(np.isfinite(shape)) and np.any(shape != 0) else None


#: A mode is paired with the reference's mode of the same pair and loop whose shape is closest, if its MAC is
#: at least this (a change of damping can renumber the modes, so their index does not pair them).
MAC_MIN = 0.8


def modal_shift(ref_rows: list[dict[str, Any]], cur_rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The natural frequencies' shift [Hz, %] of the oscillating modes, paired by shape (MAC) per pair and loop.

    Rows without mode shapes pair by mode index instead.

    Parameters
    ----------
    ref_rows, cur_rows : list of dict
        The modal tables (:data:`pipeline.tune.analysis.MODAL_COLUMNS`) of the reference and another campaign.

    Returns
    -------
    list of dict
        Per paired mode: gears, loop, mode, MAC, both frequencies [Hz], the shift [Hz] and [%].
    """
    def group(r: Mapping[str, Any]) -> tuple[str, str, str]:
        return str(r["g1"]), str(r["g2"]), str(r["loop"])

    base: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in ref_rows:
        if r.get("kind") == "oscillating" and r.get("f_natural_hz"):
            base.setdefault(group(r), []).append(r)
    out = []
    for r in cur_rows:
        cands = base.get(group(r), [])
        if r.get("kind") != "oscillating" or not cands:
            continue
        shape = _shape(r)
        if shape is not None and all(_shape(c) is not None for c in cands):
            macs = [mac(shape, _shape(c)) for c in cands]  # type: ignore[arg-type]
            k = int(np.argmax(macs))
            if macs[k] < MAC_MIN:
                continue
            b, score = cands[k], macs[k]
        else:
            same = [c for c in cands if str(c["mode"]) == str(r["mode"])]
            if not same:
                continue
            b, score = same[0], math.nan
        f0, f1 = float(b["f_natural_hz"]), float(r["f_natural_hz"])
        out.append({"gears": f"{r['g1']}:{r['g2']}", "loop": r["loop"], "mode": int(r["mode"]),
                    "reference_mode": int(b["mode"]), "mac": score, "f_reference_hz": f0, "f_hz": f1,
                    "shift_hz": f1 - f0, "shift_pct": 100.0 * (f1 / f0 - 1.0)})
    return out


def drift_rows(summaries: list[Any], reference: Any, threshold: float
               ) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[dict[str, Any]]]:
    """Per campaign against the reference: the coefficients' drift, the joint test, and the modal shifts.

    ``summaries`` and ``reference`` are the index's campaign summaries (``name``, ``identified``: an
    :class:`IdentifiedSet` or None, ``modal``: the modal table's rows).

    Parameters
    ----------
    summaries : list
        Every campaign's summary.
    reference : object
        The reference campaign's summary.
    threshold : float
        |z| beyond which a change is flagged.

    Returns
    -------
    drift, joint, modal : list of dict
        The rows of :func:`coefficient_drift`, :func:`joint_drift` and :func:`modal_shift`, each with its campaign.
    """
    coeff, joint, modal = [], [], []
    for s in summaries:
        if s is reference or s.identified is None or reference.identified is None:
            continue
        for r in coefficient_drift(reference.identified, s.identified, threshold):
            coeff.append({"campaign": s.name, **r, "passed": not r["flagged"]})
        j = joint_drift(reference.identified, s.identified)
        joint.append({"campaign": s.name, "coefficients": len(j["coefficients"]), "d2": j["d2"],
                      "p_value": j["p_value"]})
        modal += [{"campaign": s.name, **m} for m in modal_shift(reference.modal, s.modal)]
    return coeff, joint, modal
