"""The LLVM guard: an LLVM known to abort Dr.Jit 1.5 gives a clear error, never an abort."""

import glob

import pytest

LLVM15 = sorted(glob.glob("/usr/lib/*/libLLVM-15.so*"))
LLVM14 = sorted(glob.glob("/usr/lib/*/libLLVM-14.so*"))


def test01_loaded_llvm_is_usable(variant_llvm_ad_rgb):
    from mirrorenv.runtime.llvm import BROKEN_MAJORS, check_llvm
    assert check_llvm()[0] not in BROKEN_MAJORS


# LLVM 15 loads, then aborts in the first kernel: the guard must catch it first. Dr.Jit
# itself rejects LLVM 14 as too old, which the guard reports as "could not load".
@pytest.mark.skipif(not (LLVM15 and LLVM14), reason="LLVM 14 and 15 not installed (.ci/run installs them)")
@pytest.mark.parametrize("lib,message", [("15", "Dr.Jit loaded LLVM 15."),
                                         ("14", "Dr.Jit could not load an LLVM library")])
@pytest.mark.parametrize("command", ["render", "doctor"])
def test02_broken_llvm_is_refused(cli, tmp_path, command, lib, message):
    out = tmp_path / "out.png"
    args = ["render", "scenes/demo.xml", "-o", out, "-D", "res=8"] if command == "render" else ["doctor"]
    res = cli(*args, env={"DRJIT_LIBLLVM_PATH": (LLVM15 if lib == "15" else LLVM14)[0]})
    assert res.returncode == 1, res.stderr
    assert "LLVM ERROR" not in res.stderr
    assert f"mirrorenv {command}: error: mirrorenv: {message}" in res.stderr
    assert "apt-get install -y libllvm19" in res.stderr
    assert "DRJIT_LIBLLVM_PATH=" in res.stderr
    assert not out.exists()


def test03_missing_llvm_is_refused(cli, tmp_path):
    out = tmp_path / "out.png"
    res = cli("render", "scenes/demo.xml", "-o", out, env={"DRJIT_LIBLLVM_PATH": str(tmp_path / "nope.so")})
    assert res.returncode == 1
    assert "mirrorenv render: error: mirrorenv: Dr.Jit could not load an LLVM library" in res.stderr
    assert not out.exists()


def test04_doctor_reports(cli):
    res = cli("doctor")
    assert res.returncode == 0, res.stderr
    for key in ("python", "mitsuba", "drjit", "llvm", "variant", "threads", "kernel cache"):
        assert any(line.startswith(key) for line in res.stdout.splitlines()), key
    assert "3.9.1" in res.stdout and "1.5.0" in res.stdout
    assert res.stdout.rstrip().endswith("ok")
