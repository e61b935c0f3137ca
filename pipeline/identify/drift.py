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

#: The two-sided 95 % normal quantile the fit's intervals use.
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
        """From ``fit.h5`` as the store loads it: ``values``, ``ci_low``/``ci_high`` (95 %), ``correlation``."""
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
        """The identified coefficients by name."""
        return {n: float(v) for n, v, s in zip(self.names, self.values, self.log_se, strict=True) if s == s}

    def log_covariance(self, names: list[str]) -> np.ndarray:
        """The covariance of the log estimates of ``names``."""
        idx = [self.names.index(n) for n in names]
        se = self.log_se[idx]
        R = self.correlation[np.ix_(idx, idx)]
        R = np.where(np.isfinite(R), R, 0.0)
        np.fill_diagonal(R, 1.0)
        return np.asarray(R * np.outer(se, se))


def coefficient_drift(ref: IdentifiedSet, cur: IdentifiedSet, threshold: float = DRIFT_THRESHOLD
                      ) -> list[dict[str, Any]]:
    """Per coefficient of both: the reference and current value, change [%], z and whether it is flagged."""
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
    """The joint change over the coefficients both identify: d^2, its degrees of freedom and p-value."""
    from scipy.stats import chi2

    common = [n for n in ref.identified() if n in cur.identified()]
    if not common:
        return {"coefficients": [], "d2": None, "dof": 0, "p_value": None}
    d = np.array([math.log(cur.identified()[n]) - math.log(ref.identified()[n]) for n in common])
    S = ref.log_covariance(common) + cur.log_covariance(common)
    d2 = float(d @ np.linalg.lstsq(S, d, rcond=None)[0])
    return {"coefficients": common, "d2": d2, "dof": len(common), "p_value": float(chi2.sf(d2, len(common)))}


def modal_shift(ref_rows: list[dict[str, Any]], cur_rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The natural frequencies' shift [Hz, %] of the oscillating modes both campaigns list (same pair, loop, mode)."""
    def key(r: Mapping[str, Any]) -> tuple[str, str, str, str]:
        return str(r["g1"]), str(r["g2"]), str(r["loop"]), str(r["mode"])

    base = {key(r): r for r in ref_rows if r.get("kind") == "oscillating"}
    out = []
    for r in cur_rows:
        b = base.get(key(r))
        if r.get("kind") != "oscillating" or b is None or not b.get("f_natural_hz"):
            continue
        f0, f1 = float(b["f_natural_hz"]), float(r["f_natural_hz"])
        out.append({"gears": f"{r['g1']}:{r['g2']}", "loop": r["loop"], "mode": int(r["mode"]), "f_reference_hz": f0,
                    "f_hz": f1, "shift_hz": f1 - f0, "shift_pct": 100.0 * (f1 / f0 - 1.0)})
    return out
