"""The demo: the whole pipeline on the bundled fixtures (what the README's first command runs)."""

from __future__ import annotations

from pathlib import Path

from fcr_clinic.errors import InputError, Problem


def default_fixtures_dir() -> Path:
    """The repository's ``fixtures/`` folder (the demo needs a source checkout or ``--fixtures``)."""
    return Path(__file__).resolve().parents[1] / "fixtures"


def run_demo(out_dir: str | Path, fixtures_dir: str | Path | None = None) -> list[Path]:
    """Run every pipeline stage on the fixtures, write outputs under ``out_dir``; return the files written."""
    from fcr_clinic.analysis.motion3d import format_marker_motion, marker_motion
    from fcr_clinic.files import write_json
    from fcr_clinic.plotting.motion3d import plot_marker_motion

    fixtures = Path(fixtures_dir) if fixtures_dir else default_fixtures_dir()
    if not fixtures.is_dir():
        raise InputError(Problem(str(fixtures), "fixtures folder not found; pass --fixtures PATH to a source checkout's fixtures/"))
    out = Path(out_dir)
    written: list[Path] = []

    markers = fixtures / "markers"
    result = marker_motion(markers / "before.csv", markers / "after.csv")
    print(format_marker_motion(result))
    written.append(write_json(out / "motion3d" / "result.json", result.to_dict()))
    written.append(plot_marker_motion(result, out / "motion3d" / "axis.png"))
    return written
