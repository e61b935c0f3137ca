"""The campaign store: the one owner of a campaign's processed and report layout.

``processed/NAME/`` (documented in ``docs/processed-format.md``) and ``reports/NAME/``: every path of the
layout is spelled here and only here, with typed loads and saves for each result kind.  The stages,
the runner and the report ask the store; nothing outside :mod:`pipeline.io` opens, globs or stats a file
of a campaign.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline import __version__
from pipeline.errors import BenchcalError, ConfigError, FormatError
from pipeline.io.atomic import atomic_path, write_text_atomic
from pipeline.io.catalogue import artifact, path_of
from pipeline.io.fingerprint import files_under
from pipeline.io.guard import check_name, inside
from pipeline.io.results import (
    read_arrays_h5,
    read_csv_rows,
    read_h5_attrs,
    write_arrays_h5,
    write_csv_rows,
    write_json,
)
from pipeline.io.tables import to_json

if TYPE_CHECKING:                 # the store is imported by every command: its heavy readers load on first use
    from pipeline.model.bench import Bench
    from pipeline.model.drive import Drive
    from pipeline.model.params import BenchParameters
    from pipeline.records import TestRecord
    from pipeline.signals.frfest import FrfResult


@dataclass(frozen=True)
class CampaignStore:
    """Where one campaign's raw logs, processed results and report live, and how each is read and written.

    Attributes
    ----------
    name : str
        The campaign's name (its raw folder's name).
    raw : Path
        ``raw/NAME``: the manifest and the logs.
    processed : Path
        ``processed/NAME``: the results of the stages.
    report : Path
        ``reports/NAME``: the HTML and PDF report.
    """

    name: str
    raw: Path
    processed: Path
    report: Path

    @classmethod
    def at(cls, raw: Path, processed_root: Path = Path("processed"), reports_root: Path = Path("reports")
           ) -> CampaignStore:
        """The store of the raw campaign folder ``raw`` (its name is the folder's name)."""
        raw = Path(raw)
        name = check_name(raw.name if raw.name not in ("", ".", "..") else raw.resolve().name, "campaign name")
        return cls(name, raw, Path(processed_root) / name, Path(reports_root) / name)

    @classmethod
    def of_processed(cls, processed: Path, report: Path | None = None) -> CampaignStore:
        """The store of a processed campaign folder (``processed/NAME``); the report defaults to ``reports/NAME``."""
        processed = Path(processed)
        name = processed.name if processed.name not in ("", ".", "..") else processed.resolve().name
        check_name(name, "campaign name")
        return cls(name, Path("raw") / name, processed,
                   Path(report) if report is not None else Path("reports") / name)

    # ---- layout -------------------------------------------------------------------------------------
    def _p(self, *parts: str) -> Path:
        """``processed/NAME/parts...``, refused if it resolves outside the campaign's processed folder.

        A symlink planted in a processed folder someone sent would otherwise be read or written through.
        """
        return inside(self.processed, self.processed.joinpath(*parts))

    def _file(self, name: str, index: int = 0) -> Path:
        """The ``index``-th file of an artifact (its catalogue entry), checked to lie inside its root."""
        root = {"raw": self.raw, "processed": self.processed, "report": self.report}[artifact(name).root]
        return inside(root, root.joinpath(*path_of(name, index)))

    def _per_test(self, name: str, test_id: str) -> Path:
        """A per-test artifact's file of ``test_id`` (the catalogue's ``folder/*.suffix``)."""
        *folder, pattern = path_of(name)
        return self._p(*folder, f"{check_name(test_id, 'test id')}{pattern.lstrip('*')}")

    @property
    def tests_dir(self) -> Path:
        """``tests/``: one HDF5 file per ingested test."""
        return self._p(*path_of("tests")[:-1])

    def test_path(self, test_id: str) -> Path:
        """The ingested test's file."""
        return self._per_test("tests", test_id)

    def frf_path(self, test_id: str) -> Path:
        """The chirp test's FRF file."""
        return self._per_test("frf", test_id)

    @property
    def bench_path(self) -> Path:
        """``bench.toml``: the bench parameters the manifest names, copied by ingest."""
        return self._file("logger", 1)

    @property
    def logger_path(self) -> Path:
        """``logger.json``: what ingest kept of the manifest's [logger], [campaign] and [channels]."""
        return self._file("logger", 0)

    @property
    def identified_path(self) -> Path:
        """``model/identified.toml``: the fitted bench parameter file."""
        return self.folder("model") / "identified.toml"

    @property
    def fit_path(self) -> Path:
        """``model/fit.h5``: the fit's values, intervals and per-FRF curves."""
        return self.folder("model") / "fit.h5"

    @property
    def steps_path(self) -> Path:
        """``steps.json``: the step metrics."""
        return self._file("steps")

    @property
    def validation_path(self) -> Path:
        """``validation.h5``: measured against the model."""
        return self._file("validation", 0)

    @property
    def validation_summary_path(self) -> Path:
        """``validation.json``: the validation's summary tables, beside ``validation.h5`` (read without h5py)."""
        return self._file("validation", 1)

    @property
    def run_path(self) -> Path:
        """``run.json``: what the last ``benchcal run`` did."""
        return self._file("run")

    @property
    def meta_dir(self) -> Path:
        """``.benchcal/``: the runner's state and lock."""
        return self._p(".benchcal")

    @property
    def lock_path(self) -> Path:
        """The runner's lock of this campaign."""
        return self.meta_dir / "lock"

    @property
    def state_path(self) -> Path:
        """The runner's state: fingerprints, outputs and content hashes of each stage."""
        return self.meta_dir / "state.json"

    def folder(self, name: str) -> Path:
        """The folder of a folder-shaped artifact (``model``, ``modal``, ``sensitivity``, ``tuning``, ``hil``)."""
        return self._p(*path_of(name))

    @property
    def tuning_path(self) -> Path:
        """``tuning/tuning.json``: the calibration's document."""
        return self.folder("tuning") / "tuning.json"

    @property
    def gains_table_path(self) -> Path:
        """``gains.csv``: the gains to set on the drive, per gear pair (units in ``gains.json``)."""
        return self._file("recommendation", 1)

    @property
    def html_path(self) -> Path:
        """The report's HTML page."""
        return self._file("report", 0)

    @property
    def pdf_path(self) -> Path:
        """The report's PDF."""
        return self._file("report", 1)

    # ---- listings -----------------------------------------------------------------------------------
    def is_raw_campaign(self) -> bool:
        """Whether the raw folder holds a manifest."""
        return (self.raw / "campaign.toml").is_file()

    def test_ids(self) -> list[str]:
        """The ingested tests, by id (sorted)."""
        return [p.stem for p in sorted(self.tests_dir.glob("*.h5"))]

    def require_tests(self) -> list[str]:
        """:meth:`test_ids`, or a one-line error when nothing was ingested."""
        if not self.tests_dir.is_dir():
            msg = f"{self.processed}: not a processed campaign (no tests/; run 'benchcal ingest' first)"
            raise ConfigError(msg)
        ids = self.test_ids()
        if not ids:
            msg = f"{self.processed}: no ingested tests (run 'benchcal ingest' first)"
            raise ConfigError(msg)
        return ids

    def frf_ids(self) -> list[str]:
        """The tests with an FRF file (sorted)."""
        return [p.stem for p in self.files("frf")]

    def files(self, name: str) -> list[Path]:
        """The files of an artifact (:data:`~pipeline.io.catalogue.ARTIFACTS`) as they are now.

        Each of its catalogue paths in turn (a folder's files sorted): what the runner fingerprints.
        """
        out: list[Path] = []
        for i, spec in enumerate(artifact(name).paths):
            parts = path_of(name, i)
            if spec.endswith("/") or not parts:
                out += files_under(self._file(name, i))
            elif "*" in parts[-1]:
                out += files_under(self._file(name, i).parent, parts[-1])
            elif self._file(name, i).is_file():
                out.append(self._file(name, i))
        return out

    def owned(self, name: str) -> list[Path]:
        """The paths a stage that writes an artifact owns (folders or files), stale files of which it removes."""
        return [self._file(name, i).parent if "*" in spec else self._file(name, i)
                for i, spec in enumerate(artifact(name).paths)]

    # ---- bench parameters: one policy ----------------------------------------------------------------
    def prior_params_file(self) -> Path | None:
        """The parameters the campaign declares (``bench.toml``), or None for Table 1.

        Every parameter and drive of the paper's bench comes from here.

        Raises
        ------
        ConfigError
            The campaign runs on a described bench (:meth:`described_bench`), which Table 1's parameters do
            not model: a stage that needs them models the paper's bench only so far.
        """
        bench = self.described_bench()
        if bench is not None:
            from pipeline.errors import ConfigError

            msg = (f"campaign {self.name!r} runs on the described bench {bench.name!r}: this stage models the "
                   "paper's bench (Eq. 1) only so far; ingest, frf, fit, tune and report take any bench "
                   "(docs/bench-format.md)")
            raise ConfigError(msg)
        return self.bench_path if self.bench_path.is_file() else None

    def prior_drive(self) -> Drive:
        """The M2 drive the campaign declares: ``bench.toml``'s ``[drive]``, else the ideal drive of Eq. 6.

        The tests ran through it: the FRF stage's model and the fit see the closed-loop chirps through it.
        """
        from pipeline.io.config import load_drive

        return load_drive(None, self.prior_params_file())

    def drive(self) -> Drive:
        """The campaign's best drive model: ``identified.toml``'s ``[drive]``, else :meth:`prior_drive`.

        The fit writes the drive there with what it identified (``fit --drive-params``).
        """
        from pipeline.io.config import load_drive, read_toml

        if self.identified_path.is_file() and "drive" in read_toml(self.identified_path):
            return load_drive(None, self.identified_path)
        return self.prior_drive()

    def prior_params(self) -> BenchParameters:
        """The parameters the campaign declares: the FRF stage's model and the fit's start."""
        from pipeline.io.config import load_params

        return load_params(self.prior_params_file())

    def model_params_file(self) -> Path | None:
        """The campaign's best model: ``model/identified.toml`` once the fit has run, else :meth:`prior_params_file`."""
        return self.identified_path if self.identified_path.is_file() else self.prior_params_file()

    def model_params(self) -> BenchParameters:
        """The parameters of :meth:`model_params_file` (Table 1 without a file)."""
        from pipeline.io.config import load_params

        return load_params(self.model_params_file())

    def params_source(self, params_file: Path | None) -> str:
        """How a parameter file is named in results: relative to the campaign when inside it, Table 1 for None."""
        if params_file is None:
            return "Table 1"
        pf, root = Path(params_file).resolve(), self.processed.resolve()
        return pf.relative_to(root).as_posix() if pf.is_relative_to(root) else str(params_file)

    # ---- ingest -------------------------------------------------------------------------------------
    def save_campaign_info(self, doc: dict[str, Any], bench_file: Path | None, *,
                           log_start_utc: str | None = None) -> list[Path]:
        """Keep what later stages need of the manifest (``logger.json``) and its bench file (``bench.toml``).

        ``log_start_utc``: when the earliest log's recording started, as the files record it (ISO 8601 UTC).
        """
        out = []
        if bench_file is not None:
            out.append(write_text_atomic(self.bench_path, Path(bench_file).read_text()))
        logger = doc.get("logger", {})
        out.append(write_text_atomic(self.logger_path, json.dumps(
            {"input_hold_hz": logger.get("input_hold_hz"), "campaign": doc.get("campaign", {}),
             "channels": doc.get("channels", {}), "log_start_utc": log_start_utc}, sort_keys=True) + "\n"))
        return out

    def logger_info(self) -> dict[str, Any]:
        """What ingest kept of the manifest (``logger.json``), or {} before ingest."""
        return json.loads(self.logger_path.read_text()) if self.logger_path.is_file() else {}

    def bench_model(self) -> str:
        """The bench description the raw manifest names (``campaign.bench_model``; default ``paper-dct-mt``).

        Read as written, and the default where the manifest cannot be read: ingest checks it and says what is
        wrong (:func:`pipeline.io.manifest.campaign_bench`).
        """
        from pipeline.errors import BenchcalError
        from pipeline.io.benchfile import DEFAULT_BENCH
        from pipeline.io.manifest import MANIFEST_NAME
        from pipeline.io.tomlfile import read_toml

        path = self.raw / MANIFEST_NAME
        try:
            doc = read_toml(path) if path.is_file() else {}
        except BenchcalError:
            return DEFAULT_BENCH
        campaign = doc.get("campaign")
        name = campaign.get("bench_model") if isinstance(campaign, dict) else None
        return str(name) if name else DEFAULT_BENCH

    def described_bench(self) -> Bench | None:
        """The described bench the campaign runs on (``logger.json``'s ``campaign.bench_model``); None: the paper's.

        Raises
        ------
        ConfigError
            A name that is not a shipped description.
        """
        from pipeline.io.benchfile import DEFAULT_BENCH

        name = self.logger_info().get("campaign", {}).get("bench_model") or DEFAULT_BENCH
        if name == DEFAULT_BENCH:                    # the paper's: no description is loaded (nor its modules)
            return None
        from pipeline.errors import ConfigError
        from pipeline.io.benchfile import load_bench, shipped_benches

        if name not in shipped_benches():            # a name, never a path (ingest checked the manifest's)
            msg = f"{self.logger_path}: campaign.bench_model: expected a shipped bench description, got {name!r}"
            raise ConfigError(msg)
        return load_bench(str(name))

    def save_test(self, rec: TestRecord) -> Path:
        """Write an ingested test."""
        from pipeline.io.store import write_test_record

        return write_test_record(self.test_path(rec.test_id), rec)

    def load_test(self, test_id: str) -> TestRecord:
        """An ingested test with its signals."""
        from pipeline.io.store import read_test_record

        return read_test_record(self.test_path(test_id))

    def load_entry(self, test_id: str) -> dict[str, Any]:
        """An ingested test's manifest entry, without its signals."""
        from pipeline.io.store import read_test_entry

        return read_test_entry(self.test_path(test_id))

    def entries(self) -> list[dict[str, Any]]:
        """The manifest entries of the readable ingested tests."""
        out = []
        for tid in self.test_ids():
            try:
                out.append(self.load_entry(tid))
            except BenchcalError:
                continue
        return out

    def load_provenance(self, test_id: str) -> dict[str, Any]:
        """An ingested test's provenance (source file, its SHA-256, settings: a mapping where it was stored as JSON)."""
        from pipeline.io.store import read_test_provenance

        prov = read_test_provenance(self.test_path(test_id))
        if isinstance(prov.get("settings"), str):
            try:
                prov["settings"] = json.loads(prov["settings"])
            except ValueError:
                pass                                   # kept as the text it is
        return prov

    def iter_tests(self) -> Iterator[tuple[str, TestRecord | BenchcalError]]:
        """Every ingested test by id, loaded, or the error that kept it from loading."""
        for tid in self.require_tests():
            try:
                yield tid, self.load_test(tid)
            except BenchcalError as err:
                yield tid, err

    # ---- frf ----------------------------------------------------------------------------------------
    def save_frf(self, r: FrfResult, source_sha256: str) -> Path:
        """Write one test's FRFs."""
        from pipeline.io.frffile import write_frf

        return write_frf(self.frf_path(r.test_id), r, source_sha256)

    def load_frf(self, test_id: str) -> dict[str, dict[str, Any]]:
        """One test's FRFs by name (freq, H, coherence, valid, model, band, input, output, sigma)."""
        from pipeline.io.frffile import read_frf

        return read_frf(self.frf_path(test_id))

    def frf_settings(self, test_id: str) -> dict[str, Any]:
        """The settings one test's FRFs were estimated with."""
        return json.loads(read_h5_attrs(self.frf_path(test_id)).get("settings_json", "{}"))

    def frf_segments(self, test_id: str) -> dict[str, int]:
        """The segment length [samples] and the number of averages one test's FRF estimate used ({} unknown)."""
        attrs = read_h5_attrs(self.frf_path(test_id))
        if "nperseg" not in attrs:
            return {}
        return {"nperseg": int(attrs["nperseg"]), "n_segments": int(attrs.get("n_segments", 0))}

    # ---- steps, fit, validation ---------------------------------------------------------------------
    def save_steps(self, doc: dict[str, Any]) -> Path:
        """Write ``steps.json``."""
        return write_text_atomic(self.steps_path, to_json(doc))

    def load_steps(self) -> dict[str, Any] | None:
        """The step metrics (``steps.json``), or None before the steps stage."""
        return self._json(self.steps_path)

    def save_fit(self, params: BenchParameters, arrays: dict[str, np.ndarray], attrs: dict[str, Any],
                 comments: dict[str, str] | None = None, drive: Drive | None = None) -> tuple[Path, Path]:
        """Write ``model/identified.toml`` and ``model/fit.h5``.

        ``identified.toml`` has a comment above each key in ``comments``, and the ``drive``'s ``[drive]``
        section after the parameters when it is not ideal.
        """
        from pipeline.io.config import drive_to_toml, params_to_toml

        text = params_to_toml(params, comments) + (drive_to_toml(drive, comments) if drive is not None else "")
        toml = write_text_atomic(self.identified_path, text)
        return toml, write_arrays_h5(self.fit_path, arrays, attrs)

    def identified_values(self) -> dict[str, float]:
        """A described bench's fitted values (``identified.toml``'s ``[values]``), or {} before the fit."""
        from pipeline.io.config import identified_values

        return identified_values(self.identified_path) if self.identified_path.is_file() else {}

    def save_bench_fit(self, bench_model: str, values: dict[str, float], comments: dict[str, str],
                       arrays: dict[str, np.ndarray], attrs: dict[str, Any]) -> tuple[Path, Path]:
        """Write a described bench's fit: ``model/identified.toml`` (its values) and ``model/fit.h5``."""
        from pipeline.io.config import bench_values_to_toml

        toml = write_text_atomic(self.identified_path, bench_values_to_toml(bench_model, values, comments))
        return toml, write_arrays_h5(self.fit_path, arrays, attrs)

    def load_fit(self) -> tuple[dict[str, Any], dict[str, Any]] | None:
        """The fit's arrays and attributes (JSON ones decoded: ``per_frf``, ``starts``, ``drive_prior``), or None."""
        if not self.fit_path.is_file():
            return None
        arrays, attrs = read_arrays_h5(self.fit_path)
        check_fit(arrays, attrs, self.fit_path)
        for key, empty in (("per_frf", "[]"), ("starts", "[]"), ("drive_prior", "{}")):
            try:
                attrs[key] = json.loads(attrs.get(f"{key}_json", empty))
            except (TypeError, json.JSONDecodeError) as err:
                msg = f"{self.fit_path}: attribute {key}_json is not JSON: {err}"
                raise FormatError(msg) from None
        return arrays, attrs

    def save_validation(self, arrays: dict[str, np.ndarray], summary: dict[str, Any]) -> Path:
        """Write ``validation.h5`` (the summary as strict JSON: NaN and infinities as null) and ``validation.json``.

        The summary is also a file of its own, so that the verdict of a rerun with nothing to do reads it
        without importing h5py (a tenth of that run's time).
        """
        text = to_json(summary)
        path = write_arrays_h5(self.validation_path, arrays, {"benchcal_file": "validation",
                                                              "tool_version": __version__, "summary_json": text})
        write_text_atomic(self.validation_summary_path, text)
        return path

    def load_validation(self) -> dict[str, Any] | None:
        """The validation's summary tables, or None before validation."""
        if not self.validation_path.is_file():
            return None
        summary = self.validation_summary_path
        # written after validation.h5: an older one is another run's (the stage stopped between the two)
        if summary.is_file() and summary.stat().st_mtime_ns >= self.validation_path.stat().st_mtime_ns:
            try:
                return dict(json.loads(summary.read_text(encoding="utf-8")))
            except (OSError, ValueError, TypeError):
                pass                         # unreadable: the copy in validation.h5 says the same
        return json.loads(read_h5_attrs(self.validation_path, kind="validation")["summary_json"])

    def load_validation_arrays(self) -> dict[str, Any]:
        """The validation's arrays ({} before validation)."""
        if not self.validation_path.is_file():
            return {}
        return read_arrays_h5(self.validation_path, kind="validation")[0]

    def save_doc(self, name: str, doc: dict[str, Any]) -> Path:
        """Write the JSON document of a one-file artifact (``verdict``, or a new stage's), atomically."""
        return write_text_atomic(self._file(name), to_json(doc))

    def load_doc(self, name: str) -> dict[str, Any] | None:
        """The JSON document of a one-file artifact, or None before its stage has run."""
        return self._json(self._file(name))

    def save_verdict(self, doc: dict[str, Any]) -> Path:
        """Write ``verdict.json`` (:func:`pipeline.validate.verdict.campaign_verdict`)."""
        return self.save_doc("verdict", doc)

    def load_verdict(self) -> dict[str, Any] | None:
        """The campaign's verdict, or None before the verdict stage."""
        return self.load_doc("verdict")

    def verdict(self) -> dict[str, Any]:
        """The campaign's verdict: the stored one (``verdict.json``), else derived from what is stored.

        Where the verdict stage has not run (a campaign processed stage by stage, or by an older benchcal),
        the same derivation (:func:`pipeline.validate.verdict.campaign_verdict`) on the stored validation and
        calibration, not stored.
        """
        stored = self.load_verdict()
        if stored is not None:
            return stored
        from pipeline.validate.verdict import campaign_verdict

        return campaign_verdict(self.load_validation(), self.load_tuning())

    # ---- analyses -----------------------------------------------------------------------------------
    def load_modal_rows(self) -> list[dict[str, Any]] | None:
        """The modal table (numbers as floats), or None before the modal stage."""
        path = self.folder("modal") / "modal.csv"
        if not path.is_file():
            return None
        rows: list[dict[str, Any]] = list(read_csv_rows(path))
        for r in rows:
            for k in ("f_damped_hz", "f_natural_hz", "damping_ratio", "mac"):
                r[k] = float(r[k]) if r.get(k) not in (None, "") else None
        return rows

    def load_sensitivity(self) -> tuple[dict[str, Any], dict[str, Any]] | None:
        """The sensitivity curves and metrics, or None before the sensitivity stage."""
        path = self.folder("sensitivity") / "sensitivity.h5"
        if not path.is_file():
            return None
        doc = self._json(self.folder("sensitivity") / "sensitivity.json") or {}
        return read_arrays_h5(path, kind="sensitivity")[0], doc

    def load_tuning(self) -> dict[str, Any] | None:
        """The calibration's document (its gains checked: :func:`check_tuning`), or None before tuning."""
        path = self.tuning_path
        doc = self._json(path)
        if doc is not None:
            check_tuning(doc, path)
        return doc

    def tuning_drive(self) -> Drive:
        """The drive the calibration was made for: ``tuning.json``'s ``drive`` (ideal if it names none)."""
        from pipeline.model.drive import Drive

        doc = self.load_tuning() or {}
        return Drive.from_mapping(doc.get("drive", {}), source=str(self.folder("tuning") / "tuning.json"))

    def load_tuning_curves(self) -> dict[str, Any] | None:
        """The closed-loop FRFs with the current and recommended gains, or None."""
        path = self.folder("tuning") / "tuning_curves.h5"
        return read_arrays_h5(path, kind="tuning_curves")[0] if path.is_file() else None

    def load_tuning_grid(self) -> dict[str, Any] | None:
        """The calibration's grid and worst margins, or None."""
        path = self.folder("tuning") / "tuning_grid.h5"
        return read_arrays_h5(path)[0] if path.is_file() else None

    def save_hil_compare(self, doc: dict[str, Any], rows: list[dict[str, Any]], columns: list[str],
                         arrays: dict[str, np.ndarray]) -> list[Path]:
        """The HiL comparison: ``hil/hil_compare.json`` (metrics and units), ``.csv`` and ``.h5`` (time histories)."""
        folder = self.folder("hil")
        return [write_json(folder / "hil_compare.json", doc), write_csv_rows(folder / "hil_compare.csv", rows, columns),
                write_arrays_h5(folder / "hil_compare.h5", arrays, {"benchcal_file": "hil_compare"})]

    def load_hil_compare(self) -> tuple[dict[str, Any], dict[str, Any]] | None:
        """The HiL comparison's document and time histories, or None before the stage."""
        doc = self._json(self.folder("hil") / "hil_compare.json")
        if doc is None:
            return None
        return doc, read_arrays_h5(self.folder("hil") / "hil_compare.h5", kind="hil_compare")[0]

    def load_hil_summary(self) -> dict[str, Any] | None:
        """The HiL comparison's document alone (``hil/hil_compare.json``), or None before the stage."""
        return self._json(self.folder("hil") / "hil_compare.json")

    def save_recommendation(self, doc: dict[str, Any]) -> list[Path]:
        """Write ``recommendation.json`` and its tables (:func:`pipeline.io.analyses.save_recommendation`)."""
        from pipeline.io.analyses import save_recommendation

        return save_recommendation(self._file("recommendation").parent, doc)

    def load_recommendation(self) -> dict[str, Any] | None:
        """The campaign's recommendation (``recommendation.json``), or None before the recommend stage."""
        return self.load_doc("recommendation")

    def recommendation(self) -> dict[str, Any]:
        """The campaign's recommendation: the stored one, else derived from what is stored (not stored).

        As :meth:`verdict`: a campaign processed stage by stage, or by an older benchcal, gets the same
        derivation (:func:`pipeline.validate.recommend.recommendation`) on its stored results.
        """
        stored = self.load_recommendation()
        if stored is not None:
            return stored
        from pipeline.validate.recommend import recommendation

        return recommendation(self.load_tuning(), self.load_validation(), self.load_hil_summary())

    def load_run(self) -> dict[str, Any] | None:
        """What the last run did (``run.json``), or None."""
        return self._json(self.run_path)

    def save_run(self, doc: dict[str, Any]) -> Path:
        """Write ``run.json``."""
        return write_text_atomic(self.run_path, json.dumps(doc, indent=1, sort_keys=True) + "\n")

    def save_report(self, html: str, write_pdf: Any) -> tuple[Path, Path, int]:
        """Write the report's HTML and its PDF (``write_pdf(path) -> pages``), each atomically."""
        html_path = write_text_atomic(self.html_path, html)
        with atomic_path(self.pdf_path) as tmp:
            pages = int(write_pdf(tmp))
        return html_path, self.pdf_path, pages

    def has_report(self) -> bool:
        """Whether the report's HTML exists."""
        return self.html_path.is_file()

    @staticmethod
    def _json(path: Path) -> dict[str, Any] | None:
        if not path.is_file():
            return None
        try:
            doc = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            msg = f"{path}: cannot read: {err}"
            raise FormatError(msg) from None
        if not isinstance(doc, dict):
            msg = f"{path}: cannot read: expected a JSON object, got {type(doc).__name__}"
            raise FormatError(msg)
        return doc


def _finite(v: Any) -> bool:
    import math

    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _check_gains(g: Any, path: Path, key: str) -> None:
    if not isinstance(g, dict):
        msg = f"{path}: key {key!r}: expected a table of kp, ki, kd, tf, got {type(g).__name__}"
        raise FormatError(msg)
    for k in ("kp", "ki", "kd", "tf"):
        v: Any = g.get(k)
        if not _finite(v) or float(v) < 0 or (k == "tf" and v == 0):
            msg = f"{path}: key '{key}.{k}': expected a finite number {'> 0' if k == 'tf' else '>= 0'}, got {v!r}"
            raise FormatError(msg)


def check_tuning(doc: dict[str, Any], path: Path) -> None:
    """Refuse a tuning result whose gains are missing, not numbers, NaN or out of range (naming the key).

    Raises
    ------
    FormatError
        ``gains`` is not a table of pairs, or a pair's ``kp``, ``ki``, ``kd``, ``tf`` (or a ``current`` pair's
        ``gains``) is not a finite number in range.
    """
    gains = doc.get("gains", {})
    if not isinstance(gains, dict):
        msg = f"{path}: key 'gains': expected a table of gear pairs, got {type(gains).__name__}"
        raise FormatError(msg)
    for pair, g in gains.items():
        _check_gains(g, path, f"gains.{pair}")
    current = doc.get("current", {})
    if not isinstance(current, dict):
        msg = f"{path}: key 'current': expected a table of gear pairs, got {type(current).__name__}"
        raise FormatError(msg)
    for pair, c in current.items():
        _check_gains(c.get("gains") if isinstance(c, dict) else c, path, f"current.{pair}.gains")
    selections = doc.get("selections", [])             # a described bench's (pipeline.tune.benchtune)
    if not isinstance(selections, list) or not all(isinstance(x, dict) for x in selections):
        msg = f"{path}: key 'selections': expected a list of tables"
        raise FormatError(msg)
    for i, sel in enumerate(selections):
        _check_gains(sel.get("gains"), path, f"selections[{i}].gains")
        cur = sel.get("current")
        if not (isinstance(cur, dict) and isinstance(cur.get("passes"), bool) and isinstance(cur.get("failing"), list)
                and isinstance(sel.get("passes"), bool) and isinstance(sel.get("worst_margin"), int | float)):
            msg = f"{path}: selections[{i}]: expected passes, worst_margin and current.passes, current.failing"
            raise FormatError(msg)


def check_fit(arrays: dict[str, Any], attrs: dict[str, Any], path: Path) -> None:
    """Refuse a ``fit.h5`` that cannot be a fit's result.

    Its values and intervals missing, values that are not finite and >= 0, or arrays whose lengths disagree
    with its free parameters.
    """
    names = [n for n in str(attrs.get("free", "")).split(",") if n.strip()]
    for key in ("values", "ci_low", "ci_high"):
        if key not in arrays:
            msg = f"{path}: no dataset {key!r} (a truncated or foreign fit file)"
            raise FormatError(msg)
        if np.shape(arrays[key]) != (len(names),):
            msg = f"{path}: dataset {key!r} has shape {np.shape(arrays[key])}, the fit frees {len(names)} parameters"
            raise FormatError(msg)
    values = np.asarray(arrays["values"], dtype=float)
    if not names or not np.all(np.isfinite(values)) or np.any(values < 0):
        msg = f"{path}: dataset 'values' must hold a finite value >= 0 per free parameter, got {values.tolist()}"
        raise FormatError(msg)
