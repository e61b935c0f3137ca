"""Another bench, another logger: harsh campaigns written by a generator that shares no code with benchcal's (#37).

``benchcal synth`` and the fit share their assumptions: the same simulator, the same sensor models, the same
noise.  This generator writes what another lab's bench would log, from the paper's equations alone:

- the bench: Eq. 1 as printed, its matrices read off the accelerations
  (:func:`tests.test_statespace.eq1_accelerations`, written out term by term); the drive: Eq. 6's PID as an
  integrator and a filtered derivative of the speed error, assembled here; the torque meters: first-order
  lags as states of the same linear system; all discretised by scipy's ``cont2discrete`` (inputs held over
  each sample) and run by ``dlsim``, from the steady state solved here;
- its noise: each motor's cogging ripple at orders 2, 6 and 12 of its revolution and a broadband part
  (white noise through a moving average, not a Butterworth filter), the meters' white noise, 0.02 N m
  resolution;
- its logger: one HDF5 file per test, a group ``/bench`` with a time dataset in seconds that starts at
  12.5 s and carries 1 us of jitter, encoder counts of 4096-line encoders (x4) on both motors and a
  18000-line one on the differential, the speed reference as an analogue copy in rpm, torques in N m;
  optionally a T2 meter of 150 N m full scale, which the open-loop chirp drives into its limit.

The manifest is benchcal's own format (``docs/raw-format.md``): the channel map is what a user writes to
read these files.  ``python -m studies.independent_bench --campaigns 12`` runs the coverage of
:mod:`studies.coverage` over such campaigns; ``tests/test_independent_bench.py`` keeps three.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import scipy.signal
import tomli_w

from pipeline.model.params import DAMPING_KEYS, TABLE1, TABLE3, BenchParameters, Gains, GearPair, stage_values

FS = 10_000.0
CPR = {"w1": 16_384, "w3": 72_000, "w6": 16_384}     # counts per revolution (4096 and 18000 lines, x4)
METERS = {"T1": (2000.0, 0.03), "T6": (800.0, 0.06)}      # bandwidth [Hz], white noise [N m rms]
RESOLUTION = 0.02                                          # [N m]
T0 = 12.5                                                  # the logger's clock at the first sample [s]


def _eq1(p: BenchParameters, gears: GearPair, q: np.ndarray, qd: np.ndarray, T1: float, T6: float) -> np.ndarray:
    from tests.test_statespace import eq1_accelerations

    return eq1_accelerations(p, gears, q, qd, T1, T6)


def bench_matrices(p: BenchParameters, gears: GearPair) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of Eq. 1 with states [theta1..6, omega1..6] and inputs [T1, T6], probed from the accelerations."""
    A = np.zeros((12, 12))
    A[:6, 6:] = np.eye(6)
    for j in range(12):
        e = np.zeros(12)
        e[j] = 1.0
        A[6:, j] = _eq1(p, gears, e[:6], e[6:], 0.0, 0.0)
    B = np.zeros((12, 2))
    B[6:, 0] = _eq1(p, gears, np.zeros(6), np.zeros(6), 1.0, 0.0)
    B[6:, 1] = _eq1(p, gears, np.zeros(6), np.zeros(6), 0.0, 1.0)
    return A, B


def steady(p: BenchParameters, gears: GearPair, T1: float, omega6: float) -> tuple[np.ndarray, float]:
    """The bench turning rigidly at M2 speed ``omega6`` against ``T1``: its state at t = 0 and M2's torque.

    The speeds are the rigid shape (the gears' ratios) times omega6; the angles' static twist and T6 make
    every acceleration zero (theta6 = 0 at t = 0).
    """
    sv = stage_values(p, gears)
    speeds = omega6 * np.array([sv.tau1 / sv.tau2] * 2 + [1.0 / sv.tau2] * 3 + [1.0])
    M = np.zeros((6, 6))
    for j in range(5):
        e = np.zeros(6)
        e[j] = 1.0
        M[:, j] = _eq1(p, gears, e, np.zeros(6), 0.0, 0.0)
    M[:, 5] = _eq1(p, gears, np.zeros(6), np.zeros(6), 0.0, 1.0)
    rhs = -_eq1(p, gears, np.zeros(6), speeds, T1, 0.0)
    sol = np.linalg.solve(M, rhs)
    return np.concatenate([sol[:5], [0.0], speeds]), float(sol[5])


@dataclass(frozen=True)
class Loop:
    """A discretised test: x[k+1] = Ad x[k] + Bd u[k]; the meters' states are ``meters`` (T1's, T6's)."""

    Ad: np.ndarray
    Bd: np.ndarray
    meters: tuple[int, int]
    x0: np.ndarray


