"""``nrm batch``: the N-RM of a whole cohort on a dask cluster (registered by
:func:`nrm.frontends.cli.build_parser`). SI units; errors as in the rest of
the CLI: one line on stderr, exit code 2. dask is imported only when the
command runs, so ``nrm --help`` stays fast.
"""

from nrm.frontends.batch import METHODS
from nrm.frontends.batch_cohort import COHORT_COLUMNS, MAX_REPS, OPTIONAL_COLUMNS
from nrm.frontends.batch_remote import SCHEDULER_TIMEOUT
from nrm.frontends.errors import CliError
from nrm.frontends.mvc_options import add_choice_options, choice_options
from nrm.frontends.options import add_fmu_kind_option, limit_type
from nrm.frontends.termination import Terminated


def cmd_batch(args):
    from nrm.frontends.batch import run_batch

    if args.scheduler is not None and args.workers is not None:
        raise CliError("nrm batch: --workers sizes the local cluster; with --scheduler the "
                       "cluster's own workers compute (give one of them)")
    _check_outputs(args)
    summary = []
    try:
        rows = run_batch(args.cohort, reps=args.reps, method=args.method, workers=args.workers,
                         scheduler=args.scheduler, output=args.output, resume=args.resume,
                         force=args.force, progress=True,
                         scheduler_timeout=args.scheduler_timeout, summary=summary,
                         fmu_kind=args.fmu_kind, recording_options=choice_options(args))
    except KeyboardInterrupt:   # exit 2, said as a SIGTERM is ("nrm: interrupted; ...")
        raise KeyboardInterrupt(_what_is_kept(args.output)) from None
    except Terminated:         # SIGTERM: exit 143, saying the same
        raise Terminated(_what_is_kept(args.output)) from None
    except (ValueError, OSError, RuntimeError) as e:
        raise CliError(f"nrm batch: {' '.join(str(e).split())}") from None
    s = summary[0]
    where = ("in this process" if s.workers == 0 else
             f"{s.workers} worker{'s' if s.workers != 1 else ''}"
             f"{' at ' + args.scheduler if args.scheduler else ' (local cluster)'}")
    earlier = f", {s.resumed} from the earlier run" if args.resume else ""
    print(f"wrote {args.output}: {s.rows} rows ({s.rows - s.errors} ok, {s.errors} error), "
          f"{s.computed} computed{earlier}; {where}, {s.seconds:.1f} s")
    return rows


def _what_is_kept(output):
    """After an interruption: where the finished rows are, or that there are none."""
    if not _has_rows(output):
        return "no row was finished"
    return f"the finished rows are in {output}; continue with --resume"


def _has_rows(path):
    """Whether the results file holds at least one complete row (after its header)."""
    try:
        with open(path, "rb") as f:
            return f.read(1 << 20).count(b"\n") >= 2
    except OSError:
        return False
def _check_outputs(args):
    """-o checked before any work (nrm.frontends.output.check_output): its
    folder takes a new file, it is not a folder, a device or the cohort, nor
    one of the cohort's mvc_csv recordings (listed if the cohort can be read;
    a cohort that cannot is reported by the batch itself)."""
    from pathlib import Path

    from nrm.frontends.batch_cohort import cohort_file
    from nrm.frontends.output import check_output
    inputs = [("the cohort file", args.cohort)]
    try:
        header, rows, base = cohort_file(args.cohort)
    except (ValueError, OSError):
        header, rows = (), []
    if "mvc_csv" in header:
        # (not a row of too many cells: an error row, its recording never read)
        for row in (dict(zip(header, cells)) for _, cells in rows
                    if len(cells) <= len(header)):
            mvc = str(row.get("mvc_csv") or "").strip()
            if mvc:
                path = Path(mvc)
                inputs.append((f"the mvc_csv recording of subject {row.get('id', '')!s}",
                               path if path.is_absolute() else base / path))
    check_output(args.output, "-o", inputs=inputs)


def _reps(text):
    from nrm.frontends.batch_cohort import parse_reps
    import argparse
    try:
        return parse_reps(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e).replace("reps = ", "", 1)) from None


def add_commands(sub):
    """Add ``batch`` to the subparsers ``sub``."""
    b = sub.add_parser(
        "batch", help="N-RM [kg] of every subject of a cohort CSV, on a dask cluster",
        description=(
            "Predict the N-RM [kg] of every subject of COHORT.csv (columns "
            f"{','.join(COHORT_COLUMNS)}: M_max [N.m], T_fat [s], fit_min, shoulder height "
            "h_S [m], body mass m_P [kg]; optionally T_s [s], T_rec [s] and mvc_csv, a "
            "time_s,moment_Nm recording to fit instead of M_max, T_fat, fit_min, T_s, "
            "relative to the cohort's folder). RESULTS.csv gets one row per subject and N: "
            "id,reps,closed_form_kg,simulated_kg,status,message (plus "
            "M_max_fit,T_s_fit,fit_min_fit,T_fat_fit with mvc_csv), written as they are "
            "computed, so an interrupted batch continues with --resume. A bad row gets "
            "status error and a message; the others are computed."))
    b.add_argument("cohort", metavar="COHORT.csv",
                   help=f"subjects: {','.join(COHORT_COLUMNS)}[,{','.join(OPTIONAL_COLUMNS)}]")
    b.add_argument("-o", "--output", required=True, metavar="RESULTS.csv",
                   help="results CSV (must not exist, unless --resume or --force)")
    b.add_argument("--reps", type=_reps, default=(10,), metavar="N",
                   help=f"repetitions N: 10, a range 1-20 or a list 5,10,12-15; each in "
                        f"[1, {MAX_REPS}] (default 10)")
    b.add_argument("--method", choices=METHODS, default="both",
                   help="closed form eq. (21), iterative simulation, or both (default)")
    b.add_argument("--workers",
                   type=limit_type("batch_workers"),
                   default=None, metavar="N",
                   help="worker processes of the local cluster (default: one per core; 0: "
                        "compute in this process without dask)")
    b.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on an existing dask cluster: tcp://HOST:PORT of a 'dask "
                        "scheduler', or its --scheduler-file; its workers need nrm "
                        "installed (the FMU and recordings are sent to them)")
    b.add_argument("--scheduler-timeout", type=limit_type("scheduler_timeout"),
                   default=SCHEDULER_TIMEOUT, metavar="S",
                   help=f"give up when the scheduler does not answer, or has no worker, "
                        f"within S seconds (default {SCHEDULER_TIMEOUT:g}); while the batch "
                        "runs, a cluster without workers for S seconds is said once on "
                        "stderr and the batch waits for one")
    g = b.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true",
                   help="continue RESULTS.csv of an interrupted run: compute only the "
                        "missing rows (same cohort and options)")
    g.add_argument("--force", action="store_true", help="overwrite an existing RESULTS.csv")
    add_fmu_kind_option(b)
    add_choice_options(b.add_argument_group("mvc_csv recordings"),
                       each="of every mvc_csv recording")
    b.set_defaults(func=cmd_batch)
