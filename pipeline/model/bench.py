"""A test bench's driveline described as data, and the one builder of its M, C, K (``docs/bench-format.md``).

The vocabulary is the Modelica Standard Library's ``Rotational`` package (and Simscape Driveline's):

- **bodies** (``Inertia``): an inertia [kg m^2] and a damping to ground [N m s/rad] (``Damper`` to
  ``Fixed``).  A body may have no inertia of its own (a gear's output flange, a node between two shaft
  segments) as long as every rigid motion of the bench has inertia;
- **couplings** (``SpringDamper``) between two bodies: a stiffness [N m/rad] and a damping [N m s/rad] on
  their twist, and optionally the coupling's own inertia [kg m^2], spread along it as a uniform shaft's
  (the consistent mass matrix of a finite element, I/6 [[2, 1], [1, 2]]); or a shaft segment's geometry
  and material, from which both follow;
- **gears** (``IdealGear``) between two bodies: rigid, ``ratio`` = phi_a / phi_b (a reduction has ratio > 1);
- **stages**: selectable gears (a DCT's, an MT's): a label per gear, and parameters that hold one value per
  gear (``tau_G1[g1]`` in an expression picks the selected gear's);
- **motors**: the body each acts on, torque- or speed-controlled, and the name of its torque input;
- **sensors**: encoders on a body, torque meters on a coupling or a motor.

Every number may be written in place or as an expression over the ``[parameters]`` table: a product of
factors, each a number, a parameter or a parameter indexed by a stage (``"tau_G2[g2] * tau_F2"``).  A
number written in place becomes the parameter ``ELEMENT.FIELD`` (``roll.damping``).  The damping
coefficients a fit would identify are the parameters that some damping is made of.

The builder (:meth:`Bench.mck`) eliminates each gear's output by the gear's constraint (phi_b = phi_a /
ratio, the kept coordinate being the first body of each gear-connected group in the description's order),
so that the coordinates are those of the bodies that keep their own angle, and sums every element's
contribution through that map: a coupling adds k a a' with a its twist in the kept coordinates, a
damping to ground at a gear's output adds c / ratio^2 to the gear's input.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.errors import ConfigError

#: The bench description format's name and version (the file's ``format`` and ``version`` keys).
BENCH_FORMAT = ("benchcal-bench", 1)
#: What a motor's drive does to it.
CONTROLS = ("torque", "speed")
#: What a sensor measures.
SENSOR_KINDS = ("encoder", "torque")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.-]*$")
_FACTOR = re.compile(r"^\s*(?:(?P<num>[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)|(?P<name>[A-Za-z_]\w*)"
                     r"(?:\[(?P<stage>[A-Za-z_]\w*)\])?)\s*$")


@dataclass(frozen=True)
class Quantity:
    """A number of the description: a product of factors, each a constant or a parameter (maybe per stage).

    Attributes
    ----------
    where : str
        The key it was written at (``couplings.DMF.stiffness``), for the error messages.
    factors : tuple of (float, str, str)
        (constant, parameter, stage): a constant factor has parameter ``""``; a parameter's value is
        indexed by the stage's selected gear when ``stage`` is not ``""``.
    """

    where: str
    factors: tuple[tuple[float, str, str], ...]

    def value(self, parameters: Mapping[str, Any], selected: Mapping[str, int]) -> float:
        """The quantity's value.

        Parameters
        ----------
        parameters : mapping
            Parameter name -> a number, or a sequence (one value per gear of a stage).
        selected : mapping
            Stage name -> the selected gear's index.

        Returns
        -------
        float
            In the field's SI unit.
        """
        out = 1.0
        for const, name, stage in self.factors:
            if not name:
                out *= const
                continue
            v = parameters[name]
            out *= float(v[selected[stage]]) if stage else float(v)
        return out

    @property
    def names(self) -> tuple[str, ...]:
        """The parameters it is made of."""
        return tuple(n for _, n, _ in self.factors if n)


@dataclass(frozen=True)
class Body:
    """An inertia [kg m^2] with a damping to ground [N m s/rad]."""

    name: str
    inertia: Quantity
    damping: Quantity | None = None
    label: str = ""


@dataclass(frozen=True)
class Coupling:
    """A spring-damper between bodies ``a`` and ``b`` [N m/rad, N m s/rad], with its own distributed inertia."""

    name: str
    a: str
    b: str
    stiffness: Quantity
    damping: Quantity | None = None
    inertia: Quantity | None = None
    backlash_rad: float = 0.0
    label: str = ""
    #: given as a shaft segment's geometry and material (its stiffness and inertia computed from them)
    shaft: bool = False


@dataclass(frozen=True)
class Gear:
    """A rigid gear between bodies ``a`` and ``b``: ``ratio`` = phi_a / phi_b."""

    name: str
    a: str
    b: str
    ratio: Quantity
    label: str = ""


@dataclass(frozen=True)
class Stage:
    """A selectable gear stage: its gears' labels (``1`` .. ``6``, ``R``) and the one selected by default."""

    name: str
    labels: tuple[str, ...]
    default: str
    label: str = ""


