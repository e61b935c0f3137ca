"""Bench parameters (Table 1), gear pairs and the drive PID gains (Table 3).

All values in SI: inertia [kg m^2], stiffness [N m/rad], viscous damping [N m s/rad], ratios
dimensionless (input speed / output speed), PID gains Kp [N m/(rad/s)], Ki [N m/rad],
Kd [N m/(rad/s^2)], derivative filter time constant tF [s].
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

from pipeline.errors import ParameterError

GEAR_LABELS: tuple[str, ...] = ("1", "2", "3", "4", "5", "6", "R")
FORWARD_GEARS: tuple[str, ...] = GEAR_LABELS[:6]

#: Names of the viscous damping coefficients, the default free set of the damping fit.
DAMPING_KEYS: tuple[str, ...] = (
    "c1", "c2", "c3", "c4", "c5", "c6", "c_DMF", "c_GB1", "c_GB2", "c_SA1", "c_SA2",
)
INERTIA_KEYS: tuple[str, ...] = ("I1", "I2", "I3", "I4", "I5", "I6")
SCALAR_STIFFNESS_KEYS: tuple[str, ...] = ("k_DMF", "k_GB2", "k_SA1", "k_SA2")
ARRAY_KEYS: tuple[str, ...] = ("k_GB1", "tau_G1", "tau_G2")


def _as_float(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        msg = f"parameter {key!r}: expected a number, got {type(value).__name__} {value!r}"
        raise ParameterError(msg)
    out = float(value)
    if not math.isfinite(out):
        msg = f"parameter {key!r}: expected a finite number, got {value!r}"
        raise ParameterError(msg)
    return out


def _as_tuple(key: str, value: Any) -> tuple[float, ...]:
    if isinstance(value, str | bytes) or not hasattr(value, "__iter__"):
        msg = f"parameter {key!r}: expected an array of numbers, got {type(value).__name__} {value!r}"
        raise ParameterError(msg)
    return tuple(_as_float(f"{key}[{i}]", v) for i, v in enumerate(value))


@dataclass(frozen=True, slots=True)
class BenchParameters:
    """Parameters of the 6-DOF torsional model of the bench (Table 1 of the paper by default).

    Attributes are named as the Table 1 symbols and as the keys of a bench parameter TOML file.
    ``k_GB1`` holds one DCT stiffness per gear 1-6 and optionally a 7th for reverse; ``tau_G1`` and
    ``tau_G2`` hold the gear ratios for gears 1-6 then R.
    """

    I1: float = 0.195
    I2: float = 0.147
    I3: float = 0.123
    I4: float = 0.18
    I5: float = 0.172
    I6: float = 0.069
    c1: float = 0.2
    c2: float = 2.0
    c3: float = 0.02
    c4: float = 0.34
    c5: float = 4.0
    c6: float = 0.0
    k_DMF: float = 458.4
    c_DMF: float = 7.5
    k_GB1: tuple[float, ...] = (2.73e5, 7.84e5, 0.96e5, 3.78e5, 0.33e5, 1.82e5)
    c_GB1: float = 0.0
    k_GB2: float = 1.34e5
    c_GB2: float = 4.0
    k_SA1: float = 0.12e5
    c_SA1: float = 0.1
    k_SA2: float = 0.15e5
    c_SA2: float = 0.1
    tau_G1: tuple[float, ...] = (4.15, 2.27, 1.43, 0.98, 0.76, 0.62, -4.0)
    tau_G2: tuple[float, ...] = (4.17, 2.35, 1.46, 0.95, 0.69, 0.55, -4.08)
    tau_F1: float = 4.118
    tau_F2: float = 4.222

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ARRAY_KEYS:
                object.__setattr__(self, f.name, _as_tuple(f.name, value))
            else:
                object.__setattr__(self, f.name, _as_float(f.name, value))
        for key in (*INERTIA_KEYS, *SCALAR_STIFFNESS_KEYS):
            if getattr(self, key) <= 0.0:
                msg = f"parameter {key!r}: must be > 0, got {getattr(self, key)!r}"
                raise ParameterError(msg)
        for key in DAMPING_KEYS:
            if getattr(self, key) < 0.0:
                msg = f"parameter {key!r}: damping must be >= 0, got {getattr(self, key)!r}"
                raise ParameterError(msg)
        if len(self.k_GB1) not in (6, 7):
            msg = f"parameter 'k_GB1': expected 6 values (gears 1-6) or 7 (with R), got {len(self.k_GB1)}"
            raise ParameterError(msg)
        for i, k in enumerate(self.k_GB1):
            if k <= 0.0:
                msg = f"parameter 'k_GB1[{i}]': stiffness must be > 0, got {k!r}"
                raise ParameterError(msg)
        for key in ("tau_G1", "tau_G2"):
            ratios = getattr(self, key)
            if len(ratios) != 7:
                msg = f"parameter {key!r}: expected 7 ratios (gears 1-6 then R), got {len(ratios)}"
                raise ParameterError(msg)
            for i, r in enumerate(ratios):
                if r == 0.0:
                    msg = f"parameter '{key}[{i}]': a gear ratio cannot be 0"
                    raise ParameterError(msg)
        for key in ("tau_F1", "tau_F2"):
            if getattr(self, key) <= 0.0:
                msg = f"parameter {key!r}: final drive ratio must be > 0, got {getattr(self, key)!r}"
                raise ParameterError(msg)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, source: str = "parameters") -> BenchParameters:
        """Build parameters from a mapping keyed by Table 1 symbols; omitted keys take Table 1 values.

        Parameters
        ----------
        data : mapping
            Table 1 symbols to values (SI units: kg m^2, N m/rad, N m s/rad; ratios dimensionless); ``k_GB1``,
            ``tau_G1`` and ``tau_G2`` are per-gear lists.
        source : str
            What the mapping came from, for the error messages (a file name).

        Returns
        -------
        BenchParameters

        Raises
        ------
        ParameterError
            On an unknown key, a wrong type or a value out of range; the message names the key.
        """
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            msg = (
                f"{source}: unknown parameter {unknown[0]!r}; expected one of "
                f"{', '.join(f.name for f in fields(cls))}"
            )
            raise ParameterError(msg)
        try:
            return cls(**dict(data))
        except ParameterError as err:
            msg = f"{source}: {err}"
            raise ParameterError(msg) from None

    def to_mapping(self) -> dict[str, float | list[float]]:
        """Return the parameters as a plain dict (TOML-ready), keyed by Table 1 symbols.

        Returns
        -------
        dict
            Table 1 symbol -> value (SI), the per-gear entries as lists.
        """
        out: dict[str, float | list[float]] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out

    def with_values(self, **values: float) -> BenchParameters:
        """Return a copy with some scalar parameters replaced (validated again).

        Parameters
        ----------
        **values : float
            Table 1 symbols of scalar parameters and their new values (SI).

        Returns
        -------
        BenchParameters
        """
        return replace(self, **values)  # type: ignore[arg-type]  # scalar keys only; checked in __post_init__


def parse_gear(value: str | int) -> str:
    """Normalise a gear label: 1-6 (int or str) or 'R'.

    Parameters
    ----------
    value : str or int
        A gear: 1-6 or ``"R"`` (case-insensitive, surrounding spaces ignored).

    Returns
    -------
    str
        ``"1"`` .. ``"6"`` or ``"R"``.

    Raises
    ------
    ParameterError
        If the label is not one of 1, 2, 3, 4, 5, 6, R.
    """
    label = str(value).strip().upper()
    if label not in GEAR_LABELS:
        msg = f"gear: expected one of 1, 2, 3, 4, 5, 6, R, got {value!r}"
        raise ParameterError(msg)
    return label


@dataclass(frozen=True, slots=True, init=False)
class GearPair:
    """Engaged gears: ``g1`` in the DCT (transmission under test), ``g2`` in the MT (the bench's gearbox)."""

    g1: str
    g2: str

    def __init__(self, g1: str | int, g2: str | int) -> None:
        """Engage gears ``g1`` and ``g2``: 1-6 (int or str) or 'R'."""
        object.__setattr__(self, "g1", parse_gear(g1))
        object.__setattr__(self, "g2", parse_gear(g2))

    @classmethod
    def parse(cls, text: str) -> GearPair:
        """Parse ``"g1:g2"``, e.g. ``"5:5"`` or ``"R:1"``.

        Parameters
        ----------
        text : str
            ``"g1:g2"``, each gear 1-6 or R.

        Returns
        -------
        GearPair

        Raises
        ------
        ParameterError
            Not two gears separated by ``:``.
        """
        parts = text.split(":")
        if len(parts) != 2:
            msg = f"gear pair: expected 'g1:g2' such as '5:5', got {text!r}"
            raise ParameterError(msg)
        return cls(parts[0], parts[1])

    def __str__(self) -> str:
        return f"{self.g1}:{self.g2}"


def all_forward_pairs() -> tuple[GearPair, ...]:
    """The 36 forward gear pairs (g1, g2) with g1, g2 in 1-6.

    Returns
    -------
    tuple of GearPair
        (1:1), (1:2), ... (6:6), g1 major.
    """
    return tuple(GearPair(a, b) for a in FORWARD_GEARS for b in FORWARD_GEARS)


@dataclass(frozen=True, slots=True)
class StageValues:
    """Gear-dependent stiffness and overall ratios of one gear pair."""

    tau1: float
    tau2: float
    k_GB1: float


def stage_values(params: BenchParameters, gears: GearPair) -> StageValues:
    """Overall ratios tau1 = tau_G1*tau_F1, tau2 = tau_G2*tau_F2 and the DCT stiffness of ``gears``.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        DCT gear g1 and MT gear g2.

    Returns
    -------
    StageValues
        ``tau1``, ``tau2`` (dimensionless) and ``k_GB1`` [N m/rad] of that gear.

    Raises
    ------
    ParameterError
        For reverse in the DCT when ``k_GB1`` has no 7th (reverse) value.
    """
    i1 = GEAR_LABELS.index(gears.g1)
    i2 = GEAR_LABELS.index(gears.g2)
    if i1 >= len(params.k_GB1):
        msg = "parameter 'k_GB1': DCT gear R needs a 7th stiffness value (Table 1 gives gears 1-6 only)"
        raise ParameterError(msg)
    return StageValues(
        tau1=params.tau_G1[i1] * params.tau_F1,
        tau2=params.tau_G2[i2] * params.tau_F2,
        k_GB1=params.k_GB1[i1],
    )


@dataclass(frozen=True, slots=True)
class Gains:
    """Gains of the M2 drive's speed PID (Eq. 6-7); Table 3 by default.

    Attributes
    ----------
    kp : float
        Proportional gain [N m/(rad/s)].
    ki : float
        Integral gain [N m/rad].
    kd : float
        Derivative gain [N m/(rad/s^2)].
    tf : float
        Time constant of the band-limited derivative [s], > 0.
    """

    kp: float = 1.5
    ki: float = 75.0
    kd: float = 0.75
    tf: float = 100.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "tf"):
            value = _as_float(name, getattr(self, name))
            object.__setattr__(self, name, value)
            if value < 0.0:
                msg = f"gain {name!r}: must be >= 0, got {value!r}"
                raise ParameterError(msg)
        if self.tf <= 0.0:
            msg = f"gain 'tf': the derivative filter time constant must be > 0 s, got {self.tf!r}"
            raise ParameterError(msg)


