"""Every command of the README, of the gallery (scenes/README.md) and of the documentation
site's pages (docs/**/*.md) works as printed, from a new empty folder outside the
repository.

Each fenced ```bash block runs in ``bash -euo pipefail`` and each ```python block as a
script, in its own fresh temporary folder, with this virtual environment's ``bin/``
first on ``PATH`` (so ``mirrorenv``, ``python`` and ``jupyter`` are the installed
ones). Nothing of the repository is reachable from there but the installed package:
a block that reads ``scenes/...`` or ``mirrorenv/data/...`` fails, as it would for a
user. After a bash block, every file named by ``-o FILE`` must exist (for
``mirrorenv mitsuba``: with the film's ``.exr``).

Conventions for README authors (the test collects new blocks by itself):

* Blocks are self-contained: define your inputs (bundled data by name:
  ``mirrorenv.data.hdri("courtyard")``, ``mirrorenv render teapot``, ``hdri/NAME.exr`` in
  scene files), keep sizes small enough for CI (a few seconds).
* Input files a block cannot reasonably make itself are *placeholders*: files named in
  :data:`PLACEHOLDERS` are made by this test in the folder before a block that names
  them runs (add yours there, with a maker function).
* A file that a page shows in full (a scene in an ```xml block) is marked
  ``<!-- readme-test: file NAME -->`` on the line above its fence: the block's text is
  written as ``NAME`` into the folder of every block, of any page, that names ``NAME``.
* Only a command that truly cannot run in CI (it installs software, runs this suite,
  needs hardware CI lacks) may be skipped, with an HTML comment on the line right
  above the fence, giving the reason: ``<!-- readme-test: skip (REASON) -->``.
* Other fences (```xml, ```text, plain ```) are not executed; the gallery's commands
  are ```bash blocks.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", REPO / "scenes" / "README.md",
        *sorted(p for p in (REPO / "docs").rglob("*.md") if "_build" not in p.parts)]
RUN_LANGS = ("bash", "python")
SKIP = re.compile(r"<!--\s*readme-test:\s*skip\s*\((?P<reason>[^)]+)\)\s*-->")
FILE = re.compile(r"<!--\s*readme-test:\s*file\s+(?P<name>[\w.-]+)\s*-->")
FENCE = re.compile(r"^(?P<indent> {0,3})(?P<fence>`{3,}|~{3,})(?P<lang>[\w+-]*)[^\n]*$")


@dataclass
class Block:
    doc: Path
    line: int           # 1-based line of the opening fence
    lang: str
    code: str
    skip: str | None    # the reason, when marked skip
    file: str | None = None   # the file name, when marked ``file NAME``

    @property
    def id(self) -> str:
        return f"{self.doc.relative_to(REPO)}:{self.line}:{self.lang}"


def blocks(doc: Path) -> list[Block]:
    """The fenced code blocks of a Markdown file (CommonMark fences, ``` or ~~~)."""
    lines = doc.read_text().splitlines()
    out, i = [], 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, lang, start = m["fence"], m["lang"].lower(), i
        j = i + 1
        while j < len(lines) and not lines[j].strip().startswith(fence):
            j += 1
        above = next((lines[k] for k in range(start - 1, -1, -1) if lines[k].strip()), "")
        skip, file = SKIP.search(above), FILE.search(above)
        out.append(Block(doc, start + 1, lang, "\n".join(lines[start + 1:j]) + "\n",
                         skip["reason"].strip() if skip else None,
                         file["name"] if file else None))
        i = j + 1
    return out


ALL = [b for doc in DOCS for b in blocks(doc)]
RUNNABLE = [b for b in ALL if b.lang in RUN_LANGS]


# ----------------------------------------------------------------------------------
# Placeholders: input files that README commands name, made here for real
# ----------------------------------------------------------------------------------

def _venv_python() -> str:
    return sys.executable


def _copy_notebook(name: str):
    """A stored notebook copied out of the repository, as a user would."""
    def make(folder: Path) -> None:
        shutil.copy(REPO / "notebooks" / name, folder / name)
    make.__name__ = f"copy_{name}"
    return make


def _shown_file(block: Block):
    """A file a page shows in full (``<!-- readme-test: file NAME -->``), as printed."""
    def make(folder: Path) -> None:
        (folder / block.file).write_text(block.code)
    make.__name__ = f"write_{block.file}"
    return make


#: File name -> function(folder) that makes it (and perhaps its companions).
PLACEHOLDERS = {
    **{p.name: _copy_notebook(p.name) for p in sorted((REPO / "notebooks").glob("*.ipynb"))},
    **{b.file: _shown_file(b) for b in ALL if b.file},
}


def _prepare(block: Block, folder: Path) -> None:
    done = set()
    for name, make in PLACEHOLDERS.items():
        if re.search(rf"(?<![\w./-]){re.escape(name)}(?![\w-])", block.code) and make not in done:
            make(folder)
            done.add(make)


def _env(folder: Path) -> dict:
    env = dict(os.environ)
    venv_bin = str(Path(sys.executable).parent)
    env["PATH"] = venv_bin + os.pathsep + env.get("PATH", "")
    env["VIRTUAL_ENV"] = str(Path(sys.executable).parents[1])
    env["MPLBACKEND"] = "Agg"
    env.pop("PYTHONPATH", None)          # only the installed package, as a user has it
    env["PWD"] = str(folder)
    return env


def _outputs(code: str) -> list[str]:
    """Files named by ``-o FILE`` in a shell block (quotes stripped, comments off)."""
    names = []
    for line in code.splitlines():
        line = line.split(" #", 1)[0]
        for m in re.finditer(r"(?:^|\s)(?:-o|--output)\s+(\"[^\"]+\"|'[^']+'|\S+)", line):
            names.append(m.group(1).strip("'\""))
    return names


def _exists(folder: Path, name: str, code: str) -> bool:
    if "{face}" in name or "*" in name or "$" in name:
        return True                      # patterns and shell expressions: not checked here
    p = folder / name
    if p.exists() or ("mitsuba" in code and p.with_suffix(".exr").exists()):
        return True
    # --sensor all / --turntable N write OUT_<sensor> / OUT_000 ... beside -o's name
    line = next((ln for ln in code.splitlines() if name in ln), "")
    if "--sensor all" in line or "--turntable" in line:
        return any(folder.glob(f"{p.stem}_*{p.suffix}"))
    return False


# ----------------------------------------------------------------------------------
# Tests
# ----------------------------------------------------------------------------------

def test01_docs_have_runnable_blocks_and_skips_give_reasons():
    assert all(d.is_file() for d in DOCS)
    assert len(RUNNABLE) >= 8, [b.id for b in RUNNABLE]
    assert any(d.parent.name == "docs" for d in DOCS), "the site's pages are collected too"
    names = [b.file for b in ALL if b.file]
    assert len(names) == len(set(names)), f"two blocks make the same file: {names}"
    for b in ALL:
        if b.skip is not None:
            assert b.lang in RUN_LANGS and len(b.skip) >= 10, f"{b.id}: skip needs a reason"
    # Commands are in fences the test runs: a gallery command in a plain ``` fence
    # would silently escape it.
    untagged = [b.id for b in ALL if b.lang == "" and re.search(r"^\s*(mirrorenv|python)\b", b.code, re.M)]
    assert not untagged, f"tag these blocks ```bash so that they are tested: {untagged}"


@pytest.mark.parametrize("block", RUNNABLE, ids=lambda b: b.id)
def test02_block_runs_as_printed_from_an_empty_folder(block, tmp_path):
    if block.skip:
        pytest.skip(f"marked in {block.doc.name}: {block.skip}")
    folder = tmp_path / "fresh"
    folder.mkdir()
    _prepare(block, folder)
    if block.lang == "bash":
        cmd = ["bash", "-euo", "pipefail", "-c", block.code]
    else:
        (tmp_path / "snippet.py").write_text(block.code)
        cmd = [sys.executable, str(tmp_path / "snippet.py")]
    r = subprocess.run(cmd, cwd=folder, env=_env(folder), capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, (f"{block.id} failed (exit {r.returncode}) in an empty folder:\n"
                               f"{block.code}\n--- stdout\n{r.stdout[-3000:]}\n--- stderr\n"
                               f"{r.stderr[-3000:]}")
    if block.lang == "bash":
        missing = [n for n in _outputs(block.code) if not _exists(folder, n, block.code)]
        assert not missing, f"{block.id}: -o files not written: {missing}"


def test03_the_parser_finds_fences_and_skip_marks(tmp_path):
    doc = tmp_path / "x.md"
    doc.write_text("text\n\n<!-- readme-test: skip (needs a GPU to run) -->\n```bash\nnvidia-smi\n```\n"
                   "```python\nprint(1)\n```\n~~~bash\necho ~\n~~~\n```\nplain\n```\n")
    got = [(b.lang, b.code.strip(), b.skip) for b in blocks(doc)]
    assert got == [("bash", "nvidia-smi", "needs a GPU to run"), ("python", "print(1)", None),
                   ("bash", "echo ~", None), ("", "plain", None)]
    doc.write_text("<!-- readme-test: file a.xml -->\n```xml\n<scene/>\n```\n```bash\ncat a.xml\n```\n")
    shown = blocks(doc)
    assert [(b.lang, b.file) for b in shown] == [("xml", "a.xml"), ("bash", None)]
    _shown_file(shown[0])(tmp_path)
    assert (tmp_path / "a.xml").read_text() == "<scene/>\n"
    assert _outputs("mirrorenv render teapot -o 't x.png' -q  # -o no.png\nfoo --output b.exr") == ["t x.png", "b.exr"]
