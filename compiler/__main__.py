"""Command line: ``python -m compiler build|check|info``.

Exit status: 0 ok, 1 a build or a quality gate failed, 2 bad input (one line on stderr,
never a traceback).  The only place that prints, and the only place that catches SpecError.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import traceback
from pathlib import Path
from typing import Any

from . import __version__
from .errors import BuildError, SpecError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m compiler",
                description="Parallax: compile YAML specs into printable heightfields of "
                            "coloured bars that show a different picture from each direction.")
    p.add_argument("--version", action="version", version=f"parallax {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    common = _Parser(add_help=False)
    g = common.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_true", help="only errors")
    g.add_argument("-v", "--verbose", action="store_true", help="stage-by-stage log, tracebacks")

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

    i = sub.add_parser("info", parents=[common], help="summary of a compiled design")
    i.add_argument("design_dir", metavar="DESIGN_DIR", help="an out/<name>/ folder")
    return p


def _scheduler(text: str) -> str:
    from .spec.language import SCHEDULER_RE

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


def _say(args: argparse.Namespace, text: str) -> None:
    if not args.quiet:
        print(text)


def _err(text: str) -> None:
    print(text, file=sys.stderr)


def cmd_build(args: argparse.Namespace) -> int:
    from .pipeline import compile_spec, touch_stamp, write_depfile

    if (args.depfile or args.stamp) and len(args.specs) != 1:
        _err("build: --depfile and --stamp need exactly one SPEC")
        return EXIT_BAD_INPUT
    worst = EXIT_OK
    overrides = {"seed": args.seed, "effort": args.effort, "workers": args.workers,
                 "scheduler": args.scheduler}
    for spec in args.specs:
        try:
            res = compile_spec(spec, Path(args.out), quiet=args.quiet, overrides=overrides)
        except SpecError as e:
            _err(f"error: {e}")
            worst = max(worst, EXIT_BAD_INPUT)
            continue
        except BuildError as e:
            _err(f"build failed: {e}")
            if args.verbose:
                traceback.print_exception(e.__cause__ or e, file=sys.stderr)
            worst = max(worst, EXIT_FAILED)
            continue
        views = ", ".join(f"{n} {m['psnr_exact']:.1f} dB" for n, m in res.metrics["views"].items())
        _say(args, f"built {res.out_dir} ({views})")
        if args.verbose:
            for stage, t in res.timings.items():
                _say(args, f"  {stage:<32} {t:8.2f} s")
        try:
            if args.depfile:
                write_depfile(args.depfile, args.stamp or str(res.out_dir / "design.json"),
                              res.deps)
            if args.stamp:
                touch_stamp(args.stamp)
        except OSError as e:
            _err(f"build failed: cannot write {e.filename}: {e.strerror}")
            worst = max(worst, EXIT_FAILED)
    return worst


def cmd_check(args: argparse.Namespace) -> int:
    from .pipeline import prepare

    worst = EXIT_OK
    names: dict[str, str] = {}
    for spec in args.specs:
        try:
            s, targets = prepare(spec)
            if s.name in names:
                raise s.error("name", f"design name '{s.name}' is also the name of "
                              f"{names[s.name]}: both would build into the same folder")
        except SpecError as e:
            _err(f"error: {e}")
            worst = EXIT_BAD_INPUT
            continue
        names[s.name] = spec
        g = s.grid
        _say(args, f"ok {spec}: {s.name}, {g.nx}x{g.ny} bars of {g.w:g} mm, "
                   f"{len(targets)} view(s): {', '.join(t.name for t in targets)}")
    return worst


def cmd_info(args: argparse.Namespace) -> int:
    d = Path(args.design_dir)
    try:
        data: dict[str, Any] = json.loads((d / "design.json").read_text(encoding="utf-8"))
        grid = (data["bars"], data["bar_width_mm"], data["size_mm"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        _err(f"error: {d}: not a compiled design folder ({type(e).__name__}: {e})")
        return EXIT_BAD_INPUT
    metrics = data.get("metrics", {})
    heights = [h for row in data.get("heights_mm", []) for h in row]
    print(f"{data['name']}: {grid[0][0]}x{grid[0][1]} bars of {grid[1]:g} mm on a "
          f"{grid[2][0]:g} x {grid[2][1]:g} mm plate, base {data.get('base_mm', 0):g} mm")
    if heights:
        print(f"  heights {min(heights):.3f} .. {max(heights):.3f} mm above the base")
    pal = data.get("palette")
    print(f"  colours: {'palette ' + ' '.join(pal) if pal else 'full colour'}; "
          f"{len(data.get('segments', []))} side segments; seed {data.get('seed')}")
    for v in data.get("views", []):
        m = metrics.get("views", {}).get(v["name"], {})
        extra = "".join(f", {k} {m[k]:.2f} dB" for k in ("psnr_exact", "psnr_pov")
                        if isinstance(m.get(k), int | float))
        print(f"  view {v['name']}: azimuth {v['azimuth']:g}, elevation {v['elevation']:g}{extra}")
    files = sorted(str(p.relative_to(d)) for p in d.rglob("*") if p.is_file())
    print(f"  files: {' '.join(files)}")
    return EXIT_OK


def _on_sigterm(signum: int, frame: Any) -> None:
    # turn SIGTERM into an exception so a build removes its temporary folder
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as e:  # --help, --version, usage errors (status 2)
        return int(e.code or 0) if not isinstance(e.code, str) else EXIT_BAD_INPUT
    level = logging.WARNING if args.quiet else (logging.DEBUG if args.verbose else logging.INFO)
    log = logging.getLogger("parallax")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    log.addHandler(handler)
    log.setLevel(level)
    log.propagate = False
    if hasattr(signal, "SIGTERM"):
        signal.signal(signal.SIGTERM, _on_sigterm)
    commands = {"build": cmd_build, "check": cmd_check, "info": cmd_info}
    try:
        return commands[args.command](args)
    except KeyboardInterrupt:
        _err("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
