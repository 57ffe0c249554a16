"""The repository stands on its own: no tracked file cites a path outside it (issue 12).

The thesis is cited by chapter, section, equation and figure number, or through the project's
own restatement, docs/thesis.md. Forbidden in every tracked file: the name of a restatement that
is not in the repository, absolute paths of a particular machine, and relative paths that climb
out of the checkout. Every repository path a file names (``tests/...``, ``qcar_lib/...``,
``docs/...``) must exist.
"""

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

FORBIDDEN = [
    (re.compile(r"SPEC" r"\.md"), "cites a restatement that is not in the repository (use docs/thesis.md)"),
    (re.compile(r"(?<![\w.~])/(?:work|home|Users|mnt|opt|srv)/[\w.+-]"), "names an absolute path of a machine"),
    (re.compile(r"\.\./(?:\.\./)*shared\b"), "climbs out of the repository"),
    (re.compile(r"\b[A-Z]:\\\\(?:Users|work)\\\\"), "names a Windows path of a machine"),
]
REPO_PATH = re.compile(r"(?<![\w/.])((?:tests|qcar_lib|docs|environment|notebooks|benchmarks|\.ci)/[\w./-]*\w)")


def tracked_files():
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
        names = [n for n in out.decode().split("\0") if n]
    except (OSError, subprocess.CalledProcessError):  # not a git checkout: every file but the generated ones
        names = [str(p.relative_to(ROOT)) for p in ROOT.rglob("*") if p.is_file()
                 and not {".venv", "build", "figures", "results", ".git", "__pycache__"} & set(p.relative_to(ROOT).parts)]
    return [ROOT / n for n in names if (ROOT / n).is_file()]


def problems(name: str, text: str, exists=lambda rel: (ROOT / rel).exists()) -> list[str]:
    """Every forbidden citation and every repository path that does not exist, in ``text``."""
    found = []
    for n, line in enumerate(text.splitlines(), start=1):
        for pattern, why in FORBIDDEN:
            for m in pattern.finditer(line):
                found.append(f"{name}:{n}: {m.group(0)!r} {why}")
        for m in REPO_PATH.finditer(line):
            rel = m.group(1).rstrip(".")
            if "*" in rel or "<" in rel or not exists(rel):
                if "*" not in rel and "<" not in rel:
                    found.append(f"{name}:{n}: {rel} does not exist in the repository")
    return found


def _text(path):
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        return None  # binary (PNG snapshots)


def test_no_tracked_file_cites_outside_the_repository():
    files = tracked_files()
    assert len(files) > 20
    found = []
    for path in files:
        text = _text(path)
        if text is not None:
            found += problems(str(path.relative_to(ROOT)), text)
    assert found == []


def test_the_project_restatement_exists_and_covers_the_claims():
    text = (ROOT / "docs" / "thesis.md").read_text()
    for cid in [f"C{i}" for i in range(1, 11)] + ["(2.14)", "(3.4)", "(3.17)", "(4.1", "Table 2.1", "5.1.1"]:
        assert cid in text, cid


@pytest.mark.parametrize("line, expected", [
    ("Thesis: restated in /wo" "rk/shared/thesis/" "SPEC" ".md.", 2),
    ("see ../sha" "red/thesis/000.txt", 1),
    ("(tests" "/test_environment.py checks it)", 1),
    ("see qcar_lib/model/options.py and docs/thesis.md", 0),
])
def test_checker_rejects_outside_citations_and_missing_paths(line, expected):
    assert len(problems("x", line)) == expected, problems("x", line)
