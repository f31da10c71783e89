"""Command line: ``python -m compiler build|check|info``.

Exit status: 0 ok, 1 a build or a quality gate failed, 2 bad input (one line on stderr,
never a traceback), 130 / 143 interrupted by SIGINT / SIGTERM.  The only place that prints,
and the only place that catches SpecError; every line printed has its terminal control
characters escaped (``errors.printable``).
"""

from __future__ import annotations

import os
import platform
import signal


def _early_exit(signum: int, _frame: object) -> None:
    """Until main installs its handlers (and after it restores them): a SIGINT or SIGTERM
    ends the process at once, "interrupted", 128 + signal, no traceback (nothing is written
    before main's handlers are in place, so there is nothing to clean up)."""
    os.write(2, b"interrupted\n")
    os._exit(128 + signum)


if __name__ == "__main__":  # python -m compiler: before the heavy imports (numpy, yaml, ...)
    for _sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(_sig, _early_exit)


def _pin_blas_kernel() -> None:
    """Set OPENBLAS_CORETYPE, unless the user did, before NumPy loads OpenBLAS.

    OpenBLAS picks its kernels by CPU at load time, and kernels for different CPUs round
    differently (FMA or not, other blockings), so the optimiser's designs differed in the
    last bits between CI runners (issue 18: 4.6e-8 mm).  design.json is quantised to what a
    printer can make (design.quantize), which hides such differences unless a value sits on a
    rounding boundary; pinning one conservative kernel per architecture removes them: every
    x86-64 machine with AVX2 and FMA (nearly every runner) computes with the Haswell kernels
    (AVX-512 machines included), older ones with Sandybridge (AVX) or Nehalem (SSE4.2), which
    this OpenBLAS (scipy-openblas, DYNAMIC_ARCH) accepts; aarch64 machines with ARMV8.
    """
    if "OPENBLAS_CORETYPE" in os.environ:
        return
    machine = platform.machine().lower()
    core = None
    if machine in ("x86_64", "amd64"):
        flags: set[str] = set()
        try:
            with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
                for line in f:
                    if line.startswith("flags"):
                        flags = set(line.split(":", 1)[1].split())
                        break
        except OSError:
            return
        core = ("Haswell" if {"avx2", "fma"} <= flags else "Sandybridge" if "avx" in flags
                else "Nehalem" if "sse4_2" in flags else None)
    elif machine in ("aarch64", "arm64"):
        core = "ARMV8"
    if core:
        os.environ["OPENBLAS_CORETYPE"] = core


_pin_blas_kernel()