def _discrete(A: np.ndarray, B: np.ndarray, x0: np.ndarray, meters: tuple[int, int]) -> Loop:
    Ad, Bd, *_ = scipy.signal.cont2discrete((A, B, np.eye(A.shape[0]), np.zeros((A.shape[0], B.shape[1]))),
                                            1.0 / FS, method="zoh")
    return Loop(Ad, Bd, meters, x0)


def open_loop(p: BenchParameters, gears: GearPair, T1: float, omega6: float) -> tuple[Loop, float]:
    """The open-loop test, inputs [T1, T6, d1, d6], the two meters (of T1 and T6 only) as states 12 and 13."""
    A, B = bench_matrices(p, gears)
    x, T6 = steady(p, gears, T1, omega6)
    a1, a6 = (2 * math.pi * METERS[k][0] for k in ("T1", "T6"))
    Am = np.zeros((14, 14))
    Am[:12, :12] = A
    Am[12, 12], Am[13, 13] = -a1, -a6
    Bm = np.zeros((14, 4))
    Bm[:12, :2] = B
    Bm[:12, 2:] = B
    Bm[12, 0], Bm[13, 1] = a1, a6
    return _discrete(Am, Bm, np.concatenate([x, [T1, T6]]), (12, 13)), T6


def closed_loop(p: BenchParameters, gears: GearPair, g: Gains, T1: float, omega6: float) -> Loop:
    """The closed-loop test, inputs [T1, omega_ref, d1, d6]; states [bench, integral, filter, meters].

    T6 = Kp e + Ki s + (Kd/tF)(e - z), with e = omega_ref - omega6, s' = e and tF z' = e - z: Eq. 6 (its
    derivative Kd s/(1 + s tF) on the speed error).
    """
    A, B = bench_matrices(p, gears)
    x, T6 = steady(p, gears, T1, omega6)
    b1, b6 = B[:, 0], B[:, 1]
    n = 16
    F = np.zeros(n)                     # T6 = F x_c + G omega_ref
    F[11] = -(g.kp + g.kd / g.tf)
    F[12], F[13] = g.ki, -g.kd / g.tf
    G = g.kp + g.kd / g.tf
    Ac = np.zeros((n, n))
    Bc = np.zeros((n, 4))
    Ac[:12, :12] = A
    Ac[:12] += np.outer(b6, F)
    Bc[:12, 0], Bc[:12, 1], Bc[:12, 2], Bc[:12, 3] = b1, b6 * G, b1, b6
    Ac[12, 11], Bc[12, 1] = -1.0, 1.0
    Ac[13, 11], Ac[13, 13], Bc[13, 1] = -1.0 / g.tf, -1.0 / g.tf, 1.0 / g.tf
    a1, a6 = (2 * math.pi * METERS[k][0] for k in ("T1", "T6"))
    Ac[14, 14], Bc[14, 0] = -a1, a1
    Ac[15] += a6 * F
    Ac[15, 15] -= a6
    Bc[15, 1] = a6 * G
    x0 = np.concatenate([x, [T6 / g.ki, 0.0, T1, T6]])
    return _discrete(Ac, Bc, x0, (14, 15))


def ripple(t: np.ndarray, speed: float, level: float, rng: np.random.Generator) -> np.ndarray:
    """A motor's unmeasured torque [N m]: cogging at orders 2, 6 and 12 and a broadband part, ``level`` rms each."""
    orders = np.array([2.0, 6.0, 12.0])
    amp = level * math.sqrt(2.0 / orders.size)
    cog = amp * np.sin(np.outer(t, orders * abs(speed)) + rng.uniform(0, 2 * math.pi, orders.size)).sum(axis=1)
    white = np.convolve(rng.standard_normal(t.size + 9), np.ones(10) / math.sqrt(10.0), mode="valid")
    return cog + 0.5 * level * white[: t.size]


@dataclass(frozen=True)
class Campaign:
    """One campaign of this generator: its truth, pairs, noise and ripple levels, and whether T2 saturates."""

    seed: int
    truth: BenchParameters
    open_pair: GearPair
    closed_pair: GearPair
    noise_scale: float
    ripple_nm: float
    duration_s: float = 20.0
    t6_full_scale: float | None = None


