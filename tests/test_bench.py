"""The benchmarks still run: `bench/run.py --quick` (tiny sizes) exits 0 and every
benchmark prints at least one ratio against its same-run baseline. No timing is
asserted here: speed is reported by the benchmarks, never tested."""

import re
import subprocess
import sys

from conftest import REPO


def test01_quick_benchmarks_run_and_report_ratios():
    res = subprocess.run([sys.executable, str(REPO / "bench" / "run.py"), "--quick"], cwd=REPO,
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    names = sorted(p.stem for p in (REPO / "bench").glob("bench_*.py"))
    assert names, "no benchmarks found"
    sections = re.split(r"^== (bench_\w+)$", res.stdout, flags=re.M)
    reported = {sections[i]: sections[i + 1] for i in range(1, len(sections) - 1, 2)}
    for name in names:
        assert name in reported, name
        assert re.search(r"ours .*, baseline .*, ratio \d", reported[name]), name