@dataclass(frozen=True)
class Motor:
    """A machine acting on ``body``: ``control`` ``torque`` or ``speed``; ``input`` names its torque [N m]."""

    name: str
    body: str
    control: str
    input: str
    label: str = ""


@dataclass(frozen=True)
class Sensor:
    """An encoder on a body or a torque meter on a coupling or a motor.

    An encoder has ``ppr`` lines counted with ``quadrature`` edges each, or ``interpolation`` counts per
    period (a sin/cos encoder); ``on`` is its body, or the torque meter's coupling or motor.
    """

    name: str
    kind: str
    on: str
    ppr: int = 0
    quadrature: int = 4
    interpolation: int = 0
    label: str = ""


@dataclass(frozen=True)
class Assembly:
    """A bench assembled in one selection of its stages' gears: M q'' + C q' + K q = E u.

    Attributes
    ----------
    M, C, K : (n, n) ndarray
        Inertia [kg m^2], damping [N m s/rad] and stiffness [N m/rad] in the kept bodies' angles.
    E : (n, m) ndarray
        Where each motor's torque acts (one column per motor, in the description's order).
    coordinates : tuple of str
        The kept bodies, in order (the rows of M).
    ratios : dict of str to float
        Each gear's ratio in this selection.
    bodies : tuple of str
        Every body, in the description's order.
    rows : (n_bodies, n) ndarray
        Each body's angle over the kept coordinates' (a gear's output: 1/ratio on its input's column).
    """

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    E: np.ndarray
    coordinates: tuple[str, ...]
    ratios: dict[str, float]
    bodies: tuple[str, ...] = ()
    rows: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))


