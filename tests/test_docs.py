"""The manual: the README's Python examples run (on tiny configs), its links and the documents any file
cites exist, the pages stay within their sizes, and nothing speaks of how the project was developed."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest
from conftest import TINY_DDQN, TINY_PPO

from psrl_jax import config as config_module

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
PAGES = sorted((ROOT / "docs").glob("*.md"))  # the manual, without the generated docs/reproduction/


def _tracked(*patterns: str) -> list[Path]:
    """The files git tracks (or, outside a checkout, every file) matching the glob patterns."""
    try:
        names = subprocess.run(["git", "ls-files", *patterns], cwd=ROOT, capture_output=True, text=True,
                               check=True).stdout.split()
        files = [ROOT / n for n in names]
    except (OSError, subprocess.CalledProcessError):
        files = [p for pattern in patterns for p in ROOT.glob(f"**/{pattern}")]
    return [p for p in files + [p for p in (README, *PAGES) if p not in files] if p.is_file()]


def test_the_readme_python_examples_run(tmp_path, monkeypatch):
    """The ```python blocks of the README, in order and in one namespace (as a notebook would run them),
    as written, with the tiny configs' sizes put over the values they ask for (image size, CNN, envs,
    budget)."""
    real = config_module.make_config

    def tiny(env=None, config_file=None, overrides=None):
        algo = real(env, config_file, overrides).algo
        return real(env, config_file, {**(overrides or {}), **(TINY_DDQN if algo == "ddqn" else TINY_PPO)})

    monkeypatch.setattr(config_module, "make_config", tiny)
    monkeypatch.chdir(tmp_path)
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert blocks
    namespace = {}
    for block in blocks:
        exec(compile(block, "README.md", "exec"), namespace)
    assert (tmp_path / "runs" / "pendulum-k" / "metrics.csv").is_file()  # the run folder it says it writes


def test_the_pages_keep_to_their_sizes():
    assert len(README.read_text()) <= 20_000
    assert sum(len(p.read_text()) for p in PAGES) <= 60_000


def test_every_link_and_every_cited_document_exists():
    """Markdown links of the README and the manual resolve, and so do the documents any tracked file
    names (as README.md, or by a path into docs/), beside the file or from the root."""
    for page in (README, *PAGES):
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if not target.startswith(("http://", "https://")):
                assert (page.parent / target).exists(), f"{page.name} links to {target}, which does not exist"
    for path in _tracked("*.py", "*.md", "*.yaml", "Makefile"):
        text = path.read_text()  # documents by a capitals name (README.md) or by path (docs/...); not outputs
        for name in set(re.findall(r"\b[A-Z][A-Z_]+\.md\b", text) + re.findall(r"\bdocs/[\w./-]*\w", text)):
            where = (path.parent / name, ROOT / name)
            assert any(p.exists() for p in where), f"{path.relative_to(ROOT)} cites {name}, which is not here"


def test_no_file_speaks_of_how_the_project_was_developed():
    """The files describe the software as it is; history lives in git log."""
    words = re.compile(r"\b" + "ses" + r"sions?\b|device[- ]log", re.I)  # spelled apart: this line is tracked too
    for path in _tracked("*.py", "*.md", "*.yaml", "*.toml", "Makefile", "*.cfg", "*.txt"):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if words.search(line):
                pytest.fail(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
