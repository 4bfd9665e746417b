"""Command line: parse arguments, call the library, map errors to exit codes.

Exit codes (CONVENTIONS.md section 5): 0 everything processed; 3 a cohort finished with some
patients in errors.csv; 1 nothing could be processed (bad input); 2 usage error.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import traceback
from pathlib import Path
from typing import Callable, Sequence

from fcr_clinic import __version__
from fcr_clinic.errors import FcrClinicError, InputError, UsageError

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_PARTIAL = 0, 1, 2, 3


class _Parser(argparse.ArgumentParser):
    """ArgumentParser that raises instead of exiting, so main() returns the exit code."""

    def error(self, message: str):  # type: ignore[override]
        raise UsageError(f"{self.prog}: {message}")


def _cmd_motion3d(args: argparse.Namespace) -> int:
    from fcr_clinic.analysis.motion3d import format_marker_motion, marker_motion
    from fcr_clinic.files import write_json

    for option, path in (("--out", args.out), ("--plot", args.plot)):
        if path is not None and path.is_dir():
            raise UsageError(f"{option} {path}: is a folder, expected a file name")
    result = marker_motion(args.before, args.after)
    print(format_marker_motion(result))
    if args.out:
        write_json(args.out, result.to_dict())
        print(f"wrote {args.out}")
    if args.plot:
        from fcr_clinic.plotting.motion3d import plot_marker_motion

        plot_marker_motion(result, args.plot)
        print(f"wrote {args.plot}")
    return EXIT_OK


MIN_DRAWS, MAX_DRAWS = 100, 100_000  # fewer gives unstable SDs; more costs memory (~0.3 MB per draw and level)


def _output_folder(path: Path) -> Path:
    """Check --out before any work: a folder (created if missing) that can be written."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"--out {path}: is a file, expected a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {path}: cannot create the folder ({exc.strerror})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise UsageError(f"--out {path}: the folder is not writable")
    return path


def _settings(args: argparse.Namespace):
    from fcr_clinic.analysis.levels import AnalysisSettings

    for option, value in (("--min-rotation", args.min_rotation), ("--max-scale-deviation", args.max_scale_deviation),
                          ("--max-residual", args.max_residual), ("--landmark-sd-mm", args.landmark_sd_mm),
                          ("--landmark-sd-px", args.landmark_sd_px)):
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise UsageError(f"{option} must be a finite number >= 0, got {value}")
    if args.uncertainty_draws != 0 and not MIN_DRAWS <= args.uncertainty_draws <= MAX_DRAWS:
        raise UsageError(f"--uncertainty-draws must be 0 (no uncertainty) or between {MIN_DRAWS} and {MAX_DRAWS}, "
                         f"got {args.uncertainty_draws}")
    return AnalysisSettings(min_rotation_deg=args.min_rotation, max_scale_deviation=args.max_scale_deviation,
                            max_residual=args.max_residual, lenient=args.lenient,
                            landmark_sd_mm=args.landmark_sd_mm, landmark_sd_px=args.landmark_sd_px,
                            uncertainty_draws=args.uncertainty_draws)