@dataclass(frozen=True)
class Bench:
    """A bench described as data (:func:`parse_bench`); :meth:`mck` assembles it."""

    name: str
    description: str
    parameters: dict[str, Any]
    bodies: tuple[Body, ...]
    couplings: tuple[Coupling, ...]
    gears: tuple[Gear, ...]
    stages: tuple[Stage, ...]
    motors: tuple[Motor, ...]
    sensors: tuple[Sensor, ...]
    #: ``[calibration]``: the body whose reference tracking Table 2 bounds beside the controlled one's (the
    #: paper's theta4, G4_RST), and the torque-controlled motor whose torque the loop rejects (M1: G*_DR)
    bounded: str = ""
    disturbance: str = ""

    @property
    def damping_names(self) -> tuple[str, ...]:
        """The parameters the bench's damping is made of, in the description's order (what a fit identifies)."""
        qs = [b.damping for b in self.bodies] + [c.damping for c in self.couplings]
        used = {n for q in qs if q is not None for n in q.names}
        return tuple(n for n in self.parameters if n in used)

    @functools.cached_property
    def affine_damping_names(self) -> tuple[str, ...]:
        """The damping parameters C is affine in: at most once in each damping, in no inertia, stiffness or ratio.

        For these, dC/dp = C(p = 1) - C(p = 0) exactly, what the fit's analytic Jacobian uses.
        """
        damp = [q for q in [b.damping for b in self.bodies] + [c.damping for c in self.couplings] if q is not None]
        other = [b.inertia for b in self.bodies] + [c.stiffness for c in self.couplings] + \
            [c.inertia for c in self.couplings if c.inertia is not None] + [g.ratio for g in self.gears]
        elsewhere = {n for q in other for n in q.names}
        return tuple(n for n in self.damping_names
                     if n not in elsewhere and all(q.names.count(n) <= 1 for q in damp))

    def selection(self, chosen: Mapping[str, str] | None = None) -> dict[str, int]:
        """Each stage's selected gear index: ``chosen`` (stage -> label), else the stage's default.

        Parameters
        ----------
        chosen : mapping, optional
            Stage name -> gear label.

        Returns
        -------
        dict of str to int

        Raises
        ------
        ConfigError
            An unknown stage or gear label.
        """
        chosen = dict(chosen or {})
        out = {}
        for s in self.stages:
            label = str(chosen.pop(s.name, s.default))
            if label not in s.labels:
                msg = f"bench {self.name!r}: stage {s.name!r} has no gear {label!r} (gears: {', '.join(s.labels)})"
                raise ConfigError(msg)
            out[s.name] = s.labels.index(label)
        if chosen:
            msg = (f"bench {self.name!r}: no stage {sorted(chosen)[0]!r} "
                   f"(stages: {', '.join(s.name for s in self.stages) or 'none'})")
            raise ConfigError(msg)
        return out

    def mck(self, chosen: Mapping[str, str] | None = None, values: Mapping[str, Any] | None = None, *,
            open_couplings: Sequence[str] = ()) -> Assembly:
        """M, C, K and E of the bench in one selection of gears.

        Parameters
        ----------
        chosen : mapping, optional
            Stage -> gear label (default each stage's default).
        values : mapping, optional
            Parameter values that replace the description's (a fit's damping, say).
        open_couplings : sequence of str
            Couplings whose spring does not act (a gear's teeth inside their backlash).

        Returns
        -------
        Assembly

        Raises
        ------
        ConfigError
            An unknown stage, gear or parameter (also in ``values``: a misspelt name is not ignored), or an
            inertia matrix that is not positive definite.
        """
        sel = self.selection(chosen)
        unknown = sorted(set(values or {}) - set(self.parameters))
        if unknown:
            msg = (f"bench {self.name!r}: no parameter {unknown[0]!r} to set (its parameters: "
                   f"{', '.join(self.parameters)})")
            raise ConfigError(msg)
        par = {**self.parameters, **(values or {})}
        ratios = {g.name: g.ratio.value(par, sel) for g in self.gears}
        T, kept = _gear_map(self, ratios)
        n = len(kept)
        index = {b.name: i for i, b in enumerate(self.bodies)}
        row = {name: T[index[name]] for name in index}
        M, C, K = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
        for c in self.couplings:
            a = row[c.b] - row[c.a]
            if c.name not in open_couplings:
                K += c.stiffness.value(par, sel) * np.outer(a, a)
            if c.damping is not None:
                C += c.damping.value(par, sel) * np.outer(a, a)
            if c.inertia is not None:
                ra, rb = row[c.a], row[c.b]
                M += (c.inertia.value(par, sel) / 6.0) * (2.0 * np.outer(ra, ra) + np.outer(ra, rb) + np.outer(rb, ra)
                                                          + 2.0 * np.outer(rb, rb))
        for b in self.bodies:
            r = row[b.name]
            M += b.inertia.value(par, sel) * np.outer(r, r)
            if b.damping is not None:
                C += b.damping.value(par, sel) * np.outer(r, r)
        E = np.column_stack([row[m.body] for m in self.motors]) if self.motors else np.zeros((n, 0))
        try:
            np.linalg.cholesky(M)
        except np.linalg.LinAlgError:
            msg = (f"bench {self.name!r}: the inertia matrix is not positive definite (a body with no inertia of "
                   "its own, of a coupling or through a gear)")
            raise ConfigError(msg) from None
        return Assembly(M=M, C=C, K=K, E=E, coordinates=kept, ratios=ratios, bodies=tuple(index), rows=T)

    def damping_derivatives(self, names: Sequence[str], chosen: Mapping[str, str] | None = None,
                            values: Mapping[str, Any] | None = None) -> np.ndarray:
        """dC/dp of the assembled damping matrix for each parameter p of ``names`` [1, per N m s/rad].

        Each damping that p is a factor of adds the product of its other factors times its a a' (as
        :meth:`mck` assembles it), so that the result is exact for p among :attr:`affine_damping_names`.

        Parameters
        ----------
        names : sequence of str
            Parameters.
        chosen : mapping, optional
            Stage -> gear label.
        values : mapping, optional
            Parameter values that replace the description's.

        Returns
        -------
        (n_names, n, n) ndarray
            In the kept coordinates.
        """
        sel = self.selection(chosen)
        par = {**self.parameters, **(values or {})}
        T, _ = _gear_map(self, {g.name: g.ratio.value(par, sel) for g in self.gears})
        index = {b.name: i for i, b in enumerate(self.bodies)}
        shapes = [(b.damping, T[index[b.name]]) for b in self.bodies if b.damping is not None]
        shapes += [(c.damping, T[index[c.b]] - T[index[c.a]]) for c in self.couplings if c.damping is not None]
        out = np.zeros((len(names), T.shape[1], T.shape[1]))
        for k, name in enumerate(names):
            for q, a in shapes:
                for i, (_, n, _) in enumerate(q.factors):
                    if n == name:
                        rest = Quantity(q.where, q.factors[:i] + q.factors[i + 1:])
                        out[k] += rest.value(par, sel) * np.outer(a, a)
        return out

    def modes_hz(self, chosen: Mapping[str, str] | None = None, values: Mapping[str, Any] | None = None
                 ) -> np.ndarray:
        """The undamped natural frequencies [Hz], ascending, the rigid-body modes (at 0) included.

        Parameters
        ----------
        chosen : mapping, optional
            Stage -> gear label.
        values : mapping, optional
            Parameter values that replace the description's.

        Returns
        -------
        (n,) ndarray
            [Hz]
        """
        import scipy.linalg

        a = self.mck(chosen, values)
        lam = scipy.linalg.eigh(a.K, a.M, eigvals_only=True)
        return np.sqrt(np.clip(lam, 0.0, None)) / (2.0 * math.pi)


