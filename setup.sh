#!/usr/bin/env bash
# mirrorenv set-up. One command installs everything and then:
#   bash setup.sh demo    renders the flagship scene (the Utah teapot on a table with neighbours) to out/teapot.png
#   bash setup.sh test    runs the whole test suite (tests/ and every notebook)
#   bash setup.sh notebooks   re-executes every notebook in place (outputs are committed)
#   bash setup.sh docs    builds the documentation site into docs/_build/html (warnings are errors)
#   bash setup.sh cycles  makes .venv-cycles with Blender's bpy (bench/bench_cycles.py's peer; ~1.5 GB)
#   bash setup.sh         installs only
# Idempotent: a second run installs nothing and starts at once.
set -euo pipefail
cd "$(dirname "$0")"

LLVM_MAJOR=19        # Dr.Jit 1.5 aborts with LLVM 14/15 (see mirrorenv/runtime/llvm.py)
PY=${PYTHON:-python3}

have_llvm() { compgen -G "/usr/lib/*/libLLVM-${LLVM_MAJOR}.so*" >/dev/null || compgen -G "/usr/lib/llvm-${LLVM_MAJOR}/lib/libLLVM*.so*" >/dev/null; }

if ! have_llvm; then
    echo "setup: installing libllvm${LLVM_MAJOR} (apt)"
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "libllvm${LLVM_MAJOR}" >/dev/null
fi

# Headless OpenGL for mirrorenv.raster: EGL and Mesa's drivers (llvmpipe without a GPU).
have_gl() { compgen -G "/usr/lib/*/libEGL.so.1" >/dev/null && compgen -G "/usr/lib/*/dri/swrast_dri.so" >/dev/null; }
if ! have_gl && command -v apt-get >/dev/null; then
    echo "setup: installing libegl1 libgl1-mesa-dri (apt)"
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libegl1 libgl1-mesa-dri >/dev/null
fi

# The viewer's browser tests (tests/test_viewer_browser.py): headless Chromium and its
# WebDriver, driven through Selenium.
if ! { command -v chromium >/dev/null && command -v chromedriver >/dev/null; } && command -v apt-get >/dev/null; then
    echo "setup: installing chromium chromium-driver (apt)"
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium chromium-driver >/dev/null
fi

# The package and its test tools go into .venv; re-installed only when pyproject.toml changes.
stamp=.venv/.mirrorenv-install
want=$(sha1sum pyproject.toml | cut -d' ' -f1)
if [ ! -x .venv/bin/python ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    echo "setup: installing mirrorenv into .venv"
    [ -x .venv/bin/python ] || "$PY" -m venv .venv
    log=$(mktemp)
    if ! .venv/bin/python -m pip install -q -e ".[test,raster,batch,viewer,docs]" >"$log" 2>&1; then
        cat "$log" >&2; rm -f "$log"; echo "setup: pip install failed" >&2; exit 1
    fi
    rm -f "$log"
    echo "$want" > "$stamp"
fi

case "${1:-install}" in
    demo)
        mkdir -p out
        .venv/bin/mirrorenv render scenes/teapot.xml -o out/teapot.png -D res=400 -D spp=64
        ;;
    test)
        shift
        # -n auto: one worker per core (pytest-xdist); --dist worksteal: each worker takes
        # half the items in order, and an idle one takes over the tail of the other's
        # (loadscope handed out the notebooks last, as scopes of one test: a 2-minute
        # notebook alone at the end). The notebooks first: the longest single items.
        .venv/bin/python -m pytest notebooks tests --nbmake -n auto --dist worksteal "$@"
        ;;
    notebooks)
        # Re-execute every notebook in place, its outputs stored with the hash of the
        # sources they came from (checked by tests/test_notebooks_outputs.py).
        .venv/bin/jupytext --sync notebooks/*.py >/dev/null
        .venv/bin/python tests/test_notebooks_outputs.py
        ;;
    docs)
        # The site's sources are docs/ (Sphinx + myst-nb; the notebooks are shown with
        # their stored outputs, never executed here). -W: a warning fails the build.
        .venv/bin/sphinx-build -W --keep-going -b html docs docs/_build/html
        ;;
    cycles)
        # Blender 4.5 as a Python module needs Python 3.11 and NumPy < 2, so it gets an
        # interpreter of its own; bench/bench_cycles.py runs Cycles through it.
        if [ ! -x .venv-cycles/bin/python ]; then
            py311=$(command -v python3.11 || true)
            [ -n "$py311" ] || { echo "setup: bpy 4.5 needs python3.11 (set PATH)" >&2; exit 1; }
            "$py311" -m venv .venv-cycles
        fi
        .venv-cycles/bin/python -m pip install -q "bpy==4.5.18" "numpy<2"
        .venv-cycles/bin/python -c "import bpy; print('setup: Blender', bpy.app.version_string, 'in .venv-cycles')"
        ;;
    install)
        .venv/bin/mirrorenv doctor
        ;;
    *)
        echo "usage: bash setup.sh [demo|test|notebooks|docs|cycles|install]" >&2
        exit 2
        ;;
esac