TABLE1 = BenchParameters()
TABLE3 = Gains()


def entry_gains(entry: Mapping[str, Any]) -> Gains | None:
    """The gains a manifest test entry ran with, or None for a test without one.

    The gains a manifest test entry ran with (its ``gains`` table; omitted keys: Table 3), or None for a test without
    one (open loop).

    Parameters
    ----------
    entry : mapping
        A test entry of ``campaign.toml``.

    Returns
    -------
    Gains or None
        Kp [N m/(rad/s)], Ki [N m/rad], Kd [N m/(rad/s^2)], tF [s]; None for an open-loop test.
    """
    g = entry.get("gains")
    if not isinstance(g, Mapping):
        return None
    return Gains(**{k: g[k] for k in ("kp", "ki", "kd", "tf") if k in g})


def campaign_pairs(entries: Sequence[Mapping[str, Any]]) -> tuple[list[GearPair], list[GearPair], Gains]:
    """The gear pairs of a campaign's test entries and the gains the drive ran with.

    Every gear pair of a campaign's test entries, those of its closed-loop tests, and the gains the drive ran with
    (the first closed-loop test's; Table 3 without one).

    Parameters
    ----------
    entries : sequence of mapping
        The campaign's test entries (each with ``g1``, ``g2`` and, closed loop, ``gains``).

    Returns
    -------
    pairs : list of GearPair
        Every pair, in the order first met.
    closed : list of GearPair
        The pairs of the closed-loop tests.
    gains : Gains
        The drive's gains (the first closed-loop test's, else Table 3).
    """
    pairs: list[GearPair] = []
    closed: list[GearPair] = []
    gains = None
    for e in entries:
        g = GearPair(e["g1"], e["g2"])
        if g not in pairs:
            pairs.append(g)
        test_gains = entry_gains(e)
        if test_gains is not None:
            if g not in closed:
                closed.append(g)
            gains = gains or test_gains
    return pairs, closed, gains or TABLE3
