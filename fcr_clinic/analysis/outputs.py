"""Writing a patient's tables: ``levels.csv`` and ``result.json`` (CONVENTIONS.md section 4)."""

from __future__ import annotations

from pathlib import Path

from fcr_clinic.analysis.levels import LEVEL_COLUMNS
from fcr_clinic.analysis.patient import PatientResult
from fcr_clinic.files import write_json, write_table


#: Files a patient folder gets from fcr_clinic (tables, reports, figures); only these are cleared.
PATIENT_OUTPUT_PATTERNS = ("levels.csv", "result.json", "report.pdf", "report.html", "overlay_*.png", "level_*.png",
                           "levels_vs_reference.png")


def clear_patient_outputs(folder: str | Path) -> None:
    """Remove a previous run's outputs from a patient's output folder (nothing else in it is touched)."""
    folder = Path(folder)
    if not folder.is_dir():
        return
    for pattern in PATIENT_OUTPUT_PATTERNS:
        for path in folder.glob(pattern):
            if path.is_file():
                path.unlink()


def write_patient_tables(result: PatientResult, out_dir: str | Path) -> list[Path]:
    """Write ``out_dir/<patient_id>/levels.csv`` and ``result.json``; return the paths."""
    folder = Path(out_dir) / result.patient_id
    return [
        write_table(folder / "levels.csv", result.rows(), LEVEL_COLUMNS),
        write_json(folder / "result.json", result.to_dict()),
    ]
