"""A bench description's document (the parsed TOML) checked and turned into a :class:`~pipeline.model.bench.Bench`.

Every fault is one :class:`~pipeline.errors.ConfigError` naming the file and the key (``bodies.I3.inertia``)
and what was expected; the schema is in ``docs/bench-format.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NoReturn

from pipeline.errors import ConfigError
from pipeline.model.bench import (
    _FACTOR,
    _NAME,
    BENCH_FORMAT,
    CONTROLS,
    SENSOR_KINDS,
    Bench,
    Body,
    Coupling,
    Gear,
    Motor,
    Quantity,
    Sensor,
    Stage,
)

_TOP = ("format", "version", "name", "description", "parameters", "stages", "bodies", "couplings", "gears",
        "motors", "sensors", "calibration")
_KEYS = {
    "bodies": ("name", "inertia", "damping", "label"),
    "couplings": ("name", "between", "stiffness", "damping", "inertia", "backlash_rad", "label", "length_m",
                  "outer_diameter_m", "inner_diameter_m", "shear_modulus_pa", "density_kg_m3"),
    "gears": ("name", "between", "ratio", "label"),
    "motors": ("name", "body", "control", "input", "label"),
    "sensors": ("name", "kind", "body", "coupling", "motor", "ppr", "quadrature", "interpolation", "label"),
}
_GEOMETRY = ("length_m", "outer_diameter_m", "inner_diameter_m", "shear_modulus_pa", "density_kg_m3")


def _bad(where: str, what: str) -> NoReturn:
    """Raise the one-line error: where (the file and key), what was expected."""
    msg = f"{where}: {what}"
    raise ConfigError(msg)


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        _bad(where, f"expected a finite number, got {v!r}")
    return float(v)


def _parameters(doc: Mapping[str, Any], src: str) -> dict[str, Any]:
    raw = doc.get("parameters", {})
    if not isinstance(raw, Mapping):
        _bad(f"{src}: parameters", "expected a table of names and numbers")
    out: dict[str, Any] = {}
    for k, v in raw.items():
        where = f"{src}: parameters.{k}"
        if not _NAME.match(k) or "." in k:
            _bad(where, "a parameter's name is a letter or _ followed by letters, digits or _")
        out[k] = tuple(_number(x, f"{where}[{i}]") for i, x in enumerate(v)) if isinstance(v, list) \
            else _number(v, where)
    return out


def _stages(doc: Mapping[str, Any], src: str) -> tuple[Stage, ...]:
    raw = doc.get("stages", {})
    if not isinstance(raw, Mapping):
        _bad(f"{src}: stages", "expected tables [stages.NAME] with labels = [...]")
    out = []
    for name, s in raw.items():
        where = f"{src}: stages.{name}"
        if not isinstance(s, Mapping) or set(s) - {"labels", "default", "label"}:
            _bad(where, "expected the keys labels, default and label")
        labels = s.get("labels")
        if not isinstance(labels, list) or not labels or len(set(map(str, labels))) != len(labels):
            _bad(f"{where}.labels", f"expected a list of distinct gear labels, got {labels!r}")
        labels_s = tuple(str(x) for x in labels)
        default = str(s.get("default", labels_s[0]))
        if default not in labels_s:
            _bad(f"{where}.default", f"expected one of {', '.join(labels_s)}, got {default!r}")
        out.append(Stage(name, labels_s, default, str(s.get("label", ""))))
    return tuple(out)


def _quantity(v: Any, where: str, par: dict[str, Any], stages: Mapping[str, Stage]) -> Quantity:
    """A number or an expression (``"tau_G1[g1] * tau_F1"``), its parameters and stages checked.

    A number written in place becomes the parameter ``ELEMENT.FIELD`` (added to ``par``), so that every
    number of the bench has a name a fit or a parameter file can set.
    """
    if not isinstance(v, str):
        name = where.split(": ", 1)[-1].split(".", 1)[-1]
        par[name] = _number(v, where)
        return Quantity(where, ((1.0, name, ""),))
    factors = []
    for term in v.split("*"):
        m = _FACTOR.match(term)
        if m is None:
            _bad(where, f"expected a number or a product such as \"tau_G1[g1] * tau_F1\", got {v!r}")
        if m["num"]:
            factors.append((float(m["num"]), "", ""))
            continue
        name, stage = m["name"], m["stage"] or ""
        if name not in par:
            _bad(where, f"{name!r} is not in [parameters] (known: {', '.join(par) or 'none'})")
        if stage and stage not in stages:
            _bad(where, f"{stage!r} is not a stage (stages: {', '.join(stages) or 'none'})")
        per_gear = isinstance(par[name], tuple)
        if per_gear != bool(stage):
            _bad(where, f"parameter {name!r} " + (f"holds one value per gear: write {name}[STAGE]" if per_gear
                                                         else "is one number: it takes no [STAGE]"))
        if stage and len(par[name]) != len(stages[stage].labels):
            _bad(where, f"parameter {name!r} has {len(par[name])} values for the {len(stages[stage].labels)} "
                               f"gears of stage {stage!r}")
        factors.append((1.0, name, stage))
    return Quantity(where, tuple(factors))


def _values(q: Quantity, par: Mapping[str, Any], stages: Mapping[str, Stage]) -> list[float]:
    """The quantity in every gear of the stages it depends on."""
    used = sorted({s for _, _, s in q.factors if s})
    sels = [{}]  # type: list[dict[str, int]]
    for s in used:
        sels = [{**d, s: i} for d in sels for i in range(len(stages[s].labels))]
    return [q.value(par, d) for d in sels]


def _check(q: Quantity | None, par: Mapping[str, Any], stages: Mapping[str, Stage], rule: str) -> None:
    if q is None:
        return
    for v in _values(q, par, stages):
        ok = {"> 0": v > 0, ">= 0": v >= 0, "!= 0": v != 0}[rule] and math.isfinite(v)
        if not ok:
            _bad(q.where, f"must be {rule}, got {v:g}")


def _geometry(e: Mapping[str, Any], where: str) -> tuple[float, float]:
    """A shaft segment's stiffness G J / L [N m/rad] and inertia rho J L [kg m^2], J = pi (D^4 - d^4) / 32."""
    missing = [k for k in _GEOMETRY if k != "inner_diameter_m" and k not in e]
    if missing:
        _bad(f"{where}.{missing[0]}", "a shaft segment given by its geometry needs length_m, "
                                             "outer_diameter_m, shear_modulus_pa and density_kg_m3")
    L, D = _number(e["length_m"], f"{where}.length_m"), _number(e["outer_diameter_m"], f"{where}.outer_diameter_m")
    d = _number(e.get("inner_diameter_m", 0.0), f"{where}.inner_diameter_m")
    G, rho = _number(e["shear_modulus_pa"], f"{where}.shear_modulus_pa"), _number(e["density_kg_m3"],
                                                                                   f"{where}.density_kg_m3")
    if not (L > 0 and D > d >= 0 and G > 0 and rho >= 0):
        _bad(where, "expected length_m > 0, outer_diameter_m > inner_diameter_m >= 0, shear_modulus_pa > 0 "
                           "and density_kg_m3 >= 0")
    J = math.pi * (D**4 - d**4) / 32.0
    return G * J / L, rho * J * L