def reduction(bench: Bench, assembly: Assembly) -> np.ndarray:
    """Factors that reduce each coordinate's angle to the first body's shaft (Eq. 5's [1, 1, tau1, ...]).

    A coupling keeps the speed, a gear divides it by its ratio: the bench turning as one rigid body has
    angles r_i theta_1, and coordinate i reduced to the first body's shaft is theta_i / r_i.

    Parameters
    ----------
    bench : Bench
        The bench.
    assembly : Assembly
        Its assembly in the selection of gears wanted (:meth:`Bench.mck`).

    Returns
    -------
    (n,) ndarray
        One factor per coordinate (dimensionless).
    """
    rigid = _walk(_links(bench, assembly.ratios, couplings=True), bench.bodies[0].name)
    return np.array([1.0 / rigid[c] for c in assembly.coordinates])


def bench_modes(bench: Bench, chosen: Mapping[str, str] | None = None, values: Mapping[str, Any] | None = None
                ) -> list[dict[str, Any]]:
    """The bench's modes in one selection of gears, free at both ends (no drive closes a loop).

    The poles of M q'' + C q' + K q = 0 (:func:`pipeline.model.modal.modes_of`, the paper's bench's own
    classification: the rigid-body mode, real poles, then the oscillating modes by frequency), each with the
    body that moves most in its shape reduced to the first body's shaft (:func:`reduction`).

    Parameters
    ----------
    bench : Bench
        The bench.
    chosen : mapping, optional
        Stage -> gear label.
    values : mapping, optional
        Parameter values that replace the description's.

    Returns
    -------
    list of dict
        One row per mode: ``mode``, ``kind``, ``f_natural_hz`` and ``f_damped_hz`` [Hz], ``damping_ratio``
        [-], ``peak_body`` and ``peak_share`` (|shape| there over the sum of |shape|).
    """
    from pipeline.model.modal import modes_of

    a = bench.mck(chosen, values)
    n = a.M.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(a.M, a.K), -np.linalg.solve(a.M, a.C)]])
    rows = []
    for i, m in enumerate(modes_of(A, reduction(bench, a)), start=1):
        mag = np.abs(m.shape)
        k = int(np.nanargmax(mag)) if np.any(np.isfinite(mag)) else 0
        rows.append({"mode": i, "kind": m.kind, "f_natural_hz": float(m.f_natural_hz),
                     "f_damped_hz": float(m.f_damped_hz), "damping_ratio": float(m.damping_ratio),
                     "peak_body": a.coordinates[k], "peak_share": float(mag[k] / np.nansum(mag))})
    return rows


def _gear_map(bench: Bench, ratios: Mapping[str, float]) -> tuple[np.ndarray, tuple[str, ...]]:
    """Each body's angle as a row over the kept bodies' angles, and the kept bodies.

    The first body of each group that gears join keeps its angle; the others follow through the gears
    (phi_b = phi_a / ratio, phi_a = ratio phi_b), found by walking the gears from it.
    """
    names = [b.name for b in bench.bodies]
    links = _links(bench, ratios, couplings=False)
    factor: dict[str, tuple[str, float]] = {}
    kept: list[str] = []
    for n in names:
        if n not in factor:
            kept.append(n)
            factor |= {m: (n, f) for m, f in _walk(links, n).items()}
    col = {k: i for i, k in enumerate(kept)}
    T = np.zeros((len(names), len(kept)))
    for i, n in enumerate(names):
        k, f = factor[n]
        T[i, col[k]] = f
    return T, tuple(kept)


def _links(bench: Bench, ratios: Mapping[str, float], *, couplings: bool) -> dict[str, list[tuple[str, float]]]:
    """Each body's neighbours, with the factor from its angle to theirs in a rigid motion.

    A gear's is 1/ratio (ratio walked backwards); a coupling's, where ``couplings``, is 1.
    """
    links: dict[str, list[tuple[str, float]]] = {b.name: [] for b in bench.bodies}
    if couplings:
        for c in bench.couplings:
            links[c.a].append((c.b, 1.0))
            links[c.b].append((c.a, 1.0))
    for g in bench.gears:
        r = ratios[g.name]
        links[g.a].append((g.b, 1.0 / r))
        links[g.b].append((g.a, r))
    return links


def _walk(links: Mapping[str, list[tuple[str, float]]], start: str) -> dict[str, float]:
    """The bodies ``links`` reach from ``start``, each with its angle's factor to ``start``'s (1 there)."""
    factor, todo = {start: 1.0}, [start]
    while todo:
        here = todo.pop()
        for other, f in links[here]:
            if other not in factor:
                factor[other] = factor[here] * f
                todo.append(other)
    return factor
