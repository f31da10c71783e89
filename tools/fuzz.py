"""Fuzz the command line as a hostile user would, each case in its own process (issue 25).

Cases mutate the examples (specs/*.yaml, their images, specs/filaments/*.csv, a built
design.json) and hostile inputs (FIFOs, devices, symlinks, huge image headers, broken CSV
and JSON, control characters, extreme numbers, odd flags), then run ``python -m compiler``
(check, card, info, and build with flags argparse or the spec checker refuse) in a
subprocess under RLIMIT_AS (default 2 GB) with a timeout (default 10 s).  Reported per
case: a traceback on stderr, a hang (the timeout), a peak resident size above the cap, an
exit other than 0, 1 or 2 (a signal), and an exit 2 whose message is not one line.

    .venv/bin/python tools/fuzz.py --minutes 10 --seed 0 [--report fuzz.md]

Prints one line per finding and a summary (cases per kind, exit codes, the highest peak).
Exit status 1 when anything was found.  Same seed, same cases (the time budget decides
how many are run).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable

HOSTILE_TEXT = ["", " ", "#", "#ff0000", "<script>", "\x1b[2J", "\u202e", "\x00", "\u2028", "|",
                "a" * 5000, "../../etc/passwd", "/dev/zero", "/dev/tty", "ff.fifo", "-1", "1e309",
                "nan", "inf", "-0", "0", "1e-9", "99999999999999999999", "[]", "{}", "*a", "&a",
                "!!python/object:os.system", "~", "null", "true", "0x10", "'", '"', "\\", "é", "🙂"]
HOSTILE_NUMBERS = [0, -1, 1e-9, 1e-300, 1e300, 2 ** 63, -2 ** 63, 0.5, 90, 91, 360, 1e9, 16384,
                   16385, 2 ** 31, float("nan"), float("inf")]


def yaml_scalar(v: object) -> str:
    return json.dumps(v) if isinstance(v, str) else (repr(v) if isinstance(v, float) else str(v))


class Case:
    """One fuzz case: a folder of files and the argv to run in it."""

    def __init__(self, kind: str, folder: Path) -> None:
        self.kind, self.folder, self.argv = kind, folder, []
        self.fifos: list[str] = []

    def write(self, name: str, data: bytes | str) -> Path:
        p = self.folder / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data.encode("utf-8", "surrogatepass") if isinstance(data, str) else data)
        return p

    def fifo(self, name: str) -> None:
        (self.folder / name).parent.mkdir(parents=True, exist_ok=True)
        os.mkfifo(self.folder / name)
        self.fifos.append(name)


# ---- mutations --------------------------------------------------------------------------

def mutate_bytes(rng: random.Random, data: bytes, rounds: int = 3) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randint(1, rounds)):
        op = rng.randrange(6)
        if not b:
            b += bytes([rng.randrange(256)])
        i = rng.randrange(len(b))
        if op == 0:
            b[i] ^= 1 << rng.randrange(8)
        elif op == 1:
            del b[i:i + rng.randint(1, 64)]
        elif op == 2:
            b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
        elif op == 3:
            b = b[:i]
        elif op == 4:
            j = rng.randrange(len(b))
            b[i:i] = b[j:j + rng.randint(1, 256)]
        else:
            b[i:i] = rng.choice(HOSTILE_TEXT).encode("utf-8", "surrogatepass")
    return bytes(b)


def mutate_lines(rng: random.Random, text: str) -> str:
    lines = text.split("\n")
    for _ in range(rng.randint(1, 3)):
        i = rng.randrange(len(lines))
        op = rng.randrange(5)
        if op == 0:
            del lines[i]
        elif op == 1:
            lines.insert(i, lines[rng.randrange(len(lines))])
        elif op == 2 and ":" in lines[i]:
            key = lines[i].split(":", 1)[0]
            lines[i] = f"{key}: {yaml_scalar(rng.choice(HOSTILE_NUMBERS + HOSTILE_TEXT))}"
        elif op == 3:
            lines[i] = lines[i] + rng.choice(HOSTILE_TEXT)
        else:
            lines[i] = " " * rng.randint(0, 6) + lines[i].lstrip()
    return "\n".join(lines)


def png(width: int, height: int, color_type: int = 2, depth: int = 8, rows: bytes | None = None,
        interlace: int = 0) -> bytes:
    """A PNG whose IHDR says width x height; the data is ``rows`` (compressed) or one zero row
    per line, up to 4 MB of rows (a header promising more is what is fuzzed)."""
    import struct

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    channels = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}[color_type]
    row = b"\0" * min(4 << 20, 1 + (width * channels * depth + 7) // 8)
    if rows is None:
        rows = row * max(1, min(height, (4 << 20) // len(row)))
    ihdr = struct.pack(">IIBBBBB", width, height, depth, color_type, 0, 0, interlace)
    plte = chunk(b"PLTE", b"\0\0\0\xff\xff\xff") if color_type == 3 else b""
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + plte + chunk(b"IDAT", zlib.compress(rows, 9))
            + chunk(b"IEND", b""))


def hostile_image(rng: random.Random, seeds: list[bytes]) -> bytes:
    op = rng.randrange(5)
    if op == 0:
        w, h = rng.choice([(1, 40_000_000), (40_000_000, 1), (2 ** 31 - 1, 1), (70000, 70000),
                           (65536, 2), (8000, 8000), (0, 5), (1, 1)])
        return png(w, h, rng.choice([0, 2, 6]))
    if op == 1:
        return png(rng.randint(1, 64), rng.randint(1, 64), rng.choice([0, 2, 3, 4, 6]),
                   rng.choice([8, 16]) if rng.random() < 0.7 else 1, interlace=rng.randint(0, 1))
    if op == 2:
        return zlib.compress(b"")[:0] + rng.choice([b"GIF89a", b"BM", b"RIFF\0\0\0\0WEBP",
                                                   b"\xff\xd8\xff\xe0", b""]) + os.urandom(64)
    return mutate_bytes(rng, rng.choice(seeds), rounds=4)


def hostile_filaments(rng: random.Random, seed_csv: str) -> tuple[str, bytes]:
    op = rng.randrange(7)
    if op == 0:
        return "f.csv", mutate_bytes(rng, seed_csv.encode())
    if op == 1:
        return "f.csv", mutate_lines(rng, seed_csv).encode("utf-8", "surrogatepass")
    if op == 2:
        name = rng.choice(HOSTILE_TEXT)
        field = '"' + name.replace('"', '""') + '"'
        return "f.csv", f"Brand,Name,Type,Color,TD\nX,{field},PLA,#ff0000,1.5\nY,b,PLA,#00ff00,2\n".encode(
            "utf-8", "surrogatepass")
    if op == 3:
        return "f.csv", ("Name,Color\n" + "a" * rng.choice([10, 200_000]) + ",#000000\n").encode()
    if op == 4:
        depth = rng.choice([10, 100_000])
        return "f.json", ("[" * depth + "]" * depth).encode()
    if op == 5:
        item = {"Color": rng.choice(["#ff0000", 5, None, [], "red"]),
                "TD": rng.choice(HOSTILE_NUMBERS), "Type": rng.choice(["PLA", "PETG", "x", ""])}
        text = json.dumps([item, {"Color": "#00ff00"}]).replace('"TD"', rng.choice(['"TD"', '"Color"']))
        return "f.json", text.encode()
    return "f.csv", b"Color,Color\n#000000,#ffffff\n"


# ---- case makers ------------------------------------------------------------------------

def spec_case(rng: random.Random, case: Case, seeds: dict) -> None:
    text = rng.choice(seeds["specs"])
    for name, data in seeds["images"].items():
        case.write(f"images/{name}", data)
    if rng.random() < 0.7:
        text = mutate_lines(rng, text)
    else:
        text = mutate_bytes(rng, text.encode()).decode("utf-8", "surrogateescape")
    case.write("s.yaml", text.encode("utf-8", "surrogateescape"))
    case.argv = ["check", "s.yaml"]


YAML_BOMB = ('a: &a ["x","x","x","x","x","x","x","x","x"]\nb: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]\n'
             'c: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]\nd: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]\n'
             'e: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]\nf: [*e,*e,*e,*e,*e,*e,*e,*e,*e]\n')


def hostile_value(rng: random.Random, depth: int = 0) -> object:
    op = rng.randrange(6 if depth < 3 else 3)
    if op == 0:
        return rng.choice(HOSTILE_NUMBERS)
    if op == 1:
        return rng.choice(HOSTILE_TEXT)
    if op == 2:
        return rng.choice([None, True, False, [], {}])
    if op == 3:
        return [hostile_value(rng, depth + 1) for _ in range(rng.randint(1, 4))]
    if op == 4:
        return {rng.choice(["a", "from", "max", "name", "image", "x"]): hostile_value(rng, depth + 1)}
    return [rng.choice(HOSTILE_NUMBERS) for _ in range(2)]


def structured_spec_case(rng: random.Random, case: Case, seeds: dict) -> None:
    """A valid spec with one value anywhere in it replaced (or a key added), or a YAML bomb."""
    import yaml

    case.write("img.png", seeds["images"][next(iter(seeds["images"]))])
    if rng.random() < 0.05:
        case.write("s.yaml", seeds["tiny"] + YAML_BOMB)
        case.argv = ["check", "s.yaml"]
        return
    doc = yaml.safe_load(rng.choice([seeds["tiny"], seeds["tiny_palette"].replace("FILE", "f.csv")]))
    case.write("f.csv", seeds["csv"])
    parent, key = None, None
    node = doc
    for _ in range(rng.randint(1, 4)):
        keys = list(node) if isinstance(node, dict) else list(range(len(node))) if isinstance(node, list) else []
        if not keys:
            break
        parent, key = node, rng.choice(keys)
        node = node[key]
        if not isinstance(node, dict | list) or rng.random() < 0.3:
            break
    if parent is not None:
        if rng.random() < 0.15 and isinstance(parent, dict):
            parent[rng.choice(["limits", "allow_outside", "zzz", "optimize", "name"])] = hostile_value(rng)
        else:
            parent[key] = hostile_value(rng)
    if rng.random() < 0.2:
        target = rng.choice(["fifo.png", "/dev/zero", "/dev/urandom", "loop.png", "/proc/self/mem"])
        if target == "fifo.png":
            case.fifo(target)
        elif target == "loop.png":
            (case.folder / "loop.png").symlink_to("loop.png")
        doc["views"] = [{"name": "a", "azimuth": 0, "elevation": 45, "image": target}]
    case.write("s.yaml", yaml.safe_dump(doc, allow_unicode=True))
    case.argv = ["check", "s.yaml"] + (["--allow-outside"] if rng.random() < 0.3 else [])


def image_case(rng: random.Random, case: Case, seeds: dict) -> None:
    case.write("s.yaml", seeds["tiny"])
    op = rng.randrange(8)
    if op == 0:
        case.fifo("img.png")
    elif op == 1:
        (case.folder / "img.png").symlink_to(rng.choice(["/dev/zero", "/dev/null", "/", "nowhere"]))
    else:
        case.write("img.png", hostile_image(rng, list(seeds["images"].values())))
    case.argv = ["check", "s.yaml"]


def filament_case(rng: random.Random, case: Case, seeds: dict) -> None:
    name, data = hostile_filaments(rng, seeds["csv"])
    if rng.random() < 0.1:
        case.fifo(name)
    else:
        case.write(name, data)
    if rng.random() < 0.5:
        case.write("s.yaml", seeds["tiny_palette"].replace("FILE", name))
        case.write("img.png", seeds["images"][next(iter(seeds["images"]))])
        case.argv = ["check", "s.yaml"]
    else:
        case.argv = ["card", name, "--out", "o", "--steps", "1", "--swatch-mm", "4"]


def design_case(rng: random.Random, case: Case, seeds: dict) -> None:
    data = seeds["design"]
    op = rng.randrange(4)
    if op == 0:
        data = mutate_bytes(rng, data)
    elif op == 1:
        d = json.loads(data)
        keys = list(d)
        k = rng.choice(keys)
        d[k] = rng.choice([None, [], {}, -1, 1e308, "x" * 1000, [[1e9] * 3] * 3, d.get(k)])
        data = json.dumps(d).encode()
    elif op == 2:
        data = ("[" * 100_000 + "]" * 100_000).encode()
    else:
        data = data.replace(b"{", b'{"a": 1, "a": 2, ', 1)
    if rng.random() < 0.05:
        case.fifo("d/design.json")
    else:
        case.write("d/design.json", data)
    case.argv = ["info", "d"]


FLAG_VALUES = ["", "-1", "0", "1e-9", "nan", "inf", "1e309", "abc", "/dev/null", "/dev/full",
               "s.yaml", "img.png", "o", "o/x", "ff.fifo", "\x1b[2J", "tcp://", "tcp://h:99999"]


def flags_case(rng: random.Random, case: Case, seeds: dict) -> None:
    case.write("s.yaml", seeds["tiny"])
    case.write("img.png", seeds["images"][next(iter(seeds["images"]))])
    case.write("f.csv", seeds["csv"])
    case.fifo("ff.fifo")
    if rng.random() < 0.3:
        case.write("lim.yaml", rng.choice(["image_pixels: 1\n", "bars: -1\n", "nope: 1\n", "[\n",
                                           "ray_cells: 1e99\n", "", "workers: 99999\n"]))
    cmd = rng.choice(["build", "check", "card", "info"])
    argv = {"build": [cmd, "s.yaml", "--out", rng.choice(FLAG_VALUES)],
            "check": [cmd, rng.choice(["s.yaml", *FLAG_VALUES])],
            "card": [cmd, rng.choice(["f.csv", *FLAG_VALUES]), "--out", "o"],
            "info": [cmd, rng.choice(["o", *FLAG_VALUES])]}[cmd]
    options = {"build": ["--depfile", "--stamp", "--seed", "--effort", "--workers", "--scheduler"],
               "card": ["--name", "--swatch-mm", "--steps", "--layer-mm"],
               "info": ["--max-mb"], "check": []}[cmd] + ["--limits", "-q", "-v", "--allow-outside"]
    for _ in range(rng.randint(1, 3)):
        opt = rng.choice(options)
        argv += [opt] if opt in ("-q", "-v", "--allow-outside") else \
            [opt, rng.choice(FLAG_VALUES + (["lim.yaml"] if opt == "--limits" else []))]
    if cmd == "build" and "--effort" not in argv:
        # a build that passes every check would optimise for minutes: stop it at the check
        argv += ["--effort", "nope"] if rng.random() < 0.5 else ["--workers", "x"]
    case.argv = argv


MAKERS = {"spec": spec_case, "structured": structured_spec_case, "image": image_case, "filaments": filament_case,
          "design": design_case, "flags": flags_case}


# ---- running ----------------------------------------------------------------------------

def run_case(case: Case, timeout: float, cap: int) -> dict:
    """Run the case; returns exit code, stderr, hang, peak RSS (bytes), seconds."""
    def limit() -> None:
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
        os.setsid()

    env = {**os.environ, "PYTHONPATH": str(ROOT), "PARALLAX_FUZZ": "1"}
    t0 = time.monotonic()
    proc = subprocess.Popen([PY, "-m", "compiler", *case.argv], cwd=case.folder, env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, preexec_fn=limit)
    hung = threading.Event()

    def kill() -> None:
        hung.set()
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass

    timer = threading.Timer(timeout, kill)
    timer.start()
    with proc.stderr:  # type: ignore[union-attr]
        err = proc.stderr.read()  # type: ignore[union-attr]
    _, status, usage = os.wait4(proc.pid, 0)
    timer.cancel()
    proc.returncode = os.waitstatus_to_exitcode(status)
    return {"code": proc.returncode, "stderr": err.decode("utf-8", "replace"), "hung": hung.is_set(),
            "peak": usage.ru_maxrss * 1024, "seconds": time.monotonic() - t0}


def findings(result: dict, cap: int) -> list[str]:
    out = []
    err = result["stderr"]
    if result["hung"]:
        out.append("hang")
    elif "Traceback" in err:
        out.append("traceback")
    elif result["code"] not in (0, 1, 2):
        out.append(f"exit {result['code']}")
    elif result["code"] == 2 and len(err.strip().splitlines()) != 1:
        out.append("exit 2 not one line")
    if result["peak"] > cap:
        out.append(f"peak {result['peak'] / 2**30:.2f} GB")
    return out


def load_seeds() -> dict:
    specs = [p.read_text() for p in sorted((ROOT / "specs").glob("*.yaml"))]
    images = {p.name: p.read_bytes() for p in sorted((ROOT / "specs" / "images").glob("*.png"))[:6]}
    tiny = ("name: t\nsurface: {size_mm: [8, 8], bars: [8, 8], height_mm: [0.2, 2.0], base_mm: 1.0}\n"
            "printer: {dpi: 254}\nviews:\n  - {name: a, azimuth: 0, elevation: 45, image: img.png}\n"
            "  - {name: b, azimuth: 180, elevation: 45, color: '#000000'}\n"
            "optimize: {seed: 0, effort: draft}\noutputs: []\n")
    tiny_palette = tiny.replace("printer: {dpi: 254}", "printer: {dpi: 254, palette: {from: FILE, max: 3}}")
    design = next(iter(sorted((ROOT / "out").glob("*/design.json"))), None)
    return {"specs": specs, "images": images, "tiny": tiny, "tiny_palette": tiny_palette,
            "csv": (ROOT / "specs" / "filaments" / "pla-24.csv").read_text(),
            "design": design.read_bytes() if design else b'{"format": 1}'}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds per case")
    ap.add_argument("--cap-gb", type=float, default=2.0, help="RLIMIT_AS of each case")
    ap.add_argument("--kinds", default=",".join(MAKERS), help="comma-separated case kinds")
    ap.add_argument("--report", type=Path, help="also write the summary here (Markdown)")
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    seeds = load_seeds()
    kinds = args.kinds.split(",")
    cap = int(args.cap_gb * 2 ** 30)
    counts, codes, found = Counter(), Counter(), []
    peak, t_end, n = 0, time.monotonic() + 60 * args.minutes, 0
    work = Path(tempfile.mkdtemp(prefix="parallax-fuzz-"))
    try:
        while time.monotonic() < t_end:
            kind = kinds[n % len(kinds)]
            case = Case(kind, work / f"c{n}")
            case.folder.mkdir()
            MAKERS[kind](random.Random(rng.getrandbits(64)), case, seeds)
            res = run_case(case, args.timeout, cap)
            counts[kind] += 1
            codes[res["code"]] += 1
            peak = max(peak, res["peak"])
            for f in findings(res, cap):
                line = f"{kind} case {n}: {f}: argv {case.argv!r}: {res['stderr'].strip()[-300:]!r}"
                found.append(line)
                print(line, flush=True)
                keep = work.parent / f"parallax-fuzz-case-{args.seed}-{n}"
                shutil.copytree(case.folder, keep, symlinks=True, dirs_exist_ok=True,
                                ignore=lambda d, names: [x for x in names if (Path(d) / x).is_fifo()])
            shutil.rmtree(case.folder, ignore_errors=True)
            n += 1
    finally:
        shutil.rmtree(work, ignore_errors=True)
    summary = (f"fuzz seed {args.seed}, {args.minutes:g} min: {n} cases "
               f"({', '.join(f'{k} {v}' for k, v in counts.items())}); exit codes "
               f"{dict(sorted(codes.items()))}; highest peak {peak / 2**20:.0f} MB; "
               f"{len(found)} findings")
    print(summary)
    if args.report:
        args.report.write_text(summary + "\n\n" + "\n".join(f"- {f}" for f in found) + "\n")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
