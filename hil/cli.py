"""The ``hil`` command line: parses the arguments, calls the library and prints what it returns.

The work is done in the library (:mod:`hil.sim.run`, :mod:`hil.bench`, :mod:`analysis.commands`,
:mod:`analysis.report`, :mod:`hil.campaign`); progress bars go to stderr (:mod:`hil.progress`),
results and ``--json`` to stdout. Errors print one line on stderr; the exit code is 0 (done), 1
(a flight did not complete, a check failed; "internal error": a bug) or 2 (unusable input: any
:class:`hil.errors.UserError`). ``--debug``, anywhere on the line, shows the traceback.
"""

from __future__ import annotations

import argparse
import gc
import json
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hil.errors import (
    EXIT_FAIL,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    UserError,
    user_error_code,
)
from hil.progress import fraction_bar, steps_bar

COMPLETION_SHELLS = ("bash", "zsh", "tcsh")


def _seed(text: str) -> int:
    """argparse type of a random seed: an integer >= 0 (numpy's SeedSequence takes no other)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


class CliError(UserError):
    """A mistake on the command line (a missing argument, a bad option value): one line."""


def _flight_code(status: str) -> int:
    """0 for a flight that completed, 1 for any other."""
    return EXIT_OK if status == "COMPLETE" else EXIT_FAIL


def cmd_bench(args: argparse.Namespace) -> int:
    from hil.bench import BenchOptions, load_profile, run_bench
    from hil.bench.profile import BenchProfile
    from hil.bench.runner import bench_summary_text
    from hil.scenario.loader import resolve_scenario_path

    if args.scenario == "keys":  # hil bench keys --out DIR [--host NAME ...]
        return cmd_bench_keys(args)
    path = resolve_scenario_path(args.scenario)
    profile = load_profile(args.profile) if args.profile else BenchProfile()
    if args.connect or args.listen:
        from dataclasses import replace

        profile = replace(profile, connect=args.connect or "", listen=args.listen or "")
    options = BenchOptions(
        lockstep=not args.realtime,
        controller=args.controller,
        out=args.out,
        force=args.force,
        profile=profile,
        insecure=args.insecure,
    )
    say = (lambda msg: print(f"hil bench: {msg}", file=sys.stderr)) if not args.json else None
    viewer = None
    if args.viewer:
        from analysis.view import live_view_from_env

        viewer = live_view_from_env()
    try:
        result = run_bench(path, options, progress=say, on_bus=viewer.attach if viewer else None)
    finally:
        if viewer is not None:
            viewer.close()
    print(json.dumps(result, default=float) if args.json else bench_summary_text(result))
    if result["status"] == "INTERRUPTED":  # 128 + the signal, as a shell reports it
        return 128 + int(getattr(signal, result.get("signal") or "SIGINT", signal.SIGINT))
    return _flight_code(result["status"])


def cmd_bench_keys(args: argparse.Namespace) -> int:
    """``hil bench keys --out DIR``: the bench CA, a certificate per role, the MAVLink key."""
    from hil.bus.security import generate_keys

    if args.out is None:
        raise CliError("hil bench keys: --out DIR is required (where the keys go)")
    written = generate_keys(args.out, hosts=tuple(args.host), force=args.force)
    print(f"hil bench keys: {len(written)} files in {args.out} (keys 0600)")
    for path in written:
        print(f"  {path}")
    return EXIT_OK


def cmd_sim(args: argparse.Namespace) -> int:
    if args.from_campaign is not None:
        from hil.campaign.cli import cmd_sim_row

        return cmd_sim_row(args)
    if args.scenario is None:
        raise CliError("hil sim: give a SCENARIO (or --from-campaign FILE --row N)")
    from hil.sim.run import run_sim, sim_summary_text

    with fraction_bar(f"sim {args.scenario}", not args.json and sys.stderr.isatty()) as cb:
        summary = run_sim(
            args.scenario,
            args.controller,
            args.out,
            seed=args.seed,
            sensor=args.sensor,
            progress=cb,
            force=args.force,
            ideal=args.ideal,
        )
    print(json.dumps(summary) if args.json else sim_summary_text(summary))
    return _flight_code(summary["status"])


def cmd_demo(args: argparse.Namespace) -> int:
    from hil.sim.run import DEMO_FLIGHTS, run_demo

    with steps_bar(len(DEMO_FLIGHTS), not args.quiet) as cb:
        report = run_demo(args.out, progress=cb)
    print(report.read_text())
    print(f"Report: {report}")
    print(f"Recordings: {args.out}/*.mcap")
    return EXIT_OK


def cmd_warm_up(args: argparse.Namespace) -> int:
    from hil.sim.warm import warm_up

    print("hil warm-up: compiling the kernels into the cache (once after installing)", flush=True)
    warm_up(lambda what, took: print(f"  {what}: {took:.1f} s", flush=True))
    return EXIT_OK


def cmd_scenarios(args: argparse.Namespace) -> int:
    from hil.scenario import bundled_scenarios, load_scenario

    for name in bundled_scenarios():
        sc = load_scenario(name)
        ctrls = ", ".join(sc.controllers)
        print(f"{name:18s} {sc.duration_s:6.1f} s  [{ctrls}]  {sc.description}")
    return EXIT_OK


def _read_options(args: argparse.Namespace) -> Any:
    """The analysis commands' --profile / --kind / --align as ReadOptions."""
    from analysis.commands import ReadOptions

    return ReadOptions(profile=args.profile, kind=args.kind, align=args.align)


