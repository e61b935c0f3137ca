"""The text listing of ``benchcal inspect``.

What :func:`pipeline.io.logs.inspect_log` found, one line a topic, group or column and one a field; each format's
printer is named in its entry of :data:`pipeline.io.formats.FORMATS`.
"""

from __future__ import annotations

from typing import Any


def _rate(r: float | None, prefix: str = "") -> str:
    return f"{prefix}{r:.4g} Hz" if r else ("" if prefix else "-")


def mcap_lines(info: dict[str, Any]) -> list[str]:
    """The listing of an MCAP file: its topics, each with its fields."""
    out = []
    for topic, t in info["topics"].items():
        out.append(f"topic {topic}  schema {t['schema']} ({t['schema_encoding']})  encoding "
                   f"{t['message_encoding']}  messages {t['messages']}  rate {_rate(t['rate_hz'])}  span "
                   f"{t['span_s']:.6g} s")
        if t["error"]:
            out.append(f"    cannot decode: {t['error']}")
        out += [f"    {fld['path']}" + (f"  (length {fld['length']})" if fld["length"] else "") for fld in t["fields"]]
    return out


def mdf_lines(info: dict[str, Any]) -> list[str]:
    """The listing of an MDF4 file: its channel groups, each with its fields."""
    out = []
    for g in info["groups"]:
        out.append(f"group {g['group']}  samples {g['samples']}  rate {_rate(g['rate_hz'])}  span {g['span_s']:.6g} s")
        out += [f"    {c['name']}" + (f"  [{c['unit']}]" if c["unit"] else "") for c in g["channels"]]
    return out


def tdms_lines(info: dict[str, Any]) -> list[str]:
    """The listing of a TDMS file: its groups, each with its fields."""
    out = []
    for g in info["groups"]:
        out.append(f"group {g['group']}")
        out += [f"    {c['name']}  samples {c['samples']}{_rate(c['rate_hz'], '  rate ')}"
                + (f"  [{c['unit']}]" if c["unit"] else "") for c in g["channels"]]
    return out


def hdf5_lines(info: dict[str, Any]) -> list[str]:
    """The listing of an HDF5 file: its groups, each with its fields."""
    out = []
    for name, g in info["groups"].items():
        out.append(f"group {name}{_rate(g.get('rate_hz'), '  rate ')}")
        out += [f"    {d['name']}  {d['dtype']} {d['shape']}" + (f"  [{d['unit']}]" if d["unit"] else "")
                for d in g["datasets"]]
    return out


def csv_lines(info: dict[str, Any]) -> list[str]:
    """The listing of a CSV file: its columns, each with its fields."""
    out = [f"rows {info['rows']}, time column {info['time_column']}"]
    out += [f"    {c['name']}  samples {c['samples']}{_rate(c.get('rate_hz'), '  rate ')}" for c in info["columns"]]
    return out


def inspect_lines(info: dict[str, Any]) -> list[str]:
    """The listing of a log, first line ``FILE: FORMAT``."""
    from pipeline.io.formats import log_format

    body = log_format(info["format"]).function("printer")(info)
    return [f"{info['file']}: {info['format']}", *body]
