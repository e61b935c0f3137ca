"""The text listing of ``benchcal inspect``.

The text listing of ``benchcal inspect``: what :func:`pipeline.io.logs.inspect_log` found, one line a topic, group or
column and one a field.
"""

from __future__ import annotations

from typing import Any


def _rate(r: float | None, prefix: str = "") -> str:
    return f"{prefix}{r:.4g} Hz" if r else ("" if prefix else "-")


def _mcap(info: dict[str, Any]) -> list[str]:
    out = []
    for topic, t in info["topics"].items():
        out.append(f"topic {topic}  schema {t['schema']} ({t['schema_encoding']})  encoding "
                   f"{t['message_encoding']}  messages {t['messages']}  rate {_rate(t['rate_hz'])}  span "
                   f"{t['span_s']:.6g} s")
        if t["error"]:
            out.append(f"    cannot decode: {t['error']}")
        out += [f"    {fld['path']}" + (f"  (length {fld['length']})" if fld["length"] else "") for fld in t["fields"]]
    return out


def _mdf(info: dict[str, Any]) -> list[str]:
    out = []
    for g in info["groups"]:
        out.append(f"group {g['group']}  samples {g['samples']}  rate {_rate(g['rate_hz'])}  span {g['span_s']:.6g} s")
        out += [f"    {c['name']}" + (f"  [{c['unit']}]" if c["unit"] else "") for c in g["channels"]]
    return out


def _tdms(info: dict[str, Any]) -> list[str]:
    out = []
    for g in info["groups"]:
        out.append(f"group {g['group']}")
        out += [f"    {c['name']}  samples {c['samples']}{_rate(c['rate_hz'], '  rate ')}"
                + (f"  [{c['unit']}]" if c["unit"] else "") for c in g["channels"]]
    return out


def _hdf5(info: dict[str, Any]) -> list[str]:
    out = []
    for name, g in info["groups"].items():
        out.append(f"group {name}{_rate(g.get('rate_hz'), '  rate ')}")
        out += [f"    {d['name']}  {d['dtype']} {d['shape']}" + (f"  [{d['unit']}]" if d["unit"] else "")
                for d in g["datasets"]]
    return out


def _csv(info: dict[str, Any]) -> list[str]:
    out = [f"rows {info['rows']}, time column {info['time_column']}"]
    out += [f"    {c['name']}  samples {c['samples']}{_rate(c.get('rate_hz'), '  rate ')}" for c in info["columns"]]
    return out


def inspect_lines(info: dict[str, Any]) -> list[str]:
    """The listing of a log, first line ``FILE: FORMAT``."""
    body = {"mcap": _mcap, "mdf": _mdf, "hdf5": _hdf5, "tdms": _tdms}.get(info["format"], _csv)(info)
    return [f"{info['file']}: {info['format']}", *body]