def _add_read_args(p: argparse.ArgumentParser) -> None:
    from analysis.ingest import KINDS

    p.add_argument(
        "--profile",
        default=None,
        help="ingest profile: a TOML file or a bundled name (px4_ros2, mavros, mocap_pose) "
        "mapping topics, fields, frames and bodies",
    )
    p.add_argument("--kind", choices=KINDS, default=None, help="force the log format")
    p.add_argument(
        "--align",
        default=None,
        metavar="METHOD[:LIMIT_S]",
        help="setpoint alignment: interpolate or hold, with a gap/age limit in s",
    )


def _add_window_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--window",
        default=None,
        metavar="START:END",
        help="measure from START to END s of the log (either may be empty; ':' = the whole "
        "log) instead of the controlled in-air window",
    )
    p.add_argument("--mode", default=None, help="measure only in this flight mode (in the air)")


def _add_recording_args(p: argparse.ArgumentParser, default: str) -> None:
    """``--out PATH`` (a recording; ``default`` says where it goes without) and ``--force``."""
    p.add_argument("--out", type=Path, default=None, help=f"recording path (default {default})")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out file")


def _report_failed(failed: list[dict[str, str]], total: int) -> int:
    """Name each log that could not be read (stderr); the exit code of the batch."""
    for item in failed:
        error = item["error"]
        where = "" if error.startswith(item["log"]) else f"{item['log']}: "
        print(f"hil: {where}{error}", file=sys.stderr)
    if not failed:
        return EXIT_OK
    return EXIT_USAGE if total == 1 else EXIT_FAIL


def cmd_analyze(args: argparse.Namespace) -> int:
    from analysis import commands
    from hil.campaign import fleet

    args.logs = fleet.expand_logs(args.logs)  # a folder: the logs in it
    if args.jobs < 1:
        raise CliError("--jobs: must be >= 1")
    show = not args.json and sys.stderr.isatty() and len(args.logs) > 1
    with fraction_bar("analyze", show) as cb:
        if args.jobs > 1 or args.ray is not None:
            result = fleet.analyze_fleet(
                args.logs, jobs=args.jobs, ray_address=args.ray, options=_read_options(args),
                window=args.window, mode=args.mode, progress=cb,
            )  # fmt: skip
        else:
            result = commands.analyze(
                args.logs, progress=cb, options=_read_options(args), window=args.window,
                mode=args.mode,
            )  # fmt: skip
    if args.csv is not None:
        from analysis.metrics import metrics_frame

        rows = [(e["log"], e["metrics"]) for e in result["flights"]]
        metrics_frame(rows).write_csv(args.csv)
    text = json.dumps(result) if args.json else commands.analyze_text(result)
    if text:
        print(text)
    return _report_failed(result["failed"], len(args.logs))


def cmd_info(args: argparse.Namespace) -> int:
    from analysis.info import info_text, log_info

    data = log_info(args.log, _read_options(args))
    print(json.dumps(data) if args.json else info_text(data))
    return EXIT_OK


def cmd_fit(args: argparse.Namespace) -> int:
    from analysis import commands

    with fraction_bar("fit", not args.json and sys.stderr.isatty()) as cb:
        result = commands.fit(args.log, args.scenario, _read_options(args), progress=cb)
    print(json.dumps(result) if args.json else commands.fit_text(args.log, result))
    return EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    from analysis.report import build_report, write_report

    with fraction_bar("report", sys.stderr.isatty()) as cb:
        rep = build_report(
            args.logs, args.out, progress=cb, options=_read_options(args),
            params_file=args.scenario, window=args.window, mode=args.mode,
        )  # fmt: skip
        path = write_report(rep)
    print(f"Report: {path} and {path.with_suffix('.html')} (self-contained)")
    return _report_failed(rep.failed, len(args.logs))


