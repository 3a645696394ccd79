"""The README's Python snippets run as written: every ```python block, in order, in one
namespace (a reader pastes them into one session), from a scratch directory that holds the
repository's ``examples/`` (the README speaks from the repository root).

A block preceded by the line ``<!-- readme-test: skip -->`` is not run (for snippets that need
a display, a GPU or minutes).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
SKIP = "<!-- readme-test: skip -->"
FENCE = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)


def blocks() -> list[tuple[int, str, bool]]:
    """(line number, code, skipped) of each ```python block of the README, in order."""
    text = README.read_text(encoding="utf-8")
    out = []
    for m in FENCE.finditer(text):
        before = text[: m.start()].rstrip().splitlines()
        line = text.count("\n", 0, m.start()) + 1
        out.append((line, m.group(1), bool(before) and before[-1].strip() == SKIP))
    return out


def _param(line: int, code: str, skipped: bool):
    marks = []
    if skipped:
        marks.append(pytest.mark.skip(reason=f"README.md:{line} is marked {SKIP}"))
    return pytest.param(line, code, marks=marks, id=f"README.md:{line}")


NAMESPACE: dict = {"__name__": "__readme__"}


@pytest.fixture(scope="module", autouse=True)
def _close_envs():
    yield
    env = NAMESPACE.get("env")
    if env is not None and hasattr(env, "close"):
        env.close()


def test_readme_has_python_blocks():
    assert len(blocks()) >= 2


@pytest.mark.parametrize(("line", "code"), [_param(*b) for b in blocks()])
def test_readme_block_runs(line, code, tmp_path_factory, monkeypatch):
    # files a snippet writes land in a scratch folder that, like the repository root the README
    # speaks from, holds examples/
    root = tmp_path_factory.getbasetemp()
    if not (root / "examples").exists():
        (root / "examples").symlink_to(README.parent / "examples", target_is_directory=True)
    monkeypatch.chdir(root)
    exec(compile(code, f"README.md:{line}", "exec"), NAMESPACE)  # noqa: S102