def _entries(doc: Mapping[str, Any], src: str, kind: str) -> list[tuple[str, Mapping[str, Any]]]:
    raw = doc.get(kind, [])
    if not isinstance(raw, list) or not all(isinstance(e, Mapping) for e in raw):
        _bad(f"{src}: {kind}", f"expected an array of tables [[{kind}]]")
    out, seen = [], set()
    for i, e in enumerate(raw):
        name = e.get("name")
        where = f"{src}: {kind}[{i}]"
        if not isinstance(name, str) or not _NAME.match(name):
            _bad(f"{where}.name", f"expected a name (a letter or _, then letters, digits, _ . -), got {name!r}")
        where = f"{src}: {kind}.{name}"
        if name in seen:
            _bad(where, f"a second {kind[:-1]} named {name!r}")
        seen.add(name)
        bad = sorted(set(e) - set(_KEYS[kind]))
        if bad:
            _bad(f"{where}.{bad[0]}", f"unknown key (expected {', '.join(_KEYS[kind])})")
        out.append((where, e))
    return out


def _between(e: Mapping[str, Any], where: str, bodies: set[str]) -> tuple[str, str]:
    b = e.get("between")
    if not (isinstance(b, list) and len(b) == 2 and all(isinstance(x, str) for x in b)) or b[0] == b[1]:
        _bad(f"{where}.between", f"expected two different body names, got {b!r}")
    for x in b:
        if x not in bodies:
            _bad(f"{where}.between", f"{x!r} is not a body (bodies: {', '.join(sorted(bodies))})")
    return b[0], b[1]


