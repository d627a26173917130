"""The repository speaks of the product, not of how it was made.

Every text file git knows of (tracked, or new and not ignored) is scanned for words that
belong to a work log rather than to a product: the six in ``WORDS``, singular or plural,
as whole words, any case.  A hit fails the test with file:line and the line.

The words are spelled in pieces below so that this file passes its own scan.  Only two
uses are allowed (``ALLOWED``), both names the code cannot change: Python's ``round(``
(and numpy's ``np.round(``, ``x.round(``) and pytest's ``scope="session"``.  Anything else,
"rounded", "rounding", "around" included, either does not match (it is another word) or
is to be rephrased.
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

WORDS = ("iss" + "ue", "sess" + "ion", "rou" + "nd", "hel" + "per", "tic" + "ket", "spr" + "int")
PATTERN = re.compile(r"\b(?:" + "|".join(w + "s?" for w in WORDS) + r")\b", re.IGNORECASE)

#: Spans of a line that are not our words: blanked before PATTERN is applied.
ALLOWED = (
    re.compile(r"\b" + WORDS[2] + r"\s*\("),                          # round(x), np.round(x)
    re.compile(r"\bscope\s*=\s*([\"'])" + WORDS[1] + r"\1"),         # @pytest.fixture(scope=...)
)

#: Directories never scanned when git is not there to list the files.
SKIP_DIRS = {".git", "build", "dist", "__pycache__", ".pytest_cache", ".venv", "venv", ".eggs"}


def offending(line: str) -> list[str]:
    """The words of ``line`` the repository may not use, after the allowed spans are blanked."""
    for allowed in ALLOWED:
        line = allowed.sub(lambda m: " " * len(m.group(0)), line)
    return PATTERN.findall(line)


def repo_files() -> list[Path]:
    """Tracked files plus new ones git does not ignore; a plain walk where git is missing."""
    try:
        out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                             cwd=REPO, capture_output=True, check=True).stdout
        names = sorted({n for n in out.decode("utf-8", "surrogateescape").split("\0") if n})
        return [REPO / n for n in names if (REPO / n).is_file()]
    except (OSError, subprocess.CalledProcessError):
        found = []
        for root, dirs, files in os.walk(REPO):
            dirs[:] = [d for d in dirs if d not in SKIP_DIRS and not d.endswith(".egg-info")]
            found += [Path(root) / f for f in files]
        return sorted(found)


def text_of(path: Path) -> str | None:
    """The file as UTF-8 text, or None for a binary file (a NUL byte, or not UTF-8)."""
    data = path.read_bytes()
    if b"\0" in data:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def scan(paths: list[Path]) -> list[str]:
    hits = []
    for path in paths:
        text = text_of(path)
        if text is None:
            continue
        for no, line in enumerate(text.splitlines(), 1):
            if offending(line):
                hits.append(f"{path.relative_to(REPO)}:{no}: {line.strip()[:160]}")
    return hits


# ------------------------------------------------------------------ the matcher itself
ISS, SES, ROU, HEL, TIC, SPR = WORDS


def test_matcher_flags_work_log_words() -> None:
    bad = [
        f"{ISS.capitalize()} 14 asks for two things",
        f"({ROU} 2, {SES} 7)",
        f"this {SES}'s changes",
        f"Regenerated in {ROU} 2 after the swing rule",
        f"open {ISS}s: none",
        f"the {HEL}s measured it",
        f"# ---------------- {HEL}s",
        f"see {TIC.upper()} 9",
        f"next {SPR}",
        f"a {ROU}-trip through the file",
        f"it {ROU}s to 0.1",
        f"x = {ROU}  # {ROU} 3",
        f"pytest --{SES}",
    ]
    for line in bad:
        assert offending(line), line


def test_matcher_passes_what_the_code_cannot_rename() -> None:
    good = [
        "return round(float(x), 4) if xs else None",
        "np.round(out, 6)",
        "arr.round (3)",
        '@pytest.fixture(scope="session")',
        "@pytest.fixture(scope='session', autouse=True)",
        "JSON floats rounded; rounding to 3 digits; around 0.1 s",
        "the groundstation; a background thread; surroundings",
        "a print statement; sprinter; tickets_total_x",   # tickets_total_x: one identifier
        "misissued; helperless",
        "round_trip = 1; _session = None",
    ]
    for line in good:
        assert not offending(line), (line, offending(line))


def test_binary_files_are_skipped(tmp_path: Path) -> None:
    blob = tmp_path / "x.bin"
    blob.write_bytes(b"\x00\xfe" + ISS.encode())
    assert text_of(blob) is None
    txt = tmp_path / "x.md"
    txt.write_text(f"an {ISS}\n", encoding="utf-8")
    assert text_of(txt) is not None and offending(text_of(txt))


# ------------------------------------------------------------------ the repository
def test_repository_has_no_work_log_words() -> None:
    paths = repo_files()
    assert any(p.name == "README.md" for p in paths), "no files found to scan"
    hits = scan(paths)
    assert not hits, f"{len(hits)} line(s) speak of how the work was done:\n" + "\n".join(hits)