def cmd_convert(args: argparse.Namespace) -> int:
    from analysis import commands

    path = commands.convert(args.log, args.to, args.out, _read_options(args))
    print(f"Wrote {path}")
    return EXIT_OK


def cmd_view(args: argparse.Namespace) -> int:
    from analysis import commands

    path = commands.view(args.log, args.out, _read_options(args))
    if path is not None:
        print(f"Wrote {path}")
    return EXIT_OK


def cmd_accept(args: argparse.Namespace) -> int:
    from analysis import accept

    if args.campaign is not None:
        from hil.campaign.accept import accept_campaign

        verdict = accept_campaign(args.campaign)
    elif args.log is None:
        raise CliError("hil accept: give a LOG (or --campaign FILE)")
    else:
        baselines = [b for b in args.baselines.split(",") if b] if args.baselines else []
        verdict = accept.accept(
            args.log,
            args.scenario,
            baselines,
            args.baseline_log or (),
            refit=args.refit,
            options=_read_options(args),
        )
    if args.junit is not None:
        args.junit.write_text(accept.junit_xml([verdict]))
    if args.json:
        print(json.dumps(verdict.to_dict()))
    else:
        print(accept.table(verdict))
        if args.campaign is not None:  # a campaign's criteria say what they measured
            for c in verdict.criteria:
                print(f"  {c.name}: {c.detail}")
    return EXIT_OK if verdict.passed else EXIT_FAIL


class _VersionAction(argparse.Action):
    """``--version``: the installed version, looked up only when asked (importlib.metadata
    would cost every start ~50 ms)."""

    def __init__(self, option_strings: list[str], dest: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, help="show the version and exit")

    def __call__(self, parser: argparse.ArgumentParser, *args: Any, **kwargs: Any) -> None:
        from hil import __version__

        print(f"{parser.prog} {__version__}")  # on stdout, as argparse's own version action
        parser.exit()


