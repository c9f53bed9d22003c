"""The ``mrsweep`` command line (SPEC §9).

Exit codes: 0 success; 2 a bad config or bad usage (one line
``mrsweep: error: <key>: <rule>`` on stderr, no traceback, nothing written);
1 a failure while running (finished chunks are kept, the manifest says
"failed"); 130 interrupted (Ctrl-C / SIGINT; finished chunks are kept, the
manifest says "interrupted", ``--resume`` continues).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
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

#: Sub-commands implemented in other modules: ``mrsweep.<name>.main(args)``.
DELEGATED = ("report", "tune", "frf")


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


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser. ``command`` (the sub-command about to run) lets a
    delegated module add its own options through ``add_arguments(parser)``."""
    from mrsweep import __version__

    metrics = _metric_names()
    objective = _default_objective()
    p = argparse.ArgumentParser(
        prog="mrsweep",
        description="Monte Carlo sweeps of a two-mass vibration mount with an MR damper.",
    )
    p.add_argument("--version", action="version", version=f"mrsweep {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    r = sub.add_parser("run", help="run a sweep into an output directory of Parquet files")
    r.add_argument("config", metavar="CONFIG", help="sweep config (TOML)")
    r.add_argument("-o", "--output", metavar="DIR", help="output directory (default: run.output)")
    r.add_argument(
        "-j", "--jobs", type=int, metavar="N", help="parallel workers (default: all cores)"
    )
    r.add_argument(
        "--backend",
        choices=("threads", "loky", "dask"),
        default="threads",
        help="joblib backend (default: threads; the core releases the GIL)",
    )
    r.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="Dask scheduler address (with --backend dask; none: a local cluster)",
    )
    r.add_argument("--chunk-size", type=int, metavar="K", help="scenarios per chunk")
    mx = r.add_mutually_exclusive_group()
    mx.add_argument(
        "--resume", action="store_true", help="continue an interrupted run of this config"
    )
    mx.add_argument("--overwrite", action="store_true", help="replace an existing output directory")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument(
        "--objective",
        choices=metrics,
        default=objective,
        metavar="METRIC",
        help=f"metric the summary's best scenario minimises (default: {objective})",
    )

    v = sub.add_parser(
        "validate", help="check a config, print its scenarios and axes; writes nothing"
    )
    v.add_argument("config", metavar="CONFIG")

    s = sub.add_parser("simulate", help="run one scenario and print its metrics (and trace)")
    s.add_argument("config", metavar="CONFIG")
    s.add_argument("--scenario", type=int, default=0, metavar="K", help="scenario id (default 0)")
    s.add_argument("-o", "--output", metavar="FILE", help="write the trace (.parquet or .csv)")
    s.add_argument(
        "--every", type=int, default=1, metavar="K", help="keep every K-th step of the trace"
    )
    s.add_argument("--plot", metavar="FILE.png", help="plot z0, z1, z2 and the command against t")

    rep = sub.add_parser(
        "report", help="plots and a summary of a finished run", conflict_handler="resolve"
    )
    rep.add_argument("dir", metavar="DIR", help="output directory of mrsweep run")
    rep.add_argument("-o", "--output", metavar="OUTDIR", help="where the report goes")
    rep.add_argument("--objective", choices=metrics, default=objective, metavar="METRIC")

    t = sub.add_parser(
        "tune", help="PID gain search over the Monte Carlo disturbances", conflict_handler="resolve"
    )
    t.add_argument("config", metavar="CONFIG")
    t.add_argument("--objective", choices=metrics, default=objective, metavar="METRIC")
    t.add_argument("--budget", type=int, metavar="N", help="number of gain sets to evaluate")
    t.add_argument("-o", "--output", metavar="FILE", help="TOML file for the best gains")
    t.add_argument(
        "-j", "--jobs", type=int, metavar="N", help="parallel workers (default: all cores)"
    )

    f = sub.add_parser(
        "frf", help="frequency response (transmissibility) of a config", conflict_handler="resolve"
    )
    f.add_argument("config", metavar="CONFIG")
    f.add_argument("--f-min", type=float, metavar="HZ", help="lowest frequency (Hz)")
    f.add_argument("--f-max", type=float, metavar="HZ", help="highest frequency (Hz)")
    f.add_argument("--points", type=int, metavar="N", help="number of frequencies")
    f.add_argument("-o", "--output", metavar="FILE", help="output file")

    k = sub.add_parser(
        "keys", help="the config keys: rules, defaults, units, what they are for"
    )
    k.add_argument(
        "section",
        nargs="?",
        metavar="SECTION",
        help="a section (damper), or a model, law or kind (bouc-wen, pid, chirp)",
    )

    if command in DELEGATED:
        mod = importlib.import_module(f"mrsweep.{command}")
        hook = getattr(mod, "add_arguments", None)
        if callable(hook):
            hook({"report": rep, "tune": t, "frf": f}[command])
    return p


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
    print(cfg.describe())
    print(f"{cfg.n_scenarios} scenarios")
    return EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    from mrsweep.config import load_config
    from mrsweep.output import format_summary, summarize
    from mrsweep.runner import ChunkError, sweep

    cfg = load_config(args.config)
    root = Path(args.output) if args.output is not None else Path(cfg.output)
    try:
        out = sweep(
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
    except KeyboardInterrupt:
        kept = _kept(root)
        msg = "mrsweep: interrupted"
        if kept is not None:
            msg += (
                f"; {kept} kept in {root} "
                f"(continue with: mrsweep run {args.config} -o {root} --resume)"
            )
        print(msg, file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    except ChunkError as e:
        kept = _kept(root) or "no chunks"
        _err(f"{e}; {kept} kept in {root} (manifest status 'failed'; continue with --resume)")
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
    from mrsweep.output import METRIC_UNITS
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
    res = simulate(cfg, scenario=args.scenario, every=args.every)
    sc = cfg.scenario(args.scenario)
    head = f"scenario {args.scenario} (case {res.case!r}"
    if sc.swept:
        head += ", " + ", ".join(f"{k} = {v:.6g}" for k, v in sc.swept.items())
    print(head + f"): {res.status} — {res.message}")
    width = max(len(m) for m in METRIC_UNITS)
    for name, unit in METRIC_UNITS.items():
        print(f"  {name:<{width}}  {res.metrics[name]:.6g} {unit}".rstrip())
    if args.output is not None:
        write_trace(res.trace, Path(args.output))
        print(f"trace: {args.output} ({len(res.trace)} rows)")
    if args.plot is not None:
        plot_trace(
            res.trace, Path(args.plot), title=f"{cfg.name}: scenario {args.scenario} ({res.case})"
        )
        print(f"plot: {args.plot}")
    return EXIT_OK


def plot_trace(frame: Any, path: Path, title: str = "") -> None:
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
    ax2.set_ylabel("damper command")
    ax2.set_xlabel("t (s)")
    ax2.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def cmd_delegated(args: argparse.Namespace) -> int:
    mod = importlib.import_module(f"mrsweep.{args.command}")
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
    "keys": cmd_keys,
    **{name: cmd_delegated for name in DELEGATED},
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mrsweep`` command; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser(_command_of(argv)).parse_args(argv)
    except SystemExit as e:  # argparse: --help/--version (0) or a usage error (2)
        return (
            int(e.code) if isinstance(e.code, int) else (EXIT_OK if e.code is None else EXIT_USAGE)
        )
    from mrsweep.errors import ConfigError

    try:
        with _printed_warnings():
            return COMMANDS[args.command](args)
    except ConfigError as e:
        _err(_config_error_text(e))
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("mrsweep: interrupted", file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_FAILED
    except Exception as e:  # noqa: BLE001 - a failure while running: exit 1, traceback kept
        traceback.print_exc()
        _err(f"{type(e).__name__}: {e}")
        return EXIT_FAILED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