def _cmd_analyze(args: argparse.Namespace) -> int:
    from fcr_clinic.analysis.outputs import clear_patient_outputs, write_patient_tables
    from fcr_clinic.analysis.patient import analyze_patient, patient_id_from_folder

    settings = _settings(args)
    out = _output_folder(args.out)
    clear_patient_outputs(out / patient_id_from_folder(args.patient_dir))  # no stale numbers survive a failure
    result = analyze_patient(args.patient_dir, settings)
    for warning in result.warnings:
        print(warning, file=sys.stderr)
    written = write_patient_tables(result, out)
    if not args.no_reports:
        from fcr_clinic.report import write_patient_report

        written += write_patient_report(result, args.out, show_identifiers=args.show_identifiers)
    _print_levels(result)
    print(f"wrote {', '.join(str(p) for p in written)}")
    if all(level.status == "failed" for level in result.levels):
        print(f"error: {result.landmarks.source}: no level could be computed", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _print_levels(result) -> None:
    print(f"patient {result.patient_id}")
    for level in result.levels:
        if level.status == "failed":
            print(f"  {level.level:7s} failed: {level.message}")
            continue
        fcr = "undefined" if level.fcr_x is None else f"({level.fcr_x:+.3f}, {level.fcr_y:+.3f}) h"
        print(f"  {level.level:7s} {level.status:10s} rotation {level.rotation_deg:+6.2f} deg  FCR {fcr}  "
              f"scale {level.scale:.3f}  residual {level.residual:.3f}"
              + (f"  [{'; '.join(level.flags)}]" if level.flags else ""))


def _cmd_validate(args: argparse.Namespace) -> int:
    from fcr_clinic.analysis.patient import check_landmarks
    from fcr_clinic.landmarks.reader import find_landmark_file

    _, _, problems = check_landmarks(find_landmark_file(args.patient_dir))
    for problem in problems:
        print(problem)
    if problems:
        print(f"{len(problems)} problem(s) found", file=sys.stderr)
        return EXIT_FAILED
    print(f"{args.patient_dir}: landmarks are valid")
    return EXIT_OK


def _add_analysis_options(p: argparse.ArgumentParser) -> None:
    from fcr_clinic.analysis.levels import AnalysisSettings

    default = AnalysisSettings()
    p.add_argument("--min-rotation", type=float, default=default.min_rotation_deg, metavar="DEG",
                   help=f"below this |rotation| a level is unreliable (default {default.min_rotation_deg:g})")
    p.add_argument("--max-scale-deviation", type=float, default=default.max_scale_deviation, metavar="X",
                   help=f"|scale - 1| above this flags scale_out_of_range (default {default.max_scale_deviation:g})")
    p.add_argument("--max-residual", type=float, default=default.max_residual, metavar="H",
                   help=f"residual (units of h) above this flags high_residual (default {default.max_residual:g})")
    p.add_argument("--lenient", action="store_true",
                   help="turn recoverable landmark problems into warnings and flags")
    p.add_argument("--landmark-sd-mm", type=float, default=default.landmark_sd_mm, metavar="MM",
                   help=f"landmark error model: SD of each corner coordinate in mm (default {default.landmark_sd_mm:g})")
    p.add_argument("--landmark-sd-px", type=float, metavar="PX",
                   help="the same in pixels (overrides --landmark-sd-mm; also for uncalibrated films)")
    p.add_argument("--uncertainty-draws", type=int, default=default.uncertainty_draws, metavar="N",
                   help=f"Monte Carlo draws for the uncertainty columns (0: none; default {default.uncertainty_draws})")


def _cmd_cohort(args: argparse.Namespace) -> int:
    from fcr_clinic.cohort import RunOptions, discover_cohort, run_cohort_with_outputs

    if args.jobs < 0:
        raise UsageError("--jobs must be 0 (all cores) or positive")
    if args.scheduler and args.engine != "dask":
        raise UsageError("--scheduler needs --engine dask")
    _output_folder(args.out)
    options = RunOptions(settings=_settings(args), write_reports=not args.no_reports,
                         show_identifiers=args.show_identifiers, jobs=args.jobs, engine=args.engine,
                         dask_scheduler=args.scheduler, progress=not args.quiet)
    cohort = discover_cohort(args.cohort)
    result = run_cohort_with_outputs(cohort, args.out, options)
    n_total, n_done = len(result.outcomes), result.n_processed
    print(f"{n_done} of {n_total} patients processed, {len(result.rows)} levels; wrote "
          + ", ".join(str(p) for p in result.files))
    for error in result.errors:
        print(f"error: {error['patient_id']}: {error['file']}: {error['message']}", file=sys.stderr)
    if n_done == 0:
        return EXIT_FAILED
    return EXIT_PARTIAL if result.errors else EXIT_OK


def _add_report_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-reports", action="store_true", help="write only the tables, no PDF/HTML reports")
    p.add_argument("--show-identifiers", action="store_true",
                   help="add DICOM patient name and dates to the reports (for clinical use)")


def _cmd_demo(args: argparse.Namespace) -> int:
    from fcr_clinic.demo import run_demo

    return run_demo(args.out, args.fixtures, jobs=args.jobs)


def _cmd_phantom(args: argparse.Namespace) -> int:
    from fcr_clinic.phantom import write_cohort

    if args.patients < 1:
        raise UsageError("--patients must be at least 1")
    if args.seed < 0:
        raise UsageError("--seed must be a non-negative integer")
    try:
        folder = write_cohort(args.out, args.patients, args.seed, noise_mm=args.noise_mm, region=args.region,
                              image_format=args.format)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    print(f"wrote {args.patients} phantom patient(s) and participants.csv to {folder}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the full traceback of an error")
    parser = _Parser(prog="fcr-clinic", parents=[common],
                     description="Segmental spine kinematics from flexion/extension radiographs (rotation, finite "
                                 "centre of rotation, translation), and 3-D rigid motion with helical axes. "
                                 "A research tool, not a diagnostic device.",
                     epilog="Exit codes: 0 all processed; 1 nothing could be processed (bad input); 2 usage error; "
                            "3 a cohort finished with some patients in errors.csv.")
    parser.add_argument("--version", action="version", version=f"fcr-clinic {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("motion3d", parents=[common], help="rigid motion and helical axis between two 3-D marker tables")
    p.add_argument("before", type=Path, help="CSV with columns marker,x,y,z (position 1)")
    p.add_argument("after", type=Path, help="CSV with columns marker,x,y,z (position 2); markers matched by name")
    p.add_argument("--out", type=Path, help="write the result as JSON here")
    p.add_argument("--plot", type=Path, help="draw markers and helical axis to this PNG")
    p.set_defaults(run=_cmd_motion3d)

    p = sub.add_parser("analyze", parents=[common], help="analyse one patient folder: levels.csv, result.json and reports")
    p.add_argument("patient_dir", type=Path, help="folder with landmarks.csv [, flexion.*, extension.*, patient.json]")
    p.add_argument("--out", type=Path, default=Path("reports"), help="output folder (default: reports/)")
    _add_analysis_options(p)
    _add_report_options(p)
    p.set_defaults(run=_cmd_analyze)

    p = sub.add_parser("cohort", parents=[common], help="analyse every patient of a cohort folder or manifest CSV")
    p.add_argument("cohort", type=Path, help="folder of patient folders, or a manifest CSV "
                                             "(patient_id,landmarks[,flexion,extension], metadata columns)")
    p.add_argument("--out", type=Path, default=Path("reports"), help="output folder (default: reports/)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (0: all cores; default 1)")
    p.add_argument("--engine", choices=("local", "dask"), default="local",
                   help="run locally, or on Dask (needs the 'dask' extra)")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler (with --engine dask)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_analysis_options(p)
    _add_report_options(p)
    p.set_defaults(run=_cmd_cohort)

    p = sub.add_parser("validate", parents=[common], help="list every problem of a patient's landmarks (exit 1 if any)")
    p.add_argument("patient_dir", type=Path)
    p.set_defaults(run=_cmd_validate)

    p = sub.add_parser("demo", parents=[common], help="run the whole pipeline on the bundled fixtures")
    p.add_argument("--out", type=Path, default=Path("reports"), help="output folder (default: reports/)")
    p.add_argument("--fixtures", type=Path,
                   help="fixtures folder (default: the source checkout's fixtures/; without one, a phantom "
                        "cohort is generated)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (0: all cores; default 1)")
    p.set_defaults(run=_cmd_demo)

    p = sub.add_parser("phantom", parents=[common], help="write a synthetic cohort (radiographs, landmarks, ground truth)")
    p.add_argument("out", type=Path, help="cohort folder to write")
    p.add_argument("--patients", type=int, default=10, help="number of patients (default 10)")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes)")
    p.add_argument("--noise-mm", type=float, default=0.5, help="digitisation noise SD per coordinate, mm (default 0.5)")
    p.add_argument("--region", choices=("lumbar", "cervical"), default="lumbar")
    p.add_argument("--format", choices=("png", "dicom"), default="png", help="image format (default png)")
    p.set_defaults(run=_cmd_phantom)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (tests call ``main([...])`` in-process)."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "run", None):
            parser.print_help()
            return EXIT_USAGE
        run: Callable[[argparse.Namespace], int] = args.run
        return run(args)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except InputError as exc:
        for problem in exc.problems:
            print(f"error: {problem}", file=sys.stderr)
        if debug:
            traceback.print_exc()
        return EXIT_FAILED
    except FcrClinicError as exc:
        print(f"error: {exc}", file=sys.stderr)
        if debug:
            traceback.print_exc()
        return EXIT_FAILED
    except OSError as exc:  # disk full, permission denied, read-only output folder...
        where = exc.filename or ""
        print(f"error: {where}{': ' if where else ''}{exc.strerror or exc}", file=sys.stderr)
        if debug:
            traceback.print_exc()
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_FAILED
    except Exception as exc:  # a bug of ours: say so plainly, never a raw traceback
        print(f"internal error: {type(exc).__name__}: {exc}. "
              "Please report it with the command you ran (rerun with --debug for details).", file=sys.stderr)
        if debug:
            traceback.print_exc()
        return EXIT_FAILED
