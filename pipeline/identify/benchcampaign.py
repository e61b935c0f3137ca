"""The damping fit of a logged campaign on a described bench (``docs/bench-format.md``).

The FRF files of its chirp tests (:func:`pipeline.signals.frfest.estimate_bench_record`) become fit data on
their valid bins, the model is seen through the logging (the drives' hold of a logged command, the
differences of a speed ingest took from counts) and through the estimator (its bias, measured on each test
simulated without noise and with exact speeds, estimated with the FRF file's own settings), and the bench's
damping coefficients are fitted by :func:`pipeline.identify.fit.fit_damping` through
:class:`~pipeline.model.benchfrf.BenchModel`, as ``benchcal bench identify`` fits its simulated campaigns.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from pipeline.errors import ConfigError
from pipeline.identify.benchid import LOWEST_BIN, BenchProgramme, estimator_biases
from pipeline.identify.campaign import WELCH_CORRELATED_BINS, with_estimator_bias
from pipeline.identify.fit import SENSITIVITY_FLOOR, FitData, FitResult, Objective, fit_damping, start_value
from pipeline.model.bench import Bench
from pipeline.model.benchfrf import BenchModel, Selection, controlled_motor
from pipeline.model.drive import IDEAL
from pipeline.model.params import entry_gains
from pipeline.records import TestRecord
from pipeline.signals.benchchirp import CHIRP_LOOPS, BenchChirp, BenchNoise, chirp_input, speed_channel
from pipeline.signals.chain import MeasurementChain
from pipeline.signals.excitation import LogChirp, find_excitation
from pipeline.signals.frfest import logged_factor
from pipeline.signals.spectral import WelchSettings, band_bins


@dataclass(frozen=True)
class LoggedTest:
    """What the fit takes of one chirp test of a campaign: its entry, its FRFs, their settings and its record."""

    entry: dict[str, Any]
    frfs: Mapping[str, Mapping[str, Any]]
    settings: dict[str, Any]
    record: TestRecord


@dataclass(frozen=True, eq=False)
class BenchCampaignFit:
    """A described bench's campaign fitted.

    Attributes
    ----------
    result : FitResult of BenchModel
        The fit.
    data : list of FitData
        What it fitted: each FRF on its bins, the model seen through the logging and the estimator.
    factors : list of (k,) complex ndarray
        The estimator's bias on each FRF's bins.
    notes : list of str
        What the tool noticed (a test whose estimator is not Welch's, so its bias was not measured; the
        coefficients held because the tests do not see them).
    held : tuple of str
        The damping coefficients held at the description's values before the fit (:func:`screened`).
    """

    result: FitResult[BenchModel]
    data: list[FitData]
    factors: list[np.ndarray]
    notes: list[str]
    held: tuple[str, ...] = ()

    def bootstrap_interval(self) -> None:
        """No bootstrap over a described bench's FRFs yet (:meth:`CampaignFit.bootstrap_interval`'s counterpart)."""
        return None


def selection_of(bench: Bench, entry: Mapping[str, Any]) -> Selection:
    """A test entry's ``gears`` table as the bench's selection: (stage, label) pairs in stage order.

    Parameters
    ----------
    bench : Bench
        The bench.
    entry : mapping
        The test's manifest entry (a stage it does not name is in its default gear).

    Returns
    -------
    Selection
    """
    chosen = {str(k): str(v) for k, v in dict(entry.get("gears", {})).items()}
    sel = bench.selection(chosen)
    return tuple((s.name, s.labels[sel[s.name]]) for s in bench.stages)


def test_of(bench: Bench, entry: Mapping[str, Any]) -> BenchChirp:
    """The chirp test an entry describes: its kind, gears, gains and the log chirp on the swept input.

    Parameters
    ----------
    bench : Bench
        The bench.
    entry : mapping
        A chirp test's manifest entry.

    Returns
    -------
    BenchChirp

    Raises
    ------
    ConfigError
        No log chirp on the kind's swept input.
    """
    kind = str(entry["kind"])
    loop, swept = chirp_input(bench, kind)
    ex = find_excitation(dict(entry), swept, "log_chirp")
    if ex is None:
        msg = f"test {entry['id']!r}: no log_chirp excitation on {swept!r}, which a {kind} sweeps"
        raise ConfigError(msg)
    chirp = LogChirp(float(ex["f0_hz"]), float(ex["f1_hz"]), float(ex["t1_s"]), mean=float(ex.get("mean", 0.0)),
                     amplitude=float(ex.get("amplitude", 1.0)), t_start=float(ex.get("t_start_s", 0.0)))
    return BenchChirp(str(entry["id"]), kind, selection_of(bench, entry), chirp,
                      entry_gains(entry) if loop == "closed" else None)


def fit_data_of(bench: Bench, test_id: str, test: LoggedTest, chain: MeasurementChain) -> list[FitData]:
    """One test's FRFs as fit data: the valid bins of each inside its band, from the :data:`LOWEST_BIN`-th up.

    Parameters
    ----------
    bench : Bench
        The bench.
    test_id : str
        The test.
    test : LoggedTest
        Its entry, FRFs (by name: ``freq``, ``H``, ``coherence``, ``valid``, ``band``, ``input``, ``output``),
        their settings and its record.
    chain : MeasurementChain
        The holds the model is seen through (the campaign's ``logger.json``).

    Returns
    -------
    list of FitData
        Each FRF with a bin left; the model chain includes the differences of a speed from counts.
    """
    t = test_of(bench, test.entry)
    loop, _ = chirp_input(bench, t.kind)
    reach = (2 * int(test.settings["lpm"]["half_width"]) + 1 if test.settings.get("estimator") == "lpm"
             else WELCH_CORRELATED_BINS)                 # the bins a residual is correlated over
    out = []
    for name, x in test.frfs.items():
        freq = np.asarray(x["freq"])
        sel = band_bins(freq, np.asarray(x["valid"]), np.asarray(x["band"])) & (freq >= LOWEST_BIN * freq[1])
        if not sel.any():
            continue
        fr = freq[sel]
        d = FitData(test_id=test_id, name=name, gears=t.gears, gains=t.gains, freq=fr, H=np.asarray(x["H"])[sel],
                    coherence=np.asarray(x["coherence"])[sel], chain=fr, correlated_bins=reach,
                    loop=loop, input=str(x["input"]), output=str(x["output"]))
        out.append(replace(d, chain=logged_factor(chain, test.record, d.input, d.output, fr)))
    return out


def identified_values(bench: Bench, res: FitResult[BenchModel], held: tuple[str, ...] = ()
                      ) -> tuple[dict[str, float], dict[str, str]]:
    """What ``model/identified.toml`` keeps of a described bench's fit, with a comment on each value.

    Each identifiable coefficient fitted, the others at the description's value.

    Parameters
    ----------
    bench : Bench
        The bench.
    res : FitResult of BenchModel
        The fit.
    held : tuple of str
        Coefficients held before the fit (:func:`screened`): kept at the description's value, and said so.

    Returns
    -------
    values : dict of str to float
        Parameter name -> value [SI].
    comments : dict of str to str
        Parameter name -> why it has its value (the 95 % interval, or kept).
    """
    values, comments = {}, {}
    for i, name in enumerate(res.free):
        prior = float(BenchModel(bench).value(name))
        if res.identifiable[i]:
            values[name] = float(res.values[i])
            comments[name] = (f"identified, 95 % interval {res.ci_low[i]:.4g} to {res.ci_high[i]:.4g} "
                              f"(the description's {prior:.4g})")
        else:
            values[name] = prior
            comments[name] = "not identifiable by these tests; the description's value is kept"
    for name in held:
        values[name] = float(BenchModel(bench).value(name))
        comments[name] = "not seen by these tests at the description's values (not fitted); the description's value"
    return values, comments


def _biases(bench: Bench, tests: Mapping[str, LoggedTest], values: Mapping[str, float]
            ) -> tuple[dict[str, dict[str, tuple[np.ndarray, np.ndarray]]], list[str]]:
    """Each Welch test's estimator bias by its FRF files' names (``benchid.estimator_biases``), and notes."""
    out: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    notes = []
    for tid, t in tests.items():
        if "welch" not in t.settings:
            notes.append(f"test {tid!r}: its FRFs are {t.settings.get('estimator')} estimates; the estimator's bias "
                         "is measured for Welch's only, and is not corrected")
            continue
        chirp = test_of(bench, t.entry)
        w = t.record.signals.get(speed_channel(controlled_motor(bench).body))
        noise = BenchNoise(speed_rad_s=float(np.mean(w.values)) if w is not None else 0.0)
        ws = WelchSettings(**t.settings["welch"])
        got = estimator_biases(bench, [chirp], BenchProgramme(fs=t.record.fs, noise=noise), values,
                               {tid: (ws, str(t.settings.get("estimator", "H1")))})[tid]
        # benchid names an FRF OUTPUT/INPUT, the FRF files OUTPUT_INPUT
        out[tid] = {"_".join(k.split("/")): v for k, v in got.items()}
    return out, notes


def fit_bench_campaign(bench: Bench, tests: Mapping[str, LoggedTest], chain: MeasurementChain, *,
                       free: tuple[str, ...] | None = None, n_starts: int = 12, seed: int = 0,
                       progress: Callable[[str, int, int], None] | None = None) -> BenchCampaignFit:
    """Fit a described bench's damping to its campaign's chirp FRFs, the estimator's bias taken out.

    The bias is measured at the description's damping (one pass, as
    :func:`~pipeline.identify.benchid.identify_bench` does), and the fit starts from the description's values.

    Parameters
    ----------
    bench : Bench
        The bench the campaign ran on.
    tests : mapping of str to LoggedTest
        Its chirp tests with their FRFs.
    chain : MeasurementChain
        The holds the model is seen through.
    free : tuple of str, optional
        The coefficients to fit; the others are held at the description's values. Default: every one
        (:attr:`~pipeline.model.bench.Bench.damping_names`) that the tests see at the description's values
        (:func:`screened`; the notes name the others).
    n_starts : int
        The fit's random starts.
    seed : int
        Their seed.
    progress : callable, optional
        Called with (what, done, total).

    Returns
    -------
    BenchCampaignFit

    Raises
    ------
    ConfigError
        A test that is not a chirp of the bench, no FRF with a valid bin, or an unknown coefficient in ``free``.
    """
    damping = bench.damping_names
    screen = free is None
    free = damping if free is None else tuple(free)
    unknown = [n for n in free if n not in damping]
    if unknown or not free:
        msg = (f"--free: {unknown[0]!r} is not a damping coefficient of bench {bench.name!r} ({', '.join(damping)})"
               if unknown else f"bench {bench.name!r}: no damping to identify")
        raise ConfigError(msg)
    for tid, t in tests.items():
        if t.entry.get("kind") not in CHIRP_LOOPS:
            msg = f"test {tid!r}: kind {t.entry.get('kind')!r} defines no FRF to fit"
            raise ConfigError(msg)
    data = [d for tid, t in tests.items() for d in fit_data_of(bench, tid, t, chain)]
    if not data:
        msg = f"bench {bench.name!r}: no FRF has a valid bin to fit"
        raise ConfigError(msg)
    prior = BenchModel(bench)
    if progress:
        progress("estimator bias (simulated tests)", 0, 1)
    biases, notes = _biases(bench, tests, {n: prior.value(n) for n in damping})
    seen, factors = with_estimator_bias([d for d in data if d.test_id in biases], biases)
    seen += [d for d in data if d.test_id not in biases]
    factors += [np.ones(d.freq.size, complex) for d in data if d.test_id not in biases]
    held: tuple[str, ...] = ()
    if screen:
        free, held = screened(seen, prior, free)
        if held:
            notes.append(f"{len(held)} of {len(damping)} damping coefficients held at the description's values: "
                         f"these tests do not see them there (sensitivity below {SENSITIVITY_FLOOR:g} of the "
                         f"largest): {', '.join(held)}")
    starts = (lambda k, n: progress("local fits", k, n)) if progress else None
    result = fit_damping(seen, prior, free, n_starts=n_starts, seed=seed, progress=starts)
    return BenchCampaignFit(result, seen, factors, notes, held)


def screened(data: list[FitData], prior: BenchModel, free: tuple[str, ...]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The coefficients the data see at the prior, and those they do not (the fit's own sensitivity floor).

    A coefficient whose sensitivity (the RMS of its column of the fit's Jacobian, on the log scale) is below
    :data:`~pipeline.identify.fit.SENSITIVITY_FLOOR` of the largest at the description's values is one the fit
    would call unidentifiable; fitted, it wanders along a direction the encoders do not see until each local
    fit runs out of evaluations (the thruster's 22 coefficients: longer than 20 minutes; its 9 seen: 13 s).

    Parameters
    ----------
    data : list of FitData
        The FRFs.
    prior : BenchModel
        The bench at the description's values.
    free : tuple of str
        The candidates.

    Returns
    -------
    seen, held : tuple of str
    """
    theta = np.log([start_value(n, prior, IDEAL) for n in free])     # where the fit starts (zeros at its floor)
    jac = Objective(data, prior, free).jac(theta)
    sens = np.sqrt(np.sum(jac**2, axis=0) / jac.shape[0])
    ok = dict(zip(free, sens > SENSITIVITY_FLOOR * sens.max(), strict=True))
    return tuple(n for n in free if ok[n]), tuple(n for n in free if not ok[n])
