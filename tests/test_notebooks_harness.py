"""The notebook harness: `pytest --nbmake` (what the README's test command runs on
notebooks/) must fail on a failing notebook and pass on a working one."""

import json
import subprocess
import sys


def _notebook(path, source: str) -> None:
    nb = {"cells": [{"cell_type": "code", "execution_count": None, "id": "c0", "metadata": {},
                     "outputs": [], "source": source}],
          "metadata": {"kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"}},
          "nbformat": 4, "nbformat_minor": 5}
    path.write_text(json.dumps(nb))


def test01_nbmake_fails_on_a_failing_notebook(tmp_path):
    good, bad = tmp_path / "good.ipynb", tmp_path / "bad.ipynb"
    _notebook(good, "import mirrorenv, mitsuba as mi\nassert mi.variant() == 'llvm_ad_rgb'")
    _notebook(bad, "assert 1 + 1 == 3, 'this notebook fails'")
    run = lambda p: subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                                    "--nbmake", str(p)], cwd=tmp_path, capture_output=True, text=True)
    ok = run(good)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    failing = run(bad)
    assert failing.returncode == 1
    assert "this notebook fails" in failing.stdout
