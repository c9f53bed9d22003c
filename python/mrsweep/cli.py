"""The ``mrsweep`` command line (README.md, "Command line").

Exit codes: 0 success; 2 a bad config or bad usage (one line
``mrsweep: error: <key>: <rule>`` on stderr, no traceback, nothing written);
1 a failure while running, an OS error included, and an output path the OS
will not let us write, found before simulating (one line; finished chunks are
kept, the manifest says "failed"); 128 + the signal number when interrupted:
130 for Ctrl-C / SIGINT, 143 for SIGTERM, 129 for SIGHUP (finished chunks are
kept, the manifest says "interrupted", ``--resume`` continues).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import traceback
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


def interrupted_code(exc: BaseException) -> int:
    return 128 + int(getattr(exc, "signum", signal.SIGINT))


#: Sub-commands implemented in other modules, ``mrsweep.<module>.main(args)``:
#: command -> module.
DELEGATED = {"report": "report", "tune": "tune", "frf": "frf", "sensitivity": "sobol"}
#: The commands in the order the README and ``--help`` list them.
COMMAND_ORDER = (
    "run",
    "validate",
    "simulate",
    "report",
    "tune",
    "frf",
    "sensitivity",
    "verify",
    "keys",
)


def _metric_names() -> tuple[str, ...]:
    from mrsweep.output import METRIC_NAMES

    return METRIC_NAMES


def _default_objective() -> str:
    from mrsweep.output import DEFAULT_OBJECTIVE

    return DEFAULT_OBJECTIVE


def _err(msg: str) -> None:
    print(f"mrsweep: error: {msg}", file=sys.stderr, flush=True)


def _config_error_text(exc: Exception) -> str:
    key = getattr(exc, "key", "")
    rule = getattr(exc, "rule", None)
    if rule is None:
        return str(exc)
    return f"{key}: {rule}" if key else str(rule)


@contextlib.contextmanager
def _printed_warnings() -> Iterator[None]:
    """MrsweepWarnings go to stderr once each, as ``mrsweep: warning: ...``, when
    they are issued (so a large grid's warning shows before the run)."""
    from mrsweep.errors import MrsweepWarning

    seen: set[str] = set()
    with warnings.catch_warnings():
        warnings.simplefilter("always", MrsweepWarning)
        previous = warnings.showwarning

        def show(
            message: Any,
            category: type[Warning],
            filename: str,
            lineno: int,
            file: Any = None,
            line: str | None = None,
        ) -> None:
            if issubclass(category, MrsweepWarning):
                text = str(message)
                if text not in seen:
                    seen.add(text)
                    print(f"mrsweep: warning: {text}", file=sys.stderr, flush=True)
            else:
                previous(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        try:
            yield
        finally:
            warnings.showwarning = previous


# ---------------------------------------------------------------- parser


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's defaults formatter, which appends "(default: X)" to a help text
    that does not state its default already, except for a default that means
    nothing by itself (an off flag, None: those helps say it in words)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if "default" in text or d is None or d is False or d == argparse.SUPPRESS:
            return text
        return super()._get_help_string(action)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser. ``command`` (the sub-command about to run) lets a
    delegated module add its own options through ``add_arguments(parser)``."""
    from mrsweep import __version__

    metrics = _metric_names()
    objective = _default_objective()
    p = argparse.ArgumentParser(
        prog="mrsweep",
        description="Monte Carlo sweeps of a two-mass vibration mount with an MR damper.",
        formatter_class=HelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"mrsweep {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def command_parser(name: str, help_text: str, **kw: Any) -> argparse.ArgumentParser:
        return sub.add_parser(
            name, help=help_text, description=help_text, formatter_class=HelpFormatter, **kw
        )

    config_help = "sweep config (TOML)"
    objective_help = "metric to minimise"

    r = command_parser("run", "run a sweep into an output directory of Parquet files")
    r.add_argument("config", metavar="CONFIG", help=config_help)
    r.add_argument("-o", "--output", metavar="DIR", help="output directory (default: run.output)")
    r.add_argument(
        "-j", "--jobs", type=int, metavar="N", help="parallel workers (default: all cores)"
    )
    r.add_argument(
        "--backend",
        choices=("threads", "loky", "dask"),
        default="threads",
        help="joblib backend (threads: the core releases the GIL)",
    )
    r.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="Dask scheduler address, with --backend dask (default: a local cluster)",
    )
    r.add_argument(
        "--chunk-size",
        type=int,
        metavar="K",
        help="scenarios per chunk (default: run.chunk_size, else ~5e6 RK4 steps a chunk)",
    )
    mx = r.add_mutually_exclusive_group()
    mx.add_argument(
        "--resume", action="store_true", help="continue an interrupted run of this config"
    )
    mx.add_argument("--overwrite", action="store_true", help="replace an existing output directory")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument(
        "--until",
        metavar="METRIC:REL",
        help="add replications until every case mean of METRIC has relative SE <= REL "
        "(default: run.replications, fixed)",
    )
    r.add_argument(
        "--max-replications", type=int, metavar="N", help="cap of --until (default 1000)"
    )
    r.add_argument(
        "--objective",
        choices=metrics,
        default=None,
        metavar="METRIC",
        help=f"metric the summary's best scenario minimises (default: {objective}, "
        "or the first of metrics.columns without it)",
    )

    v = command_parser(
        "validate", "check a config, print its scenarios, axes and estimated size; writes nothing"
    )
    v.add_argument("config", metavar="CONFIG", help=config_help)

    ver = command_parser(
        "verify", "check a finished output directory: content hashes, checksums, scenario ids"
    )
    ver.add_argument("dir", metavar="DIR", help="output directory of mrsweep run")

    s = command_parser("simulate", "run one scenario and print its metrics (and trace)")
    s.add_argument("config", metavar="CONFIG", help=config_help)
    s.add_argument("--scenario", type=int, default=0, metavar="K", help="scenario id")
    s.add_argument(
        "-o", "--output", metavar="FILE", help="write the trace (.parquet or .csv; default: none)"
    )
    s.add_argument(
        "--every", type=int, default=1, metavar="K", help="keep every K-th step of the trace"
    )
    s.add_argument(
        "--plot",
        metavar="FILE.png",
        help="plot z0, z1, z2 and the command against t (default: no plot)",
    )

    rep = command_parser(
        "report", "plots and a summary of a finished run", conflict_handler="resolve"
    )
    rep.add_argument("dir", metavar="DIR", help="output directory of mrsweep run")
    rep.add_argument(
        "-o", "--output", metavar="OUTDIR", help="where the report goes (default: DIR/report)"
    )
    rep.add_argument(
        "--objective",
        choices=metrics,
        default=None,
        metavar="METRIC",
        help=f"{objective_help} (default: {objective}, or the run's first metric column "
        "without it)",
    )

    t = command_parser(
        "tune", "PID gain search over the Monte Carlo disturbances", conflict_handler="resolve"
    )
    t.add_argument("config", metavar="CONFIG", help=config_help)
    t.add_argument(
        "--objective",
        choices=metrics,
        default=objective,
        metavar="METRIC",
        help=objective_help,
    )
    t.add_argument(
        "--budget", type=int, default=200, metavar="N", help="number of gain sets to evaluate"
    )
    t.add_argument(
        "-o",
        "--output",
        metavar="FILE",
        help="TOML file for the best gains (default: <run.name>-tuned.toml)",
    )
    t.add_argument(
        "-j", "--jobs", type=int, metavar="N", help="parallel workers (default: all cores)"
    )

    f = command_parser(
        "frf", "frequency response (transmissibility) of a config", conflict_handler="resolve"
    )
    f.add_argument("config", metavar="CONFIG", help=config_help)
    # mrsweep.frf.add_arguments refines these (and adds its own).
    f.add_argument(
        "--f-min", type=float, metavar="HZ", help="lowest frequency (Hz; default: from the plant)"
    )
    f.add_argument(
        "--f-max", type=float, metavar="HZ", help="highest frequency (Hz; default: from the plant)"
    )
    f.add_argument("--points", type=int, metavar="N", help="number of frequencies (default: 40)")
    f.add_argument("-o", "--output", metavar="DIR", help="output directory (default: none)")

    sa = command_parser(
        "sensitivity", "Sobol' indices of a run of a Saltelli design", conflict_handler="resolve"
    )
    sa.add_argument("dir", metavar="DIR", help="output directory of mrsweep run")
    sa.add_argument(
        "--metric",
        choices=metrics,
        default=objective,
        metavar="METRIC",
        help="metric whose variance is apportioned",
    )
    sa.add_argument(
        "-o", "--output", metavar="FILE.json", help="write the indices as JSON (default: none)"
    )

    k = command_parser("keys", "the config keys: rules, defaults, units, what they are for")
    k.add_argument(
        "section",
        nargs="?",
        metavar="SECTION",
        help="a section (damper), or a model, law or kind (bouc-wen, pid, chirp); default: all",
    )

    if command in DELEGATED:
        mod = importlib.import_module(f"mrsweep.{DELEGATED[command]}")
        hook = getattr(mod, "add_arguments", None)
        if callable(hook):
            hook({"report": rep, "tune": t, "frf": f, "sensitivity": sa}[command])
    return p


def synopsis(width: int = 88) -> str:
    """One usage line per command (wrapped at ``width``), from the parser
    itself: the README's "Command line" block is this text (a test checks)."""
    lines = []
    for name in COMMAND_ORDER:
        sub = _subparser(build_parser(name), name)
        fmt = argparse.HelpFormatter(f"mrsweep {name}", width=10_000)
        fmt.add_usage(None, sub._actions, sub._mutually_exclusive_groups, prefix="")
        # Wrapped between whole options ("[--objective METRIC]" stays one piece).
        tokens: list[str] = []
        depth = 0
        for word in fmt.format_help().split():
            if depth > 0:
                tokens[-1] += " " + word
            else:
                tokens.append(word)
            depth += word.count("[") + word.count("(") - word.count("]") - word.count(")")
        indent = " " * (len(f"mrsweep {name}") + 1)
        line = tokens[0] + " " + tokens[1]
        for tok in tokens[2:]:
            if len(line) + 1 + len(tok) > width:
                lines.append(line)
                line = indent + tok
            else:
                line += " " + tok
        lines.append(line)
    return "\n".join(lines)


def _subparser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[name]
    raise KeyError(name)


def _command_of(argv: Sequence[str]) -> str | None:
    for a in argv:
        if not a.startswith("-"):
            return a
    return None


# ---------------------------------------------------------------- commands


def cmd_validate(args: argparse.Namespace) -> int:
    from mrsweep.config import load_config
    from mrsweep.errors import MrsweepWarning
    from mrsweep.runner import large_grid_warning

    cfg = load_config(args.config)
    big = large_grid_warning(cfg)
    if big is not None:
        warnings.warn(big, MrsweepWarning, stacklevel=2)
    from mrsweep.capacity import MAX_RUN_SCENARIOS, estimate
    from mrsweep.runner import available_cores

    print(cfg.describe())
    print(f"{cfg.n_scenarios} scenarios")
    print(estimate(cfg, available_cores(), calibrate=True).describe())
    if cfg.n_scenarios > MAX_RUN_SCENARIOS:
        print(f"note: more than the {MAX_RUN_SCENARIOS:,} scenarios one run may have")
    return EXIT_OK


def cmd_verify(args: argparse.Namespace) -> int:
    from mrsweep.output import verify_output

    problems, found, _manifest = verify_output(Path(args.dir))
    if problems:
        for p in problems:
            print(f"mrsweep: verify: {args.dir}: {p}", file=sys.stderr)
        _err(
            f"{args.dir}: {len(problems)} problem{'s' * (len(problems) != 1)}; "
            f"`mrsweep run CONFIG -o {args.dir} --resume` recomputes bad or missing parts"
        )
        return EXIT_FAILED
    print(
        f"{args.dir}: ok — {found.scenarios} scenarios in {found.total} parts, every content "
        "hash, page checksum, config hash and scenario id verified"
    )
    return EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    from mrsweep.config import load_config
    from mrsweep.errors import ConfigError
    from mrsweep.output import format_summary, pick_objective, summarize
    from mrsweep.runner import ChunkError, sweep

    cfg = load_config(args.config)
    root = Path(args.output) if args.output is not None else Path(cfg.output)
    # An objective the run does not compute: refused before anything runs.
    pick_objective(args.objective, cfg.metric_columns)
    run: Callable[..., Path] = sweep
    if args.until is not None:  # adaptive stopping (mrsweep.adaptive)
        from functools import partial

        from mrsweep.adaptive import parse_until, run_until

        metric, rel = parse_until(args.until)
        pick_objective(metric, cfg.metric_columns, "--until")
        log = partial(print, file=sys.stderr, flush=True)
        cap = args.max_replications
        run = partial(run_until, metric=metric, rel=rel, max_replications=cap, log=log)
    elif args.max_replications is not None:
        raise ConfigError("--max-replications", "needs --until METRIC:REL")
    # An --until run resumes as one (its manifest holds the batch's replications).
    again = f" --until {args.until}" if args.until is not None else ""
    try:
        out = run(
            cfg,
            output=root,
            jobs=args.jobs,
            backend=args.backend,
            resume=args.resume,
            overwrite=args.overwrite,
            progress=not args.no_progress,
            chunk_size=args.chunk_size,
            scheduler=args.scheduler,
        )
    except KeyboardInterrupt as e:
        kept = _kept(root)
        signum = interrupted_code(e) - 128
        msg = "mrsweep: interrupted"
        if signum != signal.SIGINT:
            msg += f" by {signal.Signals(signum).name}"
        if kept is not None:
            msg += (
                f"; {kept} kept in {root} "
                f"(continue with: mrsweep run {args.config} -o {root}{again} --resume)"
            )
        print(msg, file=sys.stderr, flush=True)
        return interrupted_code(e)
    except (ChunkError, OSError) as e:
        from mrsweep.runner import _error_text

        kept = _kept(root) or "no chunks"
        _err(
            f"{_error_text(e)}; {kept} kept in {root} (manifest status 'failed'; "
            f"once fixed, continue with: mrsweep run {args.config} -o {root}{again} --resume)"
        )
        return EXIT_FAILED
    print(format_summary(summarize(out, args.objective)))
    print(f"results: {out}")
    return EXIT_OK


def _kept(root: Path) -> str | None:
    """What the manifest says is kept ("5 of 12 chunks"); None without a manifest."""
    from mrsweep.output import read_manifest

    try:
        c = read_manifest(root)["chunks"]
        return f"{c['done']} of {c['total']} chunks"
    except (ValueError, KeyError, TypeError):  # ConfigError is a ValueError
        return None


def cmd_simulate(args: argparse.Namespace) -> int:
    from mrsweep.config import load_config
    from mrsweep.errors import ConfigError
    from mrsweep.output import METRIC_UNITS, command_unit
    from mrsweep.simulation import simulate, write_trace

    cfg = load_config(args.config)
    if args.output is not None and Path(args.output).suffix not in (".parquet", ".pq", ".csv"):
        raise ConfigError(
            "-o", f"trace file must end in .parquet or .csv, got {Path(args.output).name!r}"
        )
    if args.plot is not None and Path(args.plot).suffix.lower() not in (".png", ".pdf", ".svg"):
        raise ConfigError(
            "--plot", f"must be a .png (or .pdf, .svg) file, got {Path(args.plot).name!r}"
        )
    if args.every < 1 and (args.output is not None or args.plot is not None):
        raise ConfigError("--every", f"must be >= 1 to write or plot a trace, got {args.every}")
    from mrsweep.output import check_file_target

    for key, target in (("-o", args.output), ("--plot", args.plot)):
        if target is not None:  # before simulating: a bad path costs nothing
            check_file_target(Path(target), key)
    res = simulate(cfg, scenario=args.scenario, every=args.every)
    sc = cfg.scenario(args.scenario)
    # Files first, printout last: a closed stdout (`| head`) loses no file.
    lines = []
    head = f"scenario {args.scenario} (case {res.case!r}"
    if sc.swept:
        head += ", " + ", ".join(f"{k} = {v:.6g}" for k, v in sc.swept.items())
    lines.append(head + f"): {res.status} — {res.message}")
    width = max(len(m) for m in METRIC_UNITS)
    for name, unit in METRIC_UNITS.items():
        if name not in res.metrics:
            continue  # not in metrics.columns: not computed
        value = res.metrics[name]
        if name == "iso10816_zone" and value in (1.0, 2.0, 3.0, 4.0):
            unit = f"(zone {'ABCD'[int(value) - 1]})"  # the column codes A..D as 1..4
        lines.append(f"  {name:<{width}}  {value:.6g} {unit}".rstrip())
    if args.output is not None:
        write_trace(res.trace, Path(args.output))
        lines.append(f"trace: {args.output} ({len(res.trace)} rows)")
    if args.plot is not None:
        plot_trace(
            res.trace,
            Path(args.plot),
            title=f"{cfg.name}: scenario {args.scenario} ({res.case})",
            command_unit=command_unit(res.options),
        )
        lines.append(f"plot: {args.plot}")
    print("\n".join(lines))
    return EXIT_OK


def plot_trace(frame: Any, path: Path, title: str = "", command_unit: str = "") -> None:
    """z0, z1, z2 (m) and the damper command against t, as a two-panel figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(9, 6), constrained_layout=True)
    t = frame["t"].to_numpy()
    for col, label in (("z0", "z0 (base)"), ("z1", "z1"), ("z2", "z2 (object)")):
        ax1.plot(t, frame[col].to_numpy(), label=label, lw=1)
    ax1.set_ylabel("displacement (m)")
    ax1.legend(loc="upper right")
    ax1.grid(True, alpha=0.3)
    ax2.plot(t, frame["cmd"].to_numpy(), color="C3", lw=1)
    ax2.set_ylabel(f"damper command ({command_unit})" if command_unit else "damper command")
    ax2.set_xlabel("t (s)")
    ax2.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def cmd_delegated(args: argparse.Namespace) -> int:
    mod = importlib.import_module(f"mrsweep.{DELEGATED[args.command]}")
    code = mod.main(args)
    return EXIT_OK if code is None else int(code)


def cmd_keys(args: argparse.Namespace) -> int:
    from mrsweep.keys import text_table

    sys.stdout.write(text_table(args.section))
    return EXIT_OK


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "run": cmd_run,
    "validate": cmd_validate,
    "simulate": cmd_simulate,
    "verify": cmd_verify,
    "keys": cmd_keys,
    **{name: cmd_delegated for name in DELEGATED},
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mrsweep`` command; returns the exit code."""
    from mrsweep.signals import stop_signals_as_interrupts

    # From the first moment: a signal while the parser (or a config) loads is
    # an interruption like any other, not a traceback.
    with stop_signals_as_interrupts(exiting=argv is None):  # None: the command itself
        try:
            return _main(argv)
        except KeyboardInterrupt as e:
            print("mrsweep: interrupted", file=sys.stderr, flush=True)
            return interrupted_code(e)


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser(_command_of(argv)).parse_args(argv)
    except SystemExit as e:  # argparse: --help/--version (0) or a usage error (2)
        return (
            int(e.code) if isinstance(e.code, int) else (EXIT_OK if e.code is None else EXIT_USAGE)
        )
    from mrsweep.errors import ConfigError, OutputPathError

    try:
        with _printed_warnings():
            return COMMANDS[args.command](args)
    except OutputPathError as e:  # an OS condition, found before simulating
        _err(_config_error_text(e))
        return EXIT_FAILED
    except ConfigError as e:
        _err(_config_error_text(e))
        return EXIT_USAGE
    except KeyboardInterrupt as e:
        print("mrsweep: interrupted", file=sys.stderr, flush=True)
        return interrupted_code(e)
    except BrokenPipeError:
        # The reader of stdout went away (`| head`): files are written before
        # anything is printed, so only the rest of the printout is lost. Point
        # stdout at /dev/null so the interpreter's final flush stays quiet.
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        _err("stdout was closed (broken pipe); the rest of the printout is lost")
        return EXIT_FAILED
    except OSError as e:
        from mrsweep.runner import _error_text

        _err(_error_text(e))
        return EXIT_FAILED
    except Exception as e:  # noqa: BLE001 - a failure while running: exit 1, traceback kept
        traceback.print_exc()
        _err(f"{type(e).__name__}: {e}")
        return EXIT_FAILED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
