"""The FRF file of one chirp test (``processed/NAME/frf/<id>.h5``; layout in ``docs/processed-format.md``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py

from pipeline import __version__
from pipeline.errors import FormatError
from pipeline.io.atomic import atomic_path
from pipeline.io.h5guard import open_checked
from pipeline.signals.frfest import FrfResult


def write_frf(path: Path, r: FrfResult, source_sha256: str) -> Path:
    """Write an FRF result as HDF5 (atomically)."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w", track_order=True) as f:
        f.attrs.update({"benchcal_file": "frf", "tool_version": __version__, "test_id": r.test_id, "kind": r.kind,
                        "input": r.input, "nperseg": r.nperseg, "n_segments": r.n_segments,
                        "settings_json": json.dumps(r.settings, sort_keys=True), "source_sha256": source_sha256})
        f.create_dataset("freq", data=r.freq).attrs["unit"] = "Hz"
        f.create_dataset("Puu", data=r.Puu)
        for i, name in enumerate(r.names):
            g = f.create_group(name)
            g.attrs.update({"input": r.input, "output": r.outputs[i], "band_low_hz": r.band[i, 0],
                            "band_high_hz": r.band[i, 1]})
            g.create_dataset("H", data=r.H[i])
            g.create_dataset("coherence", data=r.coherence[i])
            g.create_dataset("valid", data=r.valid[i])
            g.create_dataset("model", data=r.model[i])
            g.create_dataset("Pyy", data=r.Pyy[i])
            if r.sigma is not None:
                g.create_dataset("sigma", data=r.sigma[i])
    return Path(path)


def read_frf(path: Path) -> dict[str, dict[str, Any]]:
    """The FRFs of a file written by :func:`write_frf`, by name.

    Each holds freq, H, coherence, valid, model, band, sigma, and the auto-spectra Puu of the input and Pyy of
    the output.
    """
    try:
        with open_checked(path) as f:
            if f.attrs.get("benchcal_file") != "frf":
                msg = f"{path}: not a benchcal FRF file"
                raise FormatError(msg)
            freq = f["freq"][...]
            puu = f["Puu"][...] if "Puu" in f else None
            out = {}
            for name, g in f.items():
                if isinstance(g, h5py.Group):
                    out[name] = {"freq": freq, "H": g["H"][...], "coherence": g["coherence"][...],
                                 "valid": g["valid"][...], "model": g["model"][...],
                                 "band": (float(g.attrs["band_low_hz"]), float(g.attrs["band_high_hz"])),
                                 "input": str(g.attrs["input"]), "output": str(g.attrs["output"]),
                                 "sigma": g["sigma"][...] if "sigma" in g else None,
                                 "Puu": puu, "Pyy": g["Pyy"][...] if "Pyy" in g else None}
            return out
    except (OSError, KeyError, ValueError, TypeError) as err:
        if isinstance(err, FormatError):
            raise
        msg = f"{path}: cannot read the FRF file: {type(err).__name__}: {err}"
        raise FormatError(msg) from None