import argparse  # noqa: E402  (after the kernel is pinned: numpy may come with any import)
import logging  # noqa: E402
import sys  # noqa: E402
import traceback  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from . import __version__  # noqa: E402
from .errors import BuildError, SpecError, on_signal, printable, reset_interrupts  # noqa: E402

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        # one line: what is wrong and where the usage is
        _err(f"{self.prog}: error: {message} (see {self.prog} --help)")
        sys.exit(EXIT_BAD_INPUT)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m compiler",
                description="Parallax: compile YAML specs into printable heightfields of "
                            "coloured bars that show a different picture from each direction.")
    p.add_argument("--version", action="version", version=f"parallax {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    common = _Parser(add_help=False)
    g = common.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_true", help="no progress and no summary: only warnings and errors")
    g.add_argument("-v", "--verbose", action="store_true", help="stage-by-stage log, tracebacks")
    common.add_argument("--allow-outside", action="store_true",
                        help="read files outside each spec's folder (lets a spec's allow_outside: true count)")
    common.add_argument("--limits", metavar="FILE", help="YAML/JSON file of limits: keys for every spec "
                        "(a spec's own limits: can only lower them)")

    b = sub.add_parser("build", parents=[common], help="compile specs into DIR/<name>/")
    b.add_argument("specs", nargs="+", metavar="SPEC", help="spec YAML file(s)")
    b.add_argument("--out", required=True, metavar="DIR", help="output root folder")
    b.add_argument("--depfile", metavar="F", help="write a make depfile (one SPEC only)")
    b.add_argument("--stamp", metavar="F", help="make target named in the depfile and touched "
                   "on success (one SPEC only)")
    b.add_argument("--seed", type=_seed, metavar="N", help="override optimize.seed")
    b.add_argument("--effort", choices=("draft", "normal", "best"),
                   help="override optimize.effort")
    b.add_argument("--workers", type=int, metavar="N",
                   help="override optimize.workers (tiled builds: local Dask worker processes)")
    b.add_argument("--scheduler", type=_scheduler, metavar="ADDRESS",
                   help="override optimize.scheduler: run tiles on the Dask cluster at tcp://HOST:PORT")

    c = sub.add_parser("check", parents=[common], help="validate specs and images, build nothing")
    c.add_argument("specs", nargs="+", metavar="SPEC")

    k = sub.add_parser("card", parents=[common], help="a calibration print of a filament "
                       "list: each filament over each other, 1..N layers thick")
    k.add_argument("filaments", metavar="FILAMENTS", help="filament list (.csv or .json)")
    k.add_argument("--out", required=True, metavar="DIR", help="writes DIR/<name>/")
    k.add_argument("--name", metavar="NAME", help="card name (default card-<file stem>)")
    k.add_argument("--swatch-mm", type=float, default=8.0, metavar="MM",
                   help="swatch side (default 8)")
    k.add_argument("--steps", type=_positive_int, default=4, metavar="N",
                   help="top bands of 1..N layers (default 4)")
    k.add_argument("--layer-mm", type=float, default=0.2, metavar="MM", help="default 0.2")

    i = sub.add_parser("info", parents=[common], help="summary of a compiled design")
    i.add_argument("design_dir", metavar="DESIGN_DIR", help="an out/<name>/ folder")
    i.add_argument("--max-mb", type=_positive_int, default=None, metavar="N",
                   help="read design.json up to N MB (default 256)")
    return p


def _scheduler(text: str) -> str:
    from .spec.keys import SCHEDULER_RE

    if not SCHEDULER_RE.fullmatch(text):
        raise argparse.ArgumentTypeError(f"not a Dask scheduler address: {text!r} (expected tcp://HOST:PORT)")
    return text


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 0 <= v < 2**32:
        raise argparse.ArgumentTypeError(f"must be in [0, 2**32), got {v}")
    return v


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 1 <= v <= 1 << 20:
        raise argparse.ArgumentTypeError(f"must be in [1, {1 << 20}], got {v}")
    return v


def _say(args: argparse.Namespace, text: str) -> None:
    if not args.quiet:
        print(printable(text))


def _err(text: str) -> None:
    print(printable(text), file=sys.stderr)


def _usage_problem(args: argparse.Namespace) -> str | None:
    """A mistake in build's options that would only show after the build (exit 2 first)."""
    if (args.depfile or args.stamp) and len(args.specs) != 1:
        return "build: --depfile and --stamp need exactly one SPEC"
    if not args.out.strip():
        return "build: --out is empty (name the output folder, e.g. --out out)"
    from .build.publish import out_problem
    from .model.outputs import make_problem

    problem = out_problem(args.out)
    if problem:
        return f"build: --out {args.out!r}: {problem} (name a folder, e.g. --out out)"
    for flag, value in (("--depfile", args.depfile), ("--stamp", args.stamp)):
        if value is None:
            continue
        if not value.strip():
            return f"build: {flag} is empty (name a file, e.g. out/.deps/x.mk)"
        if Path(value).is_dir():
            return f"build: {flag} {value!r} is a directory (name a file inside it)"
    if args.depfile and args.stamp and os.path.realpath(args.depfile) == os.path.realpath(args.stamp):
        return f"build: --depfile and --stamp both name {args.depfile!r} (name two files)"
    # the depfile's target: the stamp, or DIR/<name>/design.json
    target = args.stamp or (args.out if args.depfile else None)
    problem = make_problem(target) if target else None
    if problem:
        return (f"build: {'--stamp' if args.stamp else '--out'} {target!r} has {problem}, "
                "which make cannot read in a depfile (rename it)")
    return None


def _checked(args: argparse.Namespace, overrides: dict[str, Any]) -> list[str]:
    """Every error of the build's specs, found before anything is built: each spec and its
    images, design names shared by two specs, an output folder that is not a previous
    build, a depfile or stamp that would overwrite what the build did not write."""
    from .build.pipeline import prepare

    found: list[str] = []
    first: dict[str, str] = {}
    for spec in args.specs:
        try:
            if any(os.path.realpath(spec) == os.path.realpath(f) for f in first.values()):
                raise SpecError("is given twice", file=spec, hint="name each spec once")
            s, _ = prepare(spec, overrides)
            if s.name in first:
                raise _twin_error(s, first[s.name])
            first[s.name] = spec
            _check_destinations(args, s)
        except SpecError as e:
            found.append(f"error: {e}")
    return found


def _check_destinations(args: argparse.Namespace, s: Any) -> None:
    """SpecError if the build of ``s`` may not write where it would (out/<name>, the
    depfile, the stamp: ``publish.check_replaceable``, ``publish.make_file_problem``)."""
    from .build.publish import check_replaceable, dependencies, make_file_problem

    out_dir = Path(args.out) / s.name
    check_replaceable(out_dir)
    for flag, value, kind in (("--depfile", args.depfile, "depfile"), ("--stamp", args.stamp, "stamp")):
        problem = make_file_problem(value, kind, dependencies(s), out_dir) if value else None
        if problem:
            raise SpecError(f"{flag} {problem}", file=value,
                            hint=f"name another file, e.g. out/.{'deps' if kind == 'depfile' else 'stamps'}"
                                 f"/{Path(s.file).stem}{'.mk' if kind == 'depfile' else ''}")


def _twin_error(s: Any, other: str) -> SpecError:
    return s.error("name", f"design name '{s.name}' is also the name of {other}: both would "
                   "build into the same folder", "give one of them another name")


def cmd_build(args: argparse.Namespace) -> int:
    from .build.pipeline import compile_spec, touch_stamp

    problem = _usage_problem(args)
    if problem:
        _err(problem)
        return EXIT_BAD_INPUT
    overrides = {"seed": args.seed, "effort": args.effort, "workers": args.workers,
                 "scheduler": args.scheduler}
    found = _checked(args, overrides)
    for line in found:
        _err(line)
    if found:
        return EXIT_BAD_INPUT
    worst = EXIT_OK
    before = _write_make_files(args) if (args.depfile or args.stamp) else None
    for spec in args.specs:
        try:
            res = compile_spec(spec, Path(args.out), quiet=args.quiet, overrides=overrides,
                               before_publish=before)
            if args.stamp:
                touch_stamp(args.stamp)  # prepared before publishing: this only dates it
        except SpecError as e:
            _err(f"error: {e}")
            worst = max(worst, EXIT_BAD_INPUT)
            continue
        except (BuildError, OSError) as e:
            _err(f"build failed: {e}" if not isinstance(e, OSError) else
                 f"build failed: cannot date {args.stamp}: {e.strerror}")
            if args.verbose:
                traceback.print_exception(e.__cause__ or e, file=sys.stderr)
            worst = max(worst, EXIT_FAILED)
            continue
        views = ", ".join(f"{n} ideal {m['psnr_ideal']:.1f} / lit {m['psnr_lit']:.1f} dB"
                          for n, m in res.metrics["views"].items())
        alike = ", ".join(f"{v} {f} looks like {o}" for v, f, o in res.metrics.get("not_distinct", []))
        alike = f"; not distinct: {alike}" if alike else ""
        _say(args, f"built {res.out_dir} ({views}{alike})")
        if args.verbose:
            for stage, t in res.timings.items():
                _say(args, f"  {stage:<32} {t:8.2f} s")
    return worst


def _write_make_files(args: argparse.Namespace) -> Any:
    """-> before_publish for compile_spec: check again, write the depfile and prepare the stamp
    (so that a full disk fails the build before it publishes, not after)."""
    from .build.publish import dependencies, prepare_stamp, write_depfile

    def job(spec: Any) -> None:
        _check_destinations(args, spec)
        target = args.stamp or str(Path(args.out) / spec.name / "design.json")
        for path, write in ((args.depfile, lambda: write_depfile(args.depfile, target, dependencies(spec))),
                            (args.stamp, lambda: prepare_stamp(args.stamp))):
            if path is None:
                continue
            try:
                write()
            except OSError as e:  # named by the file asked for, not by a temporary one
                raise BuildError(f"cannot write {path}: {e.strerror}") from e
    return job


def cmd_check(args: argparse.Namespace) -> int:
    from .build.pipeline import prepare

    worst = EXIT_OK
    names: dict[str, str] = {}
    for spec in args.specs:
        try:
            s, targets = prepare(spec)
            if s.name in names:
                raise _twin_error(s, names[s.name])
        except SpecError as e:
            _err(f"error: {e}")
            worst = EXIT_BAD_INPUT
            continue
        names[s.name] = spec
        g = s.grid
        _say(args, f"ok {spec}: {s.name}, {g.nx}x{g.ny} bars of {g.w:g} mm, "
                   f"{len(targets)} view(s): {', '.join(t.name for t in targets)}")
    return worst


def cmd_card(args: argparse.Namespace) -> int:
    from .build.card import write_card
    from .fdm.bands import BandRules

    problem = _card_problem(args)
    if problem:
        _err(f"error: card: {problem}")
        return EXIT_BAD_INPUT
    try:
        paths = write_card(args.filaments, args.out, args.name, args.swatch_mm, args.steps,
                           rules=BandRules(layer_mm=args.layer_mm))
    except SpecError as e:
        _err(f"error: {e}")
        return EXIT_BAD_INPUT
    except OSError as e:
        _err(f"card failed: {e.strerror}: {e.filename}")
        return EXIT_FAILED
    _say(args, f"wrote {paths[0].parent} ({len(paths)} files)")
    return EXIT_OK


#: card options: flag -> (lowest, highest, hint); a layer under 0.01 mm no FDM printer makes
CARD_RANGES: dict[str, tuple[float, float, str]] = {
    "--layer-mm": (0.01, 1.0, "FDM layers are typically 0.05 to 0.3 mm"),
    "--swatch-mm": (0.5, 100.0, "swatches are typically 4 to 10 mm"),
    "--steps": (1, 16, "a card shows top bands of 1 to N layers"),
}


def _card_problem(args: argparse.Namespace) -> str | None:
    """The first of card's options out of its range, said with its flag, or None."""
    from .build.publish import out_problem

    for flag, (lo, hi, hint) in CARD_RANGES.items():
        v = getattr(args, flag[2:].replace("-", "_"))
        if not lo <= v <= hi:  # NaN too
            return f"{flag} must be in [{lo:g}, {hi:g}], got {v:g} ({hint})"
    problem = out_problem(args.out) if args.out.strip() else "is empty"
    if problem:
        return f"--out {args.out!r}: {problem} (name a folder, e.g. --out out)"
    return None


def cmd_info(args: argparse.Namespace) -> int:
    from .spec.designcheck import MAX_DESIGN_BYTES, read_design, summary

    cap = args.max_mb << 20 if args.max_mb else MAX_DESIGN_BYTES
    try:
        data = read_design(args.design_dir, cap)
    except SpecError as e:
        _err(f"error: {e}")
        return EXIT_BAD_INPUT
    for line in summary(data, args.design_dir):
        print(printable(line))
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as e:  # --help, --version, usage errors (status 2)
        return int(e.code or 0) if not isinstance(e.code, str) else EXIT_BAD_INPUT
    level = logging.WARNING if args.quiet else (logging.DEBUG if args.verbose else logging.INFO)
    log = logging.getLogger("parallax")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_PrintableFormatter("%(message)s"))
    log.addHandler(handler)
    log.setLevel(level)
    log.propagate = False
    commands = {"build": cmd_build, "check": cmd_check, "info": cmd_info, "card": cmd_card}
    from .spec.trust import GRANT, Grant

    token = GRANT.set(Grant(bool(getattr(args, "allow_outside", False)), getattr(args, "limits", None)))
    reset_interrupts()
    old = _install_signals()
    hook, sys.unraisablehook = sys.unraisablehook, _unraisable
    try:
        return commands[args.command](args)
    except KeyboardInterrupt as e:  # errors.Interrupted carries the signal
        _err("interrupted")
        return int(getattr(e, "status", 128 + signal.SIGINT))
    finally:
        sys.unraisablehook = hook
        _restore_signals(old)
        GRANT.reset(token)
        log.removeHandler(handler)


class _PrintableFormatter(logging.Formatter):
    """Log lines with terminal control characters escaped (tracebacks of -v stay as they are)."""

    def formatMessage(self, record: logging.LogRecord) -> str:
        return printable(super().formatMessage(record))


def _unraisable(u: Any) -> None:
    """An interrupt raised where Python can only print it (a ctypes callback inside numba's
    compiler, a __del__) is not printed: on_signal recorded it and the stage raises it."""
    if isinstance(u.exc_value, KeyboardInterrupt):
        return
    sys.__unraisablehook__(u)


def _install_signals() -> dict[int, Any]:
    """SIGINT and SIGTERM raise errors.Interrupted (main thread only); the old handlers."""
    old: dict[int, Any] = {}
    for sig in (signal.SIGINT, getattr(signal, "SIGTERM", None)):
        if sig is None:
            continue
        try:
            old[sig] = signal.signal(sig, on_signal)
        except ValueError:  # not the main thread
            pass
    return old


def _restore_signals(old: dict[int, Any]) -> None:
    for sig, h in old.items():
        signal.signal(sig, h)


if __name__ == "__main__":
    sys.exit(main())
