"""A described bench's synthetic campaign (``docs/bench-format.md``): its chirp tests as a logger writes them.

Each chirp test of a :class:`~pipeline.identify.benchid.BenchProgramme` is simulated on the bench's state space
(:func:`pipeline.signals.benchchirp.simulate_angles`) and logged as a DAQ would: one topic ``/daq`` of blocks,
with the swept command and every encoder's counter.  The manifest names the bench (``campaign.bench_model``),
maps each encoder to the speed of its body (``w_BODY``, counts with the encoder's lines) and the command to its
input (a motor's torque input [N m] or ``w_ref`` [rpm]), and gives each test its gears as a ``gears`` table of
the bench's stages.  Ingest, the FRF stage and the fit read such a campaign as they read any other.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline import __version__
from pipeline.identify.benchid import BenchProgramme
from pipeline.model.bench import Bench
from pipeline.records import RawTest, Topic
from pipeline.signals.benchchirp import (
    CHIRP_LOOPS,
    HOLD_OVERSAMPLING,
    BenchChirp,
    chirp_input,
    simulate_angles,
    speed_channel,
)

#: The DAQ's topic and its block length [samples].
DAQ_TOPIC = "/daq"
BLOCK_SIZE = 1000
#: rpm per rad/s: the speed reference is logged as drives show it.
RPM_PER_RAD_S = 60.0 / (2.0 * np.pi)


def channel_map(bench: Bench) -> dict[str, dict[str, Any]]:
    """The manifest's channel map of a described bench's DAQ: each encoder, each motor's torque command, w_ref.

    Parameters
    ----------
    bench : Bench
        The bench.

    Returns
    -------
    dict of str to dict
        Channel name -> its ``topic``, ``field``, ``unit`` and (encoders) ``ppr`` with ``quadrature`` or
        ``interpolation``; commands are marked ``command = true``.
    """
    out: dict[str, dict[str, Any]] = {}
    for s in bench.sensors:
        if s.kind != "encoder":
            continue
        lines: dict[str, Any] = ({"interpolation": s.interpolation} if s.interpolation else
                                 {"quadrature": s.quadrature})
        out[speed_channel(s.on)] = {"topic": DAQ_TOPIC, "field": f"{s.name}_counts", "unit": "counts",
                                    "ppr": s.ppr, **lines}
    for m in bench.motors:
        out[m.input] = {"topic": DAQ_TOPIC, "field": f"{m.input}_set_nm", "unit": "N*m", "command": True}
    out["w_ref"] = {"topic": DAQ_TOPIC, "field": "w_ref_rpm", "unit": "rpm", "command": True}
    return out


def test_entry(bench: Bench, test: BenchChirp, programme: BenchProgramme) -> dict[str, Any]:
    """The manifest entry of one chirp test: its kind, gears, gains, the chirp it sweeps and the noise.

    Parameters
    ----------
    bench : Bench
        The bench.
    test : BenchChirp
        The test.
    programme : BenchProgramme
        The campaign's programme (its rate and noise are noted).

    Returns
    -------
    dict
        ``id``, ``kind``, ``gears`` (stage -> label), ``duration_s``, ``gains`` (closed loop), ``excitation``.
    """
    _, swept = chirp_input(bench, test.kind)
    c = test.chirp
    entry: dict[str, Any] = {
        "id": test.test_id, "kind": test.kind, "gears": dict(test.gears), "duration_s": c.t_start + c.t1,
        "notes": f"{test.kind}: a log chirp on {swept} from {c.f0:g} to {c.f1:g} Hz, "
                 f"{'open' if CHIRP_LOOPS[test.kind] == 'open' else 'closed'} loop, the bench at "
                 f"{programme.noise.speed_rad_s:g} rad/s",
        "excitation": [{"signal": swept, "type": "log_chirp", "f0_hz": c.f0, "f1_hz": c.f1, "t1_s": c.t1,
                        "t_start_s": c.t_start, "mean": c.mean, "amplitude": c.amplitude}],
    }
    if test.gains is not None:
        g = test.gains
        entry["gains"] = {"kp": g.kp, "ki": g.ki, "kd": g.kd, "tf": g.tf}
    return entry


def log_chirp(bench: Bench, test: BenchChirp, programme: BenchProgramme, rng: np.random.Generator,
              values: dict[str, Any] | None = None) -> RawTest:
    """One chirp test simulated on the bench and logged by the DAQ: the swept command and the counters.

    Parameters
    ----------
    bench : Bench
        The bench.
    test : BenchChirp
        The test.
    programme : BenchProgramme
        Its rate (``fs``) and the bench's noise and speed.
    rng : numpy.random.Generator
        The process noise's and the counters' zero angles' draws.
    values : dict, optional
        Parameter values that replace the description's (the campaign's truth).

    Returns
    -------
    RawTest
        Its entry and the ``/daq`` topic: ``<encoder>_counts`` (int64), the swept command in N m or rpm.
    """
    fs = programme.fs
    u, angles, encoders = simulate_angles(bench, test, fs, rng, values, programme.noise)
    _, swept = chirp_input(bench, test.kind)
    cols: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    for name, theta in angles.items():
        cols[f"{name}_counts"] = encoders[name].counts(theta)
        units[f"{name}_counts"] = "counts"
    field, unit = ("w_ref_rpm", "rpm") if swept == "w_ref" else (f"{swept}_set_nm", "N*m")
    cols[field] = u * (RPM_PER_RAD_S if swept == "w_ref" else 1.0)
    units[field] = unit
    dt_ns = round(1e9 / fs)
    t_ns = np.arange(u.size, dtype=np.int64) * dt_ns
    topic = Topic(DAQ_TOPIC, "benchcal.DaqBlock", "block", cols, units, t_ns, t_ns, dt_ns=dt_ns, block_size=BLOCK_SIZE)
    return RawTest(entry=test_entry(bench, test, programme), topics=(topic,), simulation=None)


def campaign_manifest(name: str, bench: Bench, programme: BenchProgramme, seed: int, fmt: str, encoding: str,
                      topics: dict[str, dict[str, Any]], entries: list[dict[str, Any]],
                      values: dict[str, Any] | None = None) -> dict[str, Any]:
    """The manifest of a described bench's synthetic campaign.

    Parameters
    ----------
    name : str
        The campaign's name.
    bench : Bench
        The bench (``campaign.bench_model`` names it).
    programme : BenchProgramme
        The tests' rate, noise and speed.
    seed : int
        The seed the campaign was drawn with.
    fmt, encoding : str
        The log format and (MCAP) message encoding.
    topics : dict
        The ``[topics]`` table (where each topic keeps its times).
    entries : list of dict
        The test entries, each with its ``file``.
    values : dict, optional
        The truth where it differs from the description (noted in ``campaign.truth``).

    Returns
    -------
    dict
    """
    noise = programme.noise
    return {
        "campaign": {
            "name": name, "bench_model": bench.name,
            "description": f"Synthetic campaign of the described bench {bench.name!r}: its chirp programme "
                           "simulated on the bench's state space and logged by a DAQ with the bench's encoders",
            "generator": f"benchcal {__version__}", "seed": seed,
            "process_noise": {"broadband_nm": noise.torque_nm, "speed_rad_s": noise.speed_rad_s},
            **({"truth": dict(values)} if values else {}),
        },
        "logger": {"format": fmt, "encoding": encoding if fmt == "mcap" else "", "daq_rate_hz": float(programme.fs),
                   "input_hold_hz": float(programme.fs * HOLD_OVERSAMPLING), "block_size": BLOCK_SIZE},
        "topics": topics,
        "channels": channel_map(bench),
        "tests": entries,
    }
