"""The damping fit's acceptance (#5) on synthetic campaigns whose damping is not Table 1's.

Each coefficient of Table 1's damping is scaled by a factor drawn from U(0.3, 3) with a fixed seed; the
campaign is simulated with it (the seed also drives the sensor noise), ingested, estimated (Welch, the
defaults) and fitted.  Every coefficient flagged identifiable must come out within 10 % with a 95 %
interval that covers the truth; every one flagged unidentifiable must be one the data cannot see: put at
its true value, with the others at the optimum, it changes the fit's cost by less than the profile
threshold.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.identify.fit import PROFILE_THRESHOLD, residuals
from pipeline.identify.plan import Assessment
from pipeline.io.config import params_to_toml
from pipeline.model.params import DAMPING_KEYS, TABLE1, BenchParameters, GearPair
from pipeline.stages.synth import synth_campaign
from tests.stagecalls import fit_stage, frf_campaign, ingest_campaign, load_fit_data, with_estimator_bias

#: Campaign-level: `make test-fast` leaves these out.
pytestmark = pytest.mark.slow


@pytest.mark.parametrize("seed", [1, 2])
def test_scaled_damping_is_recovered_or_flagged(seed: int, tmp_path: Path) -> None:
    rng = np.random.default_rng(seed)
    truth = TABLE1.with_values(**{k: getattr(TABLE1, k) * rng.uniform(0.3, 3.0) for k in DAMPING_KEYS})
    (tmp_path / "bench.toml").write_text(params_to_toml(truth))
    synth_campaign(tmp_path / "raw" / "c", seed=seed, params_file=tmp_path / "bench.toml", duration=30.0)
    assert not ingest_campaign(tmp_path / "raw" / "c", tmp_path / "processed").failed
    processed = tmp_path / "processed" / "c"
    assert not frf_campaign(processed).failed
    res, _, _ = fit_stage(processed, n_starts=4)
    ident = dict(zip(res.free, res.identifiable, strict=True))
    # the well-excited dampings are always seen
    assert all(ident[k] for k in ("c1", "c2", "c5", "c_DMF", "c_GB2"))
    for i, k in enumerate(res.free):
        if ident[k]:
            assert res.values[i] == pytest.approx(getattr(truth, k), rel=0.10), k
            assert res.ci_low[i] <= getattr(truth, k) <= res.ci_high[i], k
    data, _ = with_estimator_bias(processed, load_fit_data(processed), res.params)

    def cost(p: object) -> float:
        return 0.5 * float(np.sum(residuals(p, data) ** 2))

    best = cost(res.params)
    hidden = [k for k in res.free if not ident[k]]
    assert hidden, "Table 1 has zero dampings (c6, c_GB1): they cannot be seen"
    for k in hidden:
        rise = cost(res.params.with_values(**{k: getattr(truth, k)})) / best - 1.0
        assert rise < PROFILE_THRESHOLD, (k, rise)
    # what `benchcal plan` predicts of the campaign's own chirp tests, from the truth and the sensors alone:
    # the fit's identified set, on every coefficient the plan does not call marginal
    a = planned_assessment(truth, tmp_path / "raw" / "c" / "campaign.toml")
    clear = ~a.marginal
    assert clear.sum() >= 6
    assert list(a.identifiable[clear]) == list(np.asarray(res.identifiable, bool)[clear])
    assert a.expected_cost == pytest.approx(res.cost, rel=0.4)


def planned_assessment(params: BenchParameters, manifest: Path) -> Assessment:
    """The plan's prediction for the chirp tests of a campaign's manifest."""
    import tomllib

    from pipeline.identify.plan import PLAN_KINDS, Candidate, assess, predict

    tests = tomllib.loads(manifest.read_text())["tests"]
    return assess([predict(params, Candidate(t["kind"], GearPair(int(t["g1"]), int(t["g2"])), t["duration_s"]))
                   for t in tests if t["kind"] in PLAN_KINDS])