def _bodies(doc: Mapping[str, Any], src: str, par: dict[str, Any], st: Mapping[str, Stage]) -> tuple[Body, ...]:
    out = []
    for where, e in _entries(doc, src, "bodies"):
        if "inertia" not in e:
            _bad(f"{where}.inertia", "required (kg m^2; 0 for a flange with no inertia of its own)")
        b = Body(e["name"], _quantity(e["inertia"], f"{where}.inertia", par, st),
                 _quantity(e["damping"], f"{where}.damping", par, st) if "damping" in e else None,
                 str(e.get("label", "")))
        _check(b.inertia, par, st, ">= 0")
        _check(b.damping, par, st, ">= 0")
        out.append(b)
    if not out:
        _bad(f"{src}: bodies", "a bench needs at least one body")
    return tuple(out)


def _couplings(doc: Mapping[str, Any], src: str, par: dict[str, Any], st: Mapping[str, Stage],
               bodies: set[str]) -> tuple[Coupling, ...]:
    out = []
    for where, e in _entries(doc, src, "couplings"):
        a, b = _between(e, where, bodies)
        geometric = [k for k in _GEOMETRY if k in e]
        if geometric:
            for k in ("stiffness", "inertia"):
                if k in e:
                    _bad(f"{where}.{k}", f"given twice: by {k} and by the shaft's geometry ({geometric[0]})")
            k_g, i_g = _geometry(e, where)
            stiffness = _quantity(k_g, f"{where}.stiffness", par, st)
            inertia: Quantity | None = _quantity(i_g, f"{where}.inertia", par, st)
        elif "stiffness" not in e:
            _bad(f"{where}.stiffness", "required (N m/rad), or the shaft's geometry (length_m, ...)")
        else:
            stiffness = _quantity(e["stiffness"], f"{where}.stiffness", par, st)
            inertia = _quantity(e["inertia"], f"{where}.inertia", par, st) if "inertia" in e else None
        c = Coupling(e["name"], a, b, stiffness,
                     _quantity(e["damping"], f"{where}.damping", par, st) if "damping" in e else None, inertia,
                     _number(e.get("backlash_rad", 0.0), f"{where}.backlash_rad"), str(e.get("label", "")),
                     shaft=bool(geometric))
        _check(c.stiffness, par, st, "> 0")
        _check(c.damping, par, st, ">= 0")
        _check(c.inertia, par, st, ">= 0")
        if c.backlash_rad < 0:
            _bad(f"{where}.backlash_rad", f"must be >= 0, got {c.backlash_rad:g}")
        out.append(c)
    return tuple(out)