def draw(seed: int, duration_s: float = 20.0) -> Campaign:
    """The campaign of ``seed``: Table 1's damping scaled by 0.3-3 (log-uniform), two pairs, noise 1-3x, ripple."""
    rng = np.random.default_rng(10_000 + seed)
    f = np.exp(rng.uniform(math.log(0.3), math.log(3.0), len(DAMPING_KEYS)))
    truth = TABLE1.with_values(**{k: getattr(TABLE1, k) * x for k, x in zip(DAMPING_KEYS, f, strict=True)})
    pairs = [GearPair(int(a), int(b)) for a, b in rng.integers(2, 7, size=(2, 2))]
    return Campaign(seed, truth, pairs[0], pairs[1], float(rng.uniform(1.0, 3.0)), float(rng.uniform(0.0, 0.5)),
                    duration_s)


def _chirp(t: np.ndarray, f0: float, f1: float, duration: float) -> np.ndarray:
    return np.asarray(scipy.signal.chirp(t, f0, duration, f1, method="logarithmic", phi=-90))


def _test(c: Campaign, kind: str, rng: np.random.Generator) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """One test's logged columns and its manifest entry."""
    n = round(c.duration_s * FS)
    t = np.arange(n) / FS
    omega6, T1 = 20.0, 100.0
    if kind == "ol_chirp":
        pair, (f0, f1, amp) = c.open_pair, (1.0, 200.0, 60.0)
        loop, T6 = open_loop(c.truth, pair, T1, omega6)
        drive = T6 + amp * _chirp(t, f0, f1, c.duration_s)
        u = np.column_stack([np.full(n, T1), drive, np.zeros(n), np.zeros(n)])
        excitation = [{"signal": "T1", "type": "constant", "value": T1},
                      {"signal": "T6", "type": "log_chirp", "f0_hz": f0, "f1_hz": f1, "t1_s": c.duration_s,
                       "t_start_s": 0.0, "mean": T6, "amplitude": amp}]
    else:
        pair = c.closed_pair
        loop = closed_loop(c.truth, pair, TABLE3, T1, omega6)
        f0, f1, amp = (0.3, 80.0, 1.5) if kind == "rst_chirp" else (0.3, 80.0, 20.0)
        sweep = amp * _chirp(t, f0, f1, c.duration_s)
        w_ref = omega6 + (sweep if kind == "rst_chirp" else np.zeros(n))
        t1 = T1 + (sweep if kind == "dr_chirp" else np.zeros(n))
        u = np.column_stack([t1, w_ref, np.zeros(n), np.zeros(n)])
        chirped: dict[str, object] = {
            "signal": "w_ref" if kind == "rst_chirp" else "T1", "type": "log_chirp", "f0_hz": f0, "f1_hz": f1,
            "t1_s": c.duration_s, "t_start_s": 0.0, "mean": omega6 if kind == "rst_chirp" else T1, "amplitude": amp}
        excitation = [chirped, {"signal": "T1", "type": "constant", "value": T1} if kind == "rst_chirp"
                      else {"signal": "w_ref", "type": "constant", "value": omega6}]
    sv = stage_values(c.truth, pair)
    u[:, 2] = ripple(t, omega6 * sv.tau1 / sv.tau2, c.ripple_nm, rng)     # unmeasured: the meters do not see them
    u[:, 3] = ripple(t, omega6, c.ripple_nm, rng)
    _, _, x = scipy.signal.dlsim((loop.Ad, loop.Bd, np.eye(loop.Ad.shape[0]), np.zeros(loop.Bd.shape), 1.0 / FS),
                                 u, x0=loop.x0)
    cols: dict[str, np.ndarray] = {"time_s": T0 + t + rng.normal(0.0, 1e-6, n)}
    for name, i in zip(("T1", "T6"), loop.meters, strict=True):
        y = x[:, i] + METERS[name][1] * c.noise_scale * rng.standard_normal(n)
        y = np.round(y / RESOLUTION) * RESOLUTION
        if name == "T6" and c.t6_full_scale is not None:
            y = np.clip(y, -c.t6_full_scale, c.t6_full_scale - RESOLUTION)
        cols[f"torque_{name[1]}_nm"] = y
    for name, dof in (("w1", 0), ("w3", 2), ("w6", 5)):
        cpr = round(CPR[name] / c.noise_scale / 4) * 4
        cols[f"enc_{name[1]}"] = np.floor((x[:, dof] - x[0, dof]) * cpr / (2 * math.pi)).astype(np.int64)
    if kind != "ol_chirp":
        cols["speed_ref_rpm"] = u[:, 1] * 60.0 / (2 * math.pi)
    entry = {"id": kind, "kind": kind, "g1": str(pair.g1), "g2": str(pair.g2), "duration_s": c.duration_s,
             "file": f"{kind}.h5", "excitation": excitation}
    if kind != "ol_chirp":
        entry["gains"] = {"kp": TABLE3.kp, "ki": TABLE3.ki, "kd": TABLE3.kd, "tf": TABLE3.tf}
    return cols, entry


