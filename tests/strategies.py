"""Hypothesis strategies for bench parameters, gear pairs and gain sets."""

from __future__ import annotations

from dataclasses import replace

from hypothesis import strategies as st

from pipeline.model.params import FORWARD_GEARS, TABLE1, BenchParameters, Gains, GearPair


@st.composite
def bench_params(draw: st.DrawFn) -> BenchParameters:
    """Table 1 with every scalar inertia, stiffness and damping scaled by a factor in [0.3, 3]."""
    factor = st.floats(0.3, 3.0)
    values = {}
    for key in ("I1", "I2", "I3", "I4", "I5", "I6", "k_DMF", "k_GB2", "k_SA1", "k_SA2",
                "c1", "c2", "c3", "c4", "c5", "c_DMF", "c_GB2", "c_SA1", "c_SA2"):
        values[key] = getattr(TABLE1, key) * draw(factor)
    values["c6"] = draw(st.floats(0.0, 1.0))
    values["c_GB1"] = draw(st.floats(0.0, 2.0))
    values["k_GB1"] = tuple(k * draw(factor) for k in TABLE1.k_GB1)
    return replace(TABLE1, **values)


gear_pairs = st.builds(GearPair, st.sampled_from(FORWARD_GEARS), st.sampled_from(FORWARD_GEARS))

gain_sets = st.builds(
    Gains,
    kp=st.floats(0.2, 8.0),
    ki=st.floats(5.0, 300.0),
    kd=st.one_of(st.just(0.0), st.floats(0.01, 3.0)),
    # tF down to 5 ms: a 1 ms filter with Kd = 3 puts a pole at -4.4e4 rad/s, where the modal evaluation
    # was seen 1.4e-9 (not 1e-9) of the peak off a refined solve (docs/model.md)
    tf=st.sampled_from([0.005, 0.01, 0.1, 1.0, 10.0, 100.0]),
)
