"""The batch runner: every patient of a cohort, on one machine (processes) or on Dask.

Each patient is processed independently by :func:`process_patient`, which never raises for bad
input: a patient that cannot be processed comes back with its errors, so a cohort never loses a
patient silently (CONVENTIONS.md section 5).
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from fcr_clinic.analysis.levels import LEVEL_COLUMNS, AnalysisSettings
from fcr_clinic.analysis.patient import PatientInput
from fcr_clinic.cohort.discovery import Cohort
from fcr_clinic.errors import FcrClinicError, InputError, OptionalDependencyError, UsageError
from fcr_clinic.files import write_table

ERROR_COLUMNS = ("patient_id", "file", "message")


@dataclass(frozen=True)
class RunOptions:
    """How to run a cohort: thresholds, outputs, parallelism."""

    settings: AnalysisSettings = AnalysisSettings()
    write_reports: bool = True
    show_identifiers: bool = False
    jobs: int = 1
    engine: str = "local"  # 'local' or 'dask'
    dask_scheduler: str | None = None  # address of an existing Dask scheduler
    progress: bool = True


@dataclass(frozen=True)
class PatientOutcome:
    """What one patient produced: level rows, or the errors that stopped it."""

    patient_id: str
    rows: list[dict] = field(default_factory=list)
    metadata: dict[str, Any] = field(default_factory=dict)
    errors: list[tuple[str, str]] = field(default_factory=list)  # (file, message): stopped the patient
    warnings: list[str] = field(default_factory=list)
    unprocessed_files: list[tuple[str, str]] = field(default_factory=list)  # (file, message): e.g. a bad image

    @property
    def processed(self) -> bool:
        """True when at least one level has numbers."""
        return not self.errors and any(row["status"] != "failed" for row in self.rows)


@dataclass(frozen=True)
class CohortResult:
    """All outcomes, in cohort order, and the files written."""

    outcomes: list[PatientOutcome]
    files: list[Path]

    @property
    def rows(self) -> list[dict]:
        return [row for outcome in self.outcomes for row in outcome.rows]

    @property
    def errors(self) -> list[dict]:
        """errors.csv rows: every patient or file that could not be processed."""
        return [{"patient_id": o.patient_id, "file": f, "message": m}
                for o in self.outcomes for f, m in o.errors + o.unprocessed_files]

    @property
    def n_processed(self) -> int:
        return sum(o.processed for o in self.outcomes)


def process_patient(patient: PatientInput, out_dir: str | Path, options: RunOptions) -> PatientOutcome:
    """Analyse one patient and write its outputs; bad input is returned as errors, never raised."""
    from fcr_clinic.analysis.outputs import clear_patient_outputs, write_patient_tables
    from fcr_clinic.analysis.patient import analyze_patient

    try:
        clear_patient_outputs(Path(out_dir) / patient.patient_id)  # never leave a previous run's numbers
        result = analyze_patient(patient, options.settings)
        write_patient_tables(result, out_dir)
        warnings = [str(w) for w in result.warnings]
        if options.write_reports:
            try:
                from fcr_clinic.report import write_patient_report

                write_patient_report(result, out_dir, show_identifiers=options.show_identifiers)
            except Exception as exc:  # a report failure must not lose the patient's numbers
                warnings.append(f"report not written: {type(exc).__name__}: {exc}")
        unprocessed = [(str(image.path), f"image not used: {image.problem}")
                       for image in result.images.values() if image.problem]
        if all(level.status == "failed" for level in result.levels):
            unprocessed.append((str(patient.landmarks), "no level could be computed: "
                                + "; ".join(f"{lv.level}: {lv.message}" for lv in result.levels)))
        return PatientOutcome(patient.patient_id, rows=result.rows(), metadata=result.metadata, warnings=warnings,
                              unprocessed_files=unprocessed)
    except InputError as exc:
        return PatientOutcome(patient.patient_id, metadata=patient.metadata,
                              errors=[(p.file, p.without_file()) for p in exc.problems])
    except FcrClinicError as exc:
        return PatientOutcome(patient.patient_id, metadata=patient.metadata, errors=[(str(patient.landmarks), str(exc))])
    except OSError as exc:  # permissions, disk full...: say whether an input or an output was concerned
        where = Path(exc.filename) if exc.filename else Path(out_dir)
        writing = Path(out_dir).resolve() in (where.resolve(), *where.resolve().parents)
        verb = "cannot write the outputs" if writing else "cannot read"
        return PatientOutcome(patient.patient_id, metadata=patient.metadata,
                              errors=[(str(where), f"{verb}: {exc.strerror or exc}")])
    except Exception as exc:  # a bug of ours: the patient is listed, not lost
        return PatientOutcome(patient.patient_id, metadata=patient.metadata,
                              errors=[(str(patient.landmarks), f"internal error {type(exc).__name__}: {exc}")])


def _progress(iterable: Iterable, total: int, enabled: bool) -> Iterable:
    if not enabled:
        return iterable
    try:
        from tqdm import tqdm
    except ImportError:
        return iterable
    return tqdm(iterable, total=total, unit="patient", desc="patients", disable=None)


def _run_local(patients: list[PatientInput], out_dir: Path, options: RunOptions) -> Iterator[PatientOutcome]:
    jobs = options.jobs if options.jobs > 0 else (os.cpu_count() or 1)
    if jobs == 1 or len(patients) < 2:
        for patient in patients:
            yield process_patient(patient, out_dir, options)
        return
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        # chunks keep inter-process overhead low for thousands of small patients
        chunksize = max(1, len(patients) // (jobs * 8))
        yield from pool.map(process_patient, patients, [out_dir] * len(patients), [options] * len(patients),
                            chunksize=chunksize)


def _run_dask(patients: list[PatientInput], out_dir: Path, options: RunOptions) -> Iterator[PatientOutcome]:
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise OptionalDependencyError("dask[distributed]", "dask", "The dask engine") from None
    try:
        client = Client(options.dask_scheduler) if options.dask_scheduler else Client(processes=True)
    except (ValueError, OSError, TimeoutError) as exc:
        raise UsageError(f"cannot connect to the Dask scheduler {options.dask_scheduler!r}: {exc}") from None
    try:
        futures = client.map(process_patient, patients, out_dir=out_dir, options=options, pure=False)
        for future in as_completed(futures):  # run_cohort puts the outcomes back in cohort order
            yield future.result()
    finally:
        client.close()


def run_cohort(cohort: Cohort, out_dir: str | Path, options: RunOptions = RunOptions(),
               summarise: Callable | None = None) -> CohortResult:
    """Process every patient; write ``levels.csv``, ``patients.csv``, ``errors.csv`` (and the summary).

    Outcomes keep the cohort's order whatever engine ran them.
    """
    out = Path(out_dir)
    pending = [e.patient for e in cohort.entries if e.patient is not None]
    engine = {"local": _run_local, "dask": _run_dask}.get(options.engine)
    if engine is None:
        raise ValueError(f"unknown engine {options.engine!r} (expected 'local' or 'dask')")
    by_id = {o.patient_id: o for o in _progress(engine(pending, out, options), len(pending), options.progress)}
    outcomes = []
    for entry in cohort.entries:
        if entry.problem is not None:
            outcomes.append(PatientOutcome(entry.patient_id, errors=[(p.file, p.without_file())
                                                                     for p in entry.problem.problems]))
        else:
            outcomes.append(by_id[entry.patient_id])
    result = CohortResult(outcomes, [])
    files = [
        write_table(out / "levels.csv", result.rows, LEVEL_COLUMNS),
        write_table(out / "errors.csv", result.errors, ERROR_COLUMNS),
        _write_patients_table(out / "patients.csv", outcomes),
    ]
    if summarise is not None:
        files.extend(summarise(result, out))
    return CohortResult(outcomes, files)


PATIENT_COLUMNS = ("patient_id", "processed", "n_levels", "n_ok", "n_unreliable", "n_failed", "n_warnings")


def _write_patients_table(path: Path, outcomes: list[PatientOutcome]) -> Path:
    """patients.csv: one row per patient, computed columns first, then the metadata (a metadata key that
    repeats a computed column's name is written as ``meta_<key>``; patient_id itself is the folder's)."""
    keys = list(dict.fromkeys(k for o in outcomes for k in o.metadata if k not in ("mm_per_pixel", "patient_id")))
    names = {k: f"meta_{k}" if k in PATIENT_COLUMNS else k for k in keys}
    rows = []
    for o in outcomes:
        statuses = [r["status"] for r in o.rows]
        rows.append({**{names[k]: o.metadata.get(k) for k in keys},
                     "patient_id": o.patient_id, "processed": o.processed, "n_levels": len(o.rows),
                     "n_ok": statuses.count("ok"), "n_unreliable": statuses.count("unreliable"),
                     "n_failed": statuses.count("failed"), "n_warnings": len(o.warnings)})
    return write_table(path, rows, [*PATIENT_COLUMNS, *names.values()])
