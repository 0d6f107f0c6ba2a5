"""The documents' walk-throughs, run once per worker and read by every test that checks them.

tests/cli/test_docs_commands.py runs the ```bash blocks of README.md and
docs/user-guide.md as written (through a real shell, with ``dbbcal`` on the PATH pointing
at this source tree). Some of those commands are the very runs other tests check in detail:
the user guide's first block calibrates the example campaign as
tests/cli/test_calibrate_cli.py's end-to-end test does, README.md's first block is
``dbbcal demo`` (tests/cli/test_demo_cli.py) and its second ends with ``dbbcal reproduce``
(tests/cli/test_reproduce_cli.py). Those tests read the folder and the output of the
documents' run instead of running the same command again: :func:`readme_block_run` and
:func:`user_guide_run` run a document once per process (the first test that asks runs
it, the others read what it wrote), and the tests that share a run carry that run's xdist
group (:data:`README_GROUPS`, :data:`USER_GUIDE_GROUP`) so that they land on the worker
that runs it. The folders are read-only for the tests that share them.

A run records every block's exit code and output and stops at the first block that
fails; the test of the document (:func:`check_blocks`) and every test that reads the
run fail on that block's message.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
USER_GUIDE = ROOT / "docs" / "user-guide.md"
SKIP = re.compile(r"^\s*(eval |_DBBCAL_COMPLETE=|pip install -e )")


def bash_blocks(doc: Path) -> list[str]:
    """The ```bash blocks of ``doc`` without comment, install and completion lines."""
    text = doc.read_text(encoding="utf-8")
    blocks = []
    for body in re.findall(r"```bash\n(.*?)```", text, re.S):
        lines = []
        for line in body.splitlines():
            if SKIP.match(line):
                continue
            line = re.sub(r"^\s*pip install [^&#]*(&&\s*)?", "", line)
            if line.strip().startswith("#") or not line.strip():
                continue
            lines.append(line)
        if lines:
            blocks.append("\n".join(lines))
    return blocks


README_BLOCKS = bash_blocks(README)
README_GROUPS = {0: "docs-readme-demo", 1: "docs-readme-quick-start"}
"""The xdist group of a README block (by index) whose run other tests read: block 1 is
``dbbcal demo`` (test_demo_cli.py), block 2 ends with ``dbbcal reproduce``
(test_reproduce_cli.py)."""
USER_GUIDE_GROUP = "docs-user-guide"
"""The xdist group of the user guide's run and of the tests that read it
(test_calibrate_cli.py)."""


def shell_env(work: Path) -> dict:
    """The environment of a document's shell: ``dbbcal`` on the PATH runs this source tree
    with this interpreter (a script in ``work/.bin``)."""
    import dbbcal

    src = Path(dbbcal.__file__).resolve().parents[1]
    bindir = work / ".bin"
    bindir.mkdir(exist_ok=True)
    exe = bindir / "dbbcal"
    exe.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m dbbcal "$@"\n')
    exe.chmod(0o755)
    env = dict(os.environ)
    env["PATH"] = f"{bindir}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = f"{src}{os.pathsep}{env.get('PYTHONPATH', '')}"
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    return env


@dataclass(frozen=True)
class BlockRun:
    """One block as the shell ran it: its text, exit code, stdout and stderr."""

    block: str
    returncode: int
    stdout: str
    stderr: str

    def failure(self, doc: str) -> str | None:
        """Why the block did not run as written (it failed or printed a traceback), or
        None."""
        if self.returncode != 0:
            return (f"{doc}: block failed ({self.returncode}):\n{self.block}\n"
                    f"--- stdout\n{self.stdout[-3000:]}\n--- stderr\n{self.stderr[-3000:]}")
        if "Traceback" in self.stderr:
            return f"{doc}:\n{self.block}\n{self.stderr[-3000:]}"
        return None


@dataclass(frozen=True)
class DocRun:
    """A document's blocks run in order in ``folder`` (``examples/`` linked into it), up to
    the first that failed."""

    doc: str
    folder: Path
    blocks: list[BlockRun]


def check_blocks(run: DocRun, expected: int) -> None:
    """Assert that all ``expected`` blocks of ``run`` ran as written."""
    for block in run.blocks:
        why = block.failure(run.doc)
        assert why is None, why
    assert len(run.blocks) == expected, (run.doc, len(run.blocks), expected)


def run_blocks(doc: str, blocks: list[str], work: Path) -> DocRun:
    """Run ``blocks`` in order through ``bash -e -o pipefail`` in ``work``, stopping at the
    first that fails."""
    (work / "examples").symlink_to(ROOT / "examples")
    env = shell_env(work)
    ran = []
    for block in blocks:
        r = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", block], cwd=work, env=env,
                           capture_output=True, text=True, timeout=3600)
        ran.append(BlockRun(block, r.returncode, r.stdout, r.stderr))
        if ran[-1].failure(doc) is not None:
            break
    return DocRun(doc, work, ran)


_RUNS: dict[str, DocRun] = {}
"""The runs of this process, by document and block."""


def _once(key: str, tmp_path_factory, doc: str, blocks: list[str]) -> DocRun:
    if key not in _RUNS:
        _RUNS[key] = run_blocks(doc, blocks, tmp_path_factory.mktemp(key))
    return _RUNS[key]


def readme_block_run(index: int, tmp_path_factory) -> DocRun:
    """README.md's block ``index`` (0-based), run once in its own folder."""
    return _once(f"readme-block{index + 1}", tmp_path_factory, "README.md",
                 [README_BLOCKS[index]])


def user_guide_run(tmp_path_factory) -> DocRun:
    """Every block of docs/user-guide.md, run once, in order, in one folder."""
    return _once("user-guide", tmp_path_factory, "user-guide.md", bash_blocks(USER_GUIDE))
