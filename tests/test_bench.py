"""The benchmarks still run: `bench/run.py --smoke NAME` (the `--quick` sizes, each
benchmark ending after its first ratio) exits 0 and prints a ratio against its same-run
baseline, for every `bench/bench_*.py`. A smoke run, not a measurement: no timing is
asserted here (speed is reported by the benchmarks, `bench/run.py` without `--smoke`,
never tested). One test per benchmark, so that the suite's workers share them."""

import re
import subprocess
import sys

import pytest

from conftest import REPO

BENCHMARKS = sorted(p.stem for p in (REPO / "bench").glob("bench_*.py"))


def test00_there_are_benchmarks():
    assert len(BENCHMARKS) >= 10, BENCHMARKS


@pytest.mark.parametrize("name", BENCHMARKS)
def test01_benchmark_runs_and_reports_a_ratio(name):
    res = subprocess.run([sys.executable, str(REPO / "bench" / "run.py"), "--smoke", name],
                         cwd=REPO, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    sections = re.split(r"^== (bench_\w+)$", res.stdout, flags=re.M)
    reported = {sections[i]: sections[i + 1] for i in range(1, len(sections) - 1, 2)}
    assert list(reported) == [name], res.stdout[-2000:]
    # A benchmark against an optional peer (bench_cycles: Blender's bpy, in its own
    # interpreter) says so in one line when the peer is not installed.
    missing = re.search(rf"^{name}: no .*: skipped$", reported[name], flags=re.M)
    if missing:
        pytest.skip(missing.group(0))
    assert re.search(r"ours .*, baseline .*, ratio \d", reported[name]), reported[name][-2000:]
