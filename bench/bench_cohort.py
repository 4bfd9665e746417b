"""Cohort throughput, measured side by side in one run: serial vs processes, with and without the
Monte Carlo uncertainty (tables only, no reports).

    python bench/bench_cohort.py [N_PATIENTS]

Phantom landmarks only (no images are rendered), so this measures the analysis, not PNG encoding.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from fcr_clinic.analysis.levels import AnalysisSettings
from fcr_clinic.cohort import RunOptions, discover_cohort, run_cohort
from fcr_clinic.phantom import generate_spine, landmark_rows, write_landmarks_csv


def make_cohort(root: Path, n: int) -> Path:
    for i in range(n):
        folder = root / f"P{i:05d}"
        folder.mkdir(parents=True)
        patient = generate_spine(10_000 + i, "lumbar")
        write_landmarks_csv(folder / "landmarks.csv", landmark_rows(patient, 0.5))
        (folder / "patient.json").write_text('{"mm_per_pixel": 0.15}\n')
    return root


def timed(cohort, out: Path, options: RunOptions) -> float:
    start = time.perf_counter()
    result = run_cohort(cohort, out, options)
    elapsed = time.perf_counter() - start
    assert result.n_processed == len(cohort.entries)
    return elapsed


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 400
    with tempfile.TemporaryDirectory() as tmp:
        cohort = discover_cohort(make_cohort(Path(tmp) / "cohort", n))
        cases = {
            "serial, no uncertainty": RunOptions(AnalysisSettings(uncertainty_draws=0), write_reports=False, progress=False),
            "serial, 2000 draws": RunOptions(AnalysisSettings(), write_reports=False, progress=False),
            "2 processes, 2000 draws": RunOptions(AnalysisSettings(), write_reports=False, progress=False, jobs=2),
        }
        times = {name: timed(cohort, Path(tmp) / f"out{i}", options) for i, (name, options) in enumerate(cases.items())}
    base = times["serial, 2000 draws"]
    print(f"fcr_clinic cohort benchmark: {n} phantom patients (5 levels each), tables only")
    print(f"{'case':32s} {'seconds':>9s} {'patients/s':>11s} {'vs serial 2000 draws':>22s}")
    for name, seconds in times.items():
        print(f"{name:32s} {seconds:9.2f} {n / seconds:11.1f} {base / seconds:21.2f}x")


if __name__ == "__main__":
    main()
