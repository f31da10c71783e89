"""tools/fuzz.py (issue 25): what it counts as a finding, and a short real run of every case
kind (each case a ``python -m compiler`` subprocess under RLIMIT_AS).  The 10-minute run of
the issue is ``.venv/bin/python tools/fuzz.py --minutes 10 --seed 25``."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

import fuzz  # noqa: E402

CAP = 2 << 30


def result(code: int = 2, stderr: str = "error: x.yaml:1:1: bad (fix)\n", hung: bool = False,
           peak: int = 100 << 20) -> dict:
    return {"code": code, "stderr": stderr, "hung": hung, "peak": peak, "seconds": 0.2}


def test_findings_classify_each_failure() -> None:
    assert fuzz.findings(result(), CAP) == []
    assert fuzz.findings(result(0, ""), CAP) == []
    assert fuzz.findings(result(-9, "", hung=True), CAP) == ["hang"]
    assert fuzz.findings(result(1, "Traceback (most recent call last):\n ..."), CAP) == ["traceback"]
    assert fuzz.findings(result(-11, ""), CAP) == ["exit -11"]
    assert fuzz.findings(result(2, "error: a\nerror: b\n"), CAP) == ["exit 2 not one line"]
    assert fuzz.findings(result(peak=3 << 30), CAP) == ["peak 3.00 GB"]


def test_a_short_run_of_every_kind(tmp_path: Path) -> None:
    report = tmp_path / "fuzz.md"
    code = fuzz.main(["--minutes", "0.01", "--seed", "1", "--report", str(report)])
    text = report.read_text()
    assert code == 0, text
    assert "0 findings" in text and "cases" in text
