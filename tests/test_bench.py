"""The benchmarks still run: `bench/run.py --smoke` (the `--quick` sizes, each benchmark
ending after its first ratio) exits 0 and every benchmark prints a ratio against its
same-run baseline. A smoke run, not a measurement: no timing is asserted here (speed is
reported by the benchmarks, `bench/run.py` without `--smoke`, never tested)."""

import re
import subprocess
import sys

import pytest

from conftest import REPO


@pytest.mark.slow      # over 10 s (still run by the suite)
def test01_every_benchmark_runs_and_reports_a_ratio():
    res = subprocess.run([sys.executable, str(REPO / "bench" / "run.py"), "--smoke"], cwd=REPO,
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    names = sorted(p.stem for p in (REPO / "bench").glob("bench_*.py"))
    assert names, "no benchmarks found"
    sections = re.split(r"^== (bench_\w+)$", res.stdout, flags=re.M)
    reported = {sections[i]: sections[i + 1] for i in range(1, len(sections) - 1, 2)}
    for name in names:
        assert name in reported, name
        assert re.search(r"ours .*, baseline .*, ratio \d", reported[name]), name