def _gears(doc: Mapping[str, Any], src: str, par: dict[str, Any], st: Mapping[str, Stage],
           bodies: set[str], taken: set[str]) -> tuple[Gear, ...]:
    out = []
    group = {b: b for b in bodies}            # union-find over the gears: a gear inside one group closes a loop

    def root(x: str) -> str:
        while group[x] != x:
            x = group[x]
        return x
    for where, e in _entries(doc, src, "gears"):
        if e["name"] in taken:
            _bad(where, f"{e['name']!r} is also a coupling's name")
        a, b = _between(e, where, bodies)
        if "ratio" not in e:
            _bad(f"{where}.ratio", "required (phi_a / phi_b, as Modelica's IdealGear)")
        g = Gear(e["name"], a, b, _quantity(e["ratio"], f"{where}.ratio", par, st), str(e.get("label", "")))
        _check(g.ratio, par, st, "!= 0")
        if root(a) == root(b):
            _bad(f"{where}.between", f"the gear closes a loop of gears between {a!r} and {b!r} (a gear loop "
                                            "over-constrains the bench)")
        group[root(a)] = root(b)
        out.append(g)
    return tuple(out)


def _connected(src: str, bodies: tuple[Body, ...], links: list[tuple[str, str]]) -> None:
    """Every body reached from the first through the couplings and gears."""
    touched = {x for ab in links for x in ab}
    if len(bodies) > 1:
        for b in bodies:
            if b.name not in touched:
                _bad(f"{src}: bodies.{b.name}", "no coupling or gear connects it to the rest of the bench")
    nbr: dict[str, set[str]] = {b.name: set() for b in bodies}
    for x, y in links:
        nbr[x].add(y)
        nbr[y].add(x)
    seen, todo = {bodies[0].name}, [bodies[0].name]
    while todo:
        for x in nbr[todo.pop()] - seen:
            seen.add(x)
            todo.append(x)
    for b in bodies:
        if b.name not in seen:
            _bad(f"{src}: bodies.{b.name}", f"not connected to {bodies[0].name!r} (two drivelines in one "
                                                   "description?)")


def _motors(doc: Mapping[str, Any], src: str, bodies: set[str]) -> tuple[Motor, ...]:
    out, inputs = [], set()
    for where, e in _entries(doc, src, "motors"):
        if e.get("body") not in bodies:
            _bad(f"{where}.body", f"expected one of the bodies ({', '.join(sorted(bodies))}), got "
                                         f"{e.get('body')!r}")
        if e.get("control") not in CONTROLS:
            _bad(f"{where}.control", f"expected {' or '.join(CONTROLS)}, got {e.get('control')!r}")
        inp = e.get("input", f"T_{e['name']}")
        if not isinstance(inp, str) or not _NAME.match(inp) or inp in inputs:
            _bad(f"{where}.input", f"expected a torque input's name of its own, got {inp!r}")
        inputs.add(inp)
        out.append(Motor(e["name"], e["body"], e["control"], inp, str(e.get("label", ""))))
    return tuple(out)


def _sensors(doc: Mapping[str, Any], src: str, bodies: set[str], couplings: set[str], motors: set[str]
             ) -> tuple[Sensor, ...]:
    out = []
    for where, e in _entries(doc, src, "sensors"):
        kind = e.get("kind")
        if kind not in SENSOR_KINDS:
            _bad(f"{where}.kind", f"expected {' or '.join(SENSOR_KINDS)}, got {kind!r}")
        if kind == "encoder":
            if e.get("body") not in bodies:
                _bad(f"{where}.body", f"an encoder turns with a body: expected one of "
                                             f"{', '.join(sorted(bodies))}, got {e.get('body')!r}")
            ppr, quad, interp = e.get("ppr"), e.get("quadrature", 4), e.get("interpolation", 0)
            if isinstance(ppr, bool) or not isinstance(ppr, int) or ppr <= 0:
                _bad(f"{where}.ppr", f"expected the encoder's lines per revolution (an integer > 0), got "
                                     f"{ppr!r}")
            if quad not in (1, 2, 4):
                _bad(f"{where}.quadrature", f"expected 1, 2 or 4 edges per line, got {quad!r}")
            if isinstance(interp, bool) or not isinstance(interp, int) or interp < 0:
                _bad(f"{where}.interpolation", f"expected counts per period (an integer >= 1), got {interp!r}")
            out.append(Sensor(e["name"], kind, e["body"], ppr, quad, interp, str(e.get("label", ""))))
            continue
        on = [k for k in ("coupling", "motor") if k in e]
        if len(on) != 1:
            _bad(where, "a torque meter sits on one coupling or one motor: give coupling = ... or motor = ...")
        known = couplings if on[0] == "coupling" else motors
        if e[on[0]] not in known:
            _bad(f"{where}.{on[0]}", f"expected one of {', '.join(sorted(known)) or 'none'}, got {e[on[0]]!r}")
        out.append(Sensor(e["name"], kind, e[on[0]], label=str(e.get("label", ""))))
    return tuple(out)