def build_parser(completion: bool = False) -> argparse.ArgumentParser:
    """The ``hil`` command line; ``completion`` marks its path arguments for shtab."""
    from hil.campaign import cli as campaign_cli

    parser = argparse.ArgumentParser(
        prog="hil",
        description="Bench and flight-log toolkit for a quadrotor with a variable-length cable.",
    )
    parser.add_argument("--version", action=_VersionAction)
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("sim", help="fly a scenario in the lockstep simulator and record it")
    p.add_argument(
        "scenario", nargs="?", help="scenario file or bundled name (see `hil scenarios`)"
    )
    p.add_argument("--controller", choices=("adaptive", "pd", "lqr"), default=None)
    _add_recording_args(p, "logs/NAME_CTRL.mcap, or NAME_CTRL_1.mcap ... if taken")
    p.add_argument(
        "--seed",
        type=_seed,
        default=None,
        help="seed of the sensor noise, an integer >= 0 (default: scenario's)",
    )
    p.add_argument(
        "--sensor",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="switch the motion-capture model on or off (default: scenario's)",
    )
    p.add_argument(
        "--ideal",
        action="store_true",
        help="the winch and rotor models off: f_l, f and tau act as commanded",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    campaign_cli.add_sim_args(p)
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser(
        "demo", help="fly exp1_t1 (adaptive, PD, LQR) and exp2_landing, write a report"
    )
    p.add_argument("--out", type=Path, default=Path("demo-output"), help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
        "warm-up",
        help="compile the simulator's and the emulator's kernels now (once after installing; "
        "else the first flight compiles them)",
    )
    p.set_defaults(func=cmd_warm_up)

    p = sub.add_parser("scenarios", help="list the bundled scenarios")
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser("analyze", help="Table II/III metrics of one or more flight logs")
    p.add_argument(
        "logs", nargs="+",
        help="MCAP, ULog, DataFlash, tlog, ROS bag or mocap export; a folder: the logs in it",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--csv", type=Path, default=None, help="also write the metrics table as CSV")
    p.add_argument("--jobs", type=int, default=1, help="read the logs in N processes")
    p.add_argument(
        "--ray", default=None, metavar="ADDRESS",
        help="read the logs on a Ray cluster (paths shared; pip install -e '.[cluster]')",
    )  # fmt: skip
    _add_window_args(p)
    _add_read_args(p)
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser(
        "info", help="what a log holds: topics with counts and rates, parameters, messages, modes"
    )
    p.add_argument("log")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _add_read_args(p)
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("fit", help="fit the resistance coefficients of a flight offline")
    p.add_argument("log")
    p.add_argument("--scenario", default=None, help="scenario giving the masses, for foreign logs")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _add_read_args(p)
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser(
        "report", help="write a markdown and a self-contained HTML report: tables, figures, fit"
    )
    p.add_argument("logs", nargs="+")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--scenario", default=None, help="scenario giving the masses, for the fit")
    _add_window_args(p)
    _add_read_args(p)
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("convert", help="write a log's canonical frame as parquet or CSV")
    p.add_argument("log")
    p.add_argument("--to", choices=("parquet", "csv"), required=True)
    p.add_argument("--out", type=Path, default=None)
    _add_read_args(p)
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("accept", help="judge a flight against the PD and LQR baselines")
    p.add_argument("log", nargs="?", help="the flight log (or --campaign FILE)")
    p.add_argument("--scenario", default=None, help="scenario (default: the one in the log)")
    p.add_argument("--baselines", default="pd,lqr", help="baselines to fly (comma separated)")
    p.add_argument("--baseline-log", action="append", default=None, help="a baseline flight log")
    p.add_argument("--refit", action="store_true", help="fly the baselines on fitted coefficients")
    p.add_argument("--junit", type=Path, default=None, help="write JUnit XML here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    campaign_cli.add_accept_args(p)
    _add_read_args(p)
    p.set_defaults(func=cmd_accept)

    p = sub.add_parser(
        "bench", help="fly a scenario over the bus: emulator, drivers and controller as processes"
    )
    p.add_argument("scenario", help="scenario file or bundled name (see `hil scenarios`)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="simulated clock (the default)")
    mode.add_argument("--realtime", action="store_true", help="1 kHz on the wall clock")
    p.add_argument("--controller", default=None, help="controller of the scenario to fly")
    p.add_argument("--profile", type=Path, default=None, help="hardware profile (TOML)")
    p.add_argument("--connect", default=None, help="join this router instead of opening one")
    p.add_argument("--listen", default=None, help="where the run's own router listens")
    _add_recording_args(p, "logs/NAME_CTRL_bench.mcap, or ..._bench_1.mcap ... if taken")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--viewer", action="store_true", help="stream the run live to rerun")
    p.add_argument(
        "--insecure",
        action="store_true",
        help="let the bus listen beyond loopback without security (anyone on the network may "
        "join; an event in the recording)",
    )
    p.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="NAME",
        help="hil bench keys: a name or address the router is reached at (its certificate)",
    )
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("view", help="open a rerun viewer on a flight, or save it with --out")
    p.add_argument("log")
    p.add_argument("--out", type=Path, default=None, help="save an .rrd file instead")
    _add_read_args(p)
    p.set_defaults(func=cmd_view)

    campaign_cli.add_campaign_parser(sub)

    p = sub.add_parser(
        "completion",
        help='print the shell completion script (bash: eval "$(hil completion bash)")',
    )
    p.add_argument("shell", choices=COMPLETION_SHELLS)
    p.set_defaults(func=cmd_completion)
    if completion:
        _complete_paths(sub)
    return parser


# Arguments (by dest) that name a file or a folder: the completion script offers paths there.
PATH_DESTS = frozenset(
    {
        "scenario", "log", "logs", "spec", "out", "profile", "csv", "junit", "baseline_log",
        "from_campaign", "campaign",
    }
)  # fmt: skip


def _complete_paths(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Mark every path argument of every subcommand for shtab (file-name completion)."""
    import shtab

    for command in sub.choices.values():
        for action in command._actions:
            if action.dest in PATH_DESTS:
                action.complete = shtab.FILE  # type: ignore[attr-defined]


def cmd_completion(args: argparse.Namespace) -> int:
    """``hil completion bash|zsh|tcsh``: the completion script shtab generates from the parser."""
    import shtab

    print(shtab.complete(build_parser(completion=True), shell=args.shell), end="")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    words = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in words  # anywhere on the line, before or after the subcommand
    args = parser.parse_args([w for w in words if w != "--debug"])
    args.debug = args.debug or debug
    from hil import pystack

    try:  # numba may compile under any command: out of reach of CPython's chunk thrashing
        return int(pystack.call_in_roomy_chunk(args.func, args))
    except KeyboardInterrupt:
        print("hil: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        if args.debug:
            raise
        code = user_error_code(exc)
        if code is None:
            print(
                f"hil: internal error: {type(exc).__name__}: {exc} "
                "(run with --debug for the traceback)",
                file=sys.stderr,
            )
            return EXIT_FAIL
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"hil: {message}", file=sys.stderr)
        return code


def console_main() -> int:
    """The ``hil`` command: :func:`main`, then every object of the process frozen out of the
    cyclic collector, so that the interpreter's teardown does not walk them again (numba's
    typing registries alone make ~100 000: 0.2 s of a warm ``hil sim``'s 1.4 s). Files and
    sessions are closed by then; the process ends right after."""
    code = main()
    gc.freeze()
    return code


if __name__ == "__main__":
    raise SystemExit(console_main())
