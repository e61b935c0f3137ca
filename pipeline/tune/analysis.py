"""Modal tables over gear sweeps with the closed-to-open-loop mode pairing, and sensitivity families."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from pipeline.model.drive import DRIVE_KEYS, IDEAL, Drive
from pipeline.model.frf import closed_loop_frf, make_plant
from pipeline.model.modal import MODE_COLUMNS, Mode, closed_loop_modes, mac, mode_rows, open_loop_modes
from pipeline.model.params import FORWARD_GEARS, BenchParameters, Gains, GearPair, all_forward_pairs
from pipeline.model.requirements import METRICS, requirement_metrics


def pair_modes(closed: list[Mode], opened: list[Mode]) -> dict[int, tuple[int, float]]:
    """Pair closed-loop oscillating modes with open-loop ones by MAC (an optimal one-to-one assignment).

    Returns {closed index: (open index, MAC)} over the oscillating modes (indices into the given lists).

    Parameters
    ----------
    closed, opened : list of Mode
        The closed- and open-loop modes of one pair.
    """
    ci = [i for i, m in enumerate(closed) if m.kind == "oscillating"]
    oi = [i for i, m in enumerate(opened) if m.kind in ("oscillating", "rigid")]
    M = np.array([[mac(closed[c].shape, opened[o].shape) for o in oi] for c in ci])
    M = np.nan_to_num(M)
    rows, cols = linear_sum_assignment(-M)
    return {ci[r]: (oi[c], float(M[r, c])) for r, c in zip(rows, cols, strict=True)}


def default_sweep() -> list[GearPair]:
    """The g2 sweep at g1 = 5th and the g1 sweep at g2 = 5th (Fig. 7-14): 11 distinct pairs.

    Returns
    -------
    list of GearPair
        g2 = 1..6 at g1 = 5, then g1 = 1..6 at g2 = 5.
    """
    pairs = [GearPair("5", g) for g in FORWARD_GEARS] + [GearPair(g, "5") for g in FORWARD_GEARS if g != "5"]
    return pairs


def modal_table(params: BenchParameters, pairs: list[GearPair], gains: Gains, drive: Drive = IDEAL) -> list[dict]:
    """Rows of the open- and closed-loop modes of every pair, closed-loop modes paired to open-loop ones.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    pairs : list of GearPair
        The gear pairs.
    gains : Gains
        The drive PID of the closed loop.
    drive : Drive
        The drive around it (its lags and filters are poles of the closed loop too).

    Returns
    -------
    list of dict
        Rows of :data:`MODAL_COLUMNS` (frequencies [Hz], damping ratio, paired open-loop mode and MAC).
    """
    out: list[dict] = []
    for gp in pairs:
        ol, cl = open_loop_modes(params, gp), closed_loop_modes(params, gp, gains, drive)
        pairing = pair_modes(cl, ol)
        for loop, modes in (("open", ol), ("closed", cl)):
            for i, row in enumerate(mode_rows(modes)):
                r = {"g1": gp.g1, "g2": gp.g2, "loop": loop, **row, "paired_open_mode": "", "mac": float("nan")}
                if loop == "closed" and i in pairing:
                    r["paired_open_mode"] = pairing[i][0] + 1
                    r["mac"] = pairing[i][1]
                out.append(r)
    return out


@dataclass(frozen=True, eq=False)
class Family:
    """Closed-loop FRFs of one parameter varied (Fig. 18-23) with the metrics of every curve."""

    parameter: str
    values: list[str]
    freq: np.ndarray
    curves: dict[str, np.ndarray]     # FRF name -> (n_values, n_freq) complex
    metrics: dict[str, np.ndarray]    # metric -> (n_values,)


#: The families of Fig. 18-23: values that show the effects the paper describes.
FAMILY_VALUES: dict[str, list[float] | list[str]] = {
    "g1": list(FORWARD_GEARS), "g2": list(FORWARD_GEARS),
    "kp": [0.5, 1.5, 3.0, 7.5], "ki": [25.0, 75.0, 150.0, 300.0], "kd": [0.0, 0.75, 7.5, 75.0],
    "tf": [0.001, 0.01, 0.1, 1.0, 100.0],
    "torque_lag_s": [0.0, 0.001, 0.002, 0.003, 0.005],
}


def sensitivity_family(params: BenchParameters, parameter: str, *, base_gears: GearPair | None = None,
                       base_gains: Gains | None = None, freq: np.ndarray | None = None,
                       drive: Drive = IDEAL) -> Family:
    """The RST and DR FRFs and the Table 2 metrics for each value of ``parameter``.

    The RST and DR FRFs and the Table 2 metrics for each value of ``parameter`` (others at the base: 5th/5th and Table
    3 by default).

    Parameters
    ----------
    params : BenchParameters
        The bench.
    parameter : str
        ``g1``, ``g2``, ``kp``, ``ki``, ``kd``, ``tf``, or the drive's ``torque_lag_s``.
    base_gears : GearPair, optional
        The others' gears (default 5th/5th).
    base_gains : Gains, optional
        The others' gains (default Table 3).
    freq : (n_f,) ndarray, optional
        Frequencies [Hz] (default a log grid).
    drive : Drive
        The drive the loop closes through (the others' drive for the ``torque_lag_s`` family).

    Returns
    -------
    Family
        The values, the frequencies [Hz], the curves (n_values, n_f) by name and the metrics by name.
    """
    base_gears = GearPair(5, 5) if base_gears is None else base_gears
    base_gains = Gains() if base_gains is None else base_gains
    f = np.geomspace(0.1, 300.0, 1500) if freq is None else freq
    curves: dict[str, list[np.ndarray]] = {n: [] for n in ("G4_RST", "G6_RST", "G4_DR", "G6_DR")}
    mets: dict[str, list[float]] = {k: [] for k in METRICS}
    labels = []
    for v in FAMILY_VALUES[parameter]:
        gears, gains, d = base_gears, base_gains, drive
        if parameter == "g1":
            gears = GearPair(str(v), base_gears.g2)
        elif parameter == "g2":
            gears = GearPair(base_gears.g1, str(v))
        elif parameter in DRIVE_KEYS:
            d = Drive.from_mapping({**drive.to_mapping(), parameter: float(v)})
        else:
            gains = replace(base_gains, **{parameter: float(v)})
        for resp in ("rst", "dr"):
            frf = closed_loop_frf(params, gears, gains, f, resp, d)
            for i, name in enumerate(frf.outputs):
                curves[name].append(frf.H[i, 0])
        m = requirement_metrics(make_plant(params, gears, d), np.array([[gains.kp, gains.ki, gains.kd, gains.tf]]))
        for k in METRICS:
            mets[k].append(float(m[k][0]))
        labels.append(str(v))
    return Family(parameter, labels, f, {k: np.array(v) for k, v in curves.items()},
                  {k: np.array(v) for k, v in mets.items()})


def parse_gears(text: str | None) -> list[GearPair]:
    """``all`` (36 forward pairs), a comma list of ``g1:g2``, or None (the default sweeps, :func:`default_sweep`).

    Parameters
    ----------
    text : str or None
        ``all``, or comma-separated ``g1:g2`` pairs.

    Returns
    -------
    list of GearPair
    """
    if text is None:
        return default_sweep()
    if text.strip().lower() == "all":
        return list(all_forward_pairs())
    return [GearPair.parse(p.strip()) for p in text.split(",") if p.strip()]


#: Columns of the modal table as ``modal.csv`` holds them.
MODAL_COLUMNS = ["g1", "g2", "loop", *MODE_COLUMNS, "paired_open_mode", "mac"]


#: The families of the paper's Fig. 18-23 (:data:`FAMILY_VALUES` has the drive's torque lag besides).
PAPER_FAMILIES: tuple[str, ...] = ("g1", "g2", "kp", "ki", "kd", "tf")


def sensitivity_tables(params: BenchParameters, drive: Drive = IDEAL, parameters: tuple[str, ...] | None = None
                       ) -> tuple[dict[str, dict[str, Any]], dict[str, np.ndarray], list[Family]]:
    """Every sensitivity family of Fig. 18-23: metrics, curves and the families.

    Every family of :data:`FAMILY_VALUES` (Fig. 18-23): its metrics by parameter (the document), its curves by path
    (``<parameter>/{freq, values, G6_RST, G4_RST, G6_DR, G4_DR}``), and the families.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    drive : Drive
        The drive the loop closes through (its torque lag is a family of its own).
    parameters : tuple of str, optional
        The families (default every one of :data:`FAMILY_VALUES`).

    Returns
    -------
    doc : dict
        Parameter -> its values and each metric's values.
    arrays : dict of str to ndarray
        The curves by path.
    families : list of Family
    """
    doc: dict[str, dict[str, Any]] = {}
    arrays: dict[str, np.ndarray] = {}
    families = []
    for parameter in FAMILY_VALUES if parameters is None else parameters:
        fam = sensitivity_family(params, parameter, drive=drive)
        doc[parameter] = {"values": fam.values, **{k: fam.metrics[k].tolist() for k in METRICS}}
        arrays[f"{parameter}/freq"] = fam.freq
        arrays[f"{parameter}/values"] = np.array([str(v) for v in fam.values], dtype=object)
        arrays.update({f"{parameter}/{name}": c for name, c in fam.curves.items()})
        families.append(fam)
    return doc, arrays, families