def _calibration(doc: Mapping[str, Any], src: str, bodies: set[str], motors: tuple[Motor, ...]) -> tuple[str, str]:
    """``[calibration]``: ``bounded`` (a body) and ``disturbance`` (a torque-controlled motor), both optional."""
    cal = doc.get("calibration", {})
    where = f"{src}: calibration"
    if not isinstance(cal, Mapping) or set(cal) - {"bounded", "disturbance"}:
        _bad(where, "expected a table with the keys bounded (a body) and disturbance (a torque-controlled motor)")
    bounded, disturbance = cal.get("bounded", ""), cal.get("disturbance", "")
    if bounded and bounded not in bodies:
        _bad(f"{where}.bounded", f"expected one of the bodies ({', '.join(sorted(bodies))}), got {bounded!r}")
    torque = [m.name for m in motors if m.control == "torque"]
    if disturbance and disturbance not in torque:
        _bad(f"{where}.disturbance", f"expected a torque-controlled motor ({', '.join(torque) or 'none'}), got "
                                     f"{disturbance!r}")
    return str(bounded), str(disturbance)


def parse_bench(doc: Mapping[str, Any], src: str) -> Bench:
    """A bench description's document, checked: the bench, or a one-line error naming ``src`` and the key.

    Parameters
    ----------
    doc : mapping
        The parsed TOML.
    src : str
        Where it came from (a file's path, a shipped bench's name), for the error messages.

    Returns
    -------
    Bench

    Raises
    ------
    ConfigError
        A missing or unknown key, a bad value (NaN, a negative inertia, ...), an element on an unknown body,
        a body no coupling reaches, a gear loop.
    """
    fmt = (doc.get("format"), doc.get("version"))
    if fmt != BENCH_FORMAT:
        _bad(src, f"expected format = {BENCH_FORMAT[0]!r} and version = {BENCH_FORMAT[1]}, got {fmt[0]!r} "
                         f"and {fmt[1]!r}")
    bad = sorted(set(doc) - set(_TOP))
    if bad:
        _bad(f"{src}: {bad[0]}", f"unknown key (expected {', '.join(_TOP)})")
    name = doc.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        _bad(f"{src}: name", f"expected the bench's name (letters, digits, _ . -), got {name!r}")
    par = _parameters(doc, src)
    stages = _stages(doc, src)
    st = {s.name: s for s in stages}
    bodies = _bodies(doc, src, par, st)
    names = {b.name for b in bodies}
    couplings = _couplings(doc, src, par, st, names)
    gears = _gears(doc, src, par, st, names, {c.name for c in couplings})
    _connected(src, bodies, [(c.a, c.b) for c in couplings] + [(g.a, g.b) for g in gears])
    motors = _motors(doc, src, names)
    sensors = _sensors(doc, src, names, {c.name for c in couplings}, {m.name for m in motors})
    bounded, disturbance = _calibration(doc, src, names, motors)
    bench = Bench(name, str(doc.get("description", "")), par, bodies, couplings, gears, stages, motors, sensors,
                  bounded=bounded, disturbance=disturbance)
    for s in stages or (Stage("", ("",), ""),):      # every gear of every stage gives a bench that moves
        for label in s.labels:
            bench.mck({s.name: label} if s.name else None)
    return bench