def write_campaign(c: Campaign, folder: Path) -> Path:
    """Write the campaign's logs, ``campaign.toml`` (benchcal's format) and ``bench.toml`` (Table 1, not the truth)."""
    from pipeline.io.config import params_to_toml

    folder.mkdir(parents=True)
    rng = np.random.default_rng(c.seed)
    entries = []
    for kind in ("ol_chirp", "rst_chirp", "dr_chirp"):
        cols, entry = _test(c, kind, rng)
        with h5py.File(folder / entry["file"], "w") as f:
            for k, v in cols.items():
                f.create_dataset(f"bench/{k}", data=v)
        entries.append(entry)
    scale = {name: round(CPR[name] / c.noise_scale / 4) for name in CPR}
    channels: dict[str, dict[str, Any]] = {
        "T1": {"topic": "/bench", "field": "torque_1_nm", "unit": "N*m", "bandwidth_hz": METERS["T1"][0]},
        "T6": {"topic": "/bench", "field": "torque_6_nm", "unit": "N*m", "bandwidth_hz": METERS["T6"][0]},
        "w_ref": {"topic": "/bench", "field": "speed_ref_rpm", "unit": "rpm", "command": True},
        **{name: {"topic": "/bench", "field": f"enc_{name[1]}", "unit": "counts", "ppr": scale[name],
                  "quadrature": 4} for name in CPR},
    }
    if c.t6_full_scale is not None:
        channels["T6"] |= {"range": [-c.t6_full_scale, c.t6_full_scale], "resolution": RESOLUTION}
    manifest = {"format": "benchcal-campaign", "version": 1,
                "campaign": {"name": folder.name, "description": "studies.independent_bench", "seed": c.seed,
                             "bench_params": "bench.toml"},
                "logger": {"format": "hdf5", "daq_rate_hz": FS, "input_hold_hz": FS},
                "topics": {"/bench": {"layout": "columns", "time": "time_s", "time_unit": "s"}},
                "channels": channels, "tests": entries}
    (folder / "campaign.toml").write_text(tomli_w.dumps(manifest))
    (folder / "bench.toml").write_text(params_to_toml(TABLE1))
    return folder


def run_campaign(c: Campaign, root: Path, n_starts: int = 12) -> tuple[list[dict], dict[str, str]]:
    """Write, ingest, estimate and fit one campaign: a row per identifiable coefficient, and the failed tests."""
    from pipeline.io.campaign import CampaignStore
    from pipeline.signals.frfest import FrfSettings
    from pipeline.stages import fit, frf, ingest

    raw = write_campaign(c, root / "raw" / f"i{c.seed}")
    ingested = ingest.run(CampaignStore.at(raw, root / "processed"))
    store = CampaignStore.of_processed(root / "processed" / f"i{c.seed}", None)
    if not ingested.written:
        return [], dict(ingested.failed)
    frf.run(store, frf.FrfStageSettings(FrfSettings(), None))
    res = fit.run(store, fit.FitSettings(n_starts=n_starts)).value.result
    rows = []
    for i, k in enumerate(res.free):
        if res.identifiable[i]:
            true = float(getattr(c.truth, k))
            rows.append({"seed": c.seed, "parameter": k, "truth": true, "value": float(res.values[i]),
                         "ci_low": float(res.ci_low[i]), "ci_high": float(res.ci_high[i]),
                         "covered": bool(res.ci_low[i] <= true <= res.ci_high[i]),
                         "precise": bool(res.precise[i]), "z": float(np.log(res.values[i] / true) / res.log_sigma[i]),
                         "noise_class": min(3, max(1, round(c.noise_scale))), "ripple_nm": c.ripple_nm})
    return rows, dict(ingested.failed)


def main(argv: list[str] | None = None) -> int:
    """The coverage over ``--campaigns`` of this generator's campaigns (progress on stderr)."""
    from studies.coverage import tables

    ap = argparse.ArgumentParser(prog="python -m studies.independent_bench", description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--campaigns", type=int, default=12)
    ap.add_argument("--duration", type=float, default=20.0)
    a = ap.parse_args(argv)
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="benchcal-independent-") as tmp:
        for seed in range(1, a.campaigns + 1):
            got, failed = run_campaign(draw(seed, a.duration), Path(tmp))
            rows += got
            print(f"campaign {seed}: {sum(r['covered'] for r in got)} of {len(got)} cover"
                  + (f"; failed: {failed}" if failed else ""), file=sys.stderr)
    print(tables(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
