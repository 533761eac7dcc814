"""Every ``docs/theory.md §X`` cited in the repository names a section of docs/theory.md.

A citation is ``docs/theory.md`` followed by ``§`` and one or more section ids: ``§1.5``,
``§0`` (a chapter), ``§1.2-1.4`` (a range: both ends and everything between must exist),
``§1.3, §1.5`` or ``§1.3, 1.5`` (a list), ``§3.4b`` (the item ``(b)`` of §3.4) and ``§E2``
(a reference example of §7, an ``<a id="E2">`` anchor). The private notes the theory was
written from are not part of the repository, so no file may point to them.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
THEORY_MD = ROOT / "docs" / "theory.md"
SCANNED = ("robmpc", "tests", "benchmarks", "notebooks", "docs")
SUFFIXES = {".py", ".md", ".ipynb", ".rst", ".txt", ".toml", ".cfg"}

# built from pieces so that this file does not match itself
FORBIDDEN = ("THEORY" + ".md", "DESIGN" + ".md", ".." + "/shared")

_ID = r"(?:E\d+|\d+(?:\.\d+)?[a-z]?)"
_ITEM = rf"{_ID}(?:\s*[-–]\s*§?{_ID})?"
_SEP = r"(?:\s*,\s*(?:and\s+)?|\s+and\s+)"
CITATION = re.compile(
    rf"docs/theory\.md[\s#\"(]*(?:tables?\s*\(\s*|sections?\s*)?§\s*({_ITEM}(?:{_SEP}§?\s*{_ITEM})*)"
)
UNMARKED = re.compile(r"docs/theory\.md[\s#\"(]*\d")  # a section number without its §
# the status markers and the name of the private note the document was written from
MARKER = re.compile(r"\[(?:R|U|V-num|V-src[^\]]*)\]|\b" + "THEORY" + r"\b(?!_)")


def _text(path: Path) -> str:
    """The text a reader sees: notebook cell sources are joined (no JSON line breaks)."""
    raw = path.read_text(encoding="utf-8")
    if path.suffix != ".ipynb":
        return raw
    cells = json.loads(raw).get("cells", [])
    return "\n".join("".join(cell.get("source", [])) for cell in cells)


def _files() -> list[Path]:
    out = [ROOT / "README.md"]
    for top in SCANNED:
        base = ROOT / top
        if base.is_dir():
            out += sorted(
                p
                for p in base.rglob("*")
                if p.is_file() and p.suffix in SUFFIXES and "__pycache__" not in p.parts
            )
    return [p for p in out if p.exists()]


def _sections() -> tuple[set[str], dict[str, str]]:
    """Section ids of docs/theory.md (``"1"``, ``"1.5"``, ``"E2"``) and each §N.M's text."""
    text = THEORY_MD.read_text(encoding="utf-8")
    ids: set[str] = set()
    bodies: dict[str, str] = {}
    current = None
    for line in text.splitlines():
        m = re.match(r"^(#{2,3}) (\d+(?:\.\d+)?)(?: |$)", line)
        if m:
            current = m.group(2)
            ids.add(current)
            bodies[current] = ""
            continue
        if current is not None:
            bodies[current] += line + "\n"
    ids.update(re.findall(r'<a id="(E\d+)"></a>', text))
    return ids, bodies


def _expand(item: str) -> list[str]:
    """Section ids named by one citation item (a range is expanded)."""
    parts = [p.strip().lstrip("§").strip() for p in re.split(r"[-–]", item)]
    if len(parts) == 1:
        return parts
    lo, hi = parts
    if lo.startswith("E") and hi.startswith("E"):
        return [f"E{k}" for k in range(int(lo[1:]), int(hi[1:]) + 1)]
    if "." in lo and "." not in hi:  # §1.2-4 means §1.2-1.4
        hi = f"{lo.split('.')[0]}.{hi}"
    if "." in lo and "." in hi and lo.split(".")[0] == hi.split(".")[0]:
        major = lo.split(".")[0]
        return [f"{major}.{k}" for k in range(int(lo.split(".")[1]), int(hi.split(".")[1]) + 1)]
    return [lo, hi]


def _resolves(sid: str, ids: set[str], bodies: dict[str, str]) -> bool:
    if sid in ids:
        return True
    m = re.fullmatch(r"(\d+\.\d+)([a-z])", sid)  # an item "(b)" of a section
    if m is None:
        return False
    return m.group(1) in ids and f"({m.group(2)})" in bodies.get(m.group(1), "")


def _citations() -> list[tuple[str, str, str]]:
    """(file, cited text, section id) for every citation in the scanned files."""
    out = []
    for path in _files():
        if path == THEORY_MD:
            continue
        rel = str(path.relative_to(ROOT))
        for m in CITATION.finditer(_text(path)):
            for item in re.split(_SEP, m.group(1)):
                for sid in _expand(item):
                    out.append((rel, m.group(0), sid))
    return out


def test_theory_document_has_the_cited_structure() -> None:
    ids, _ = _sections()
    chapters = {str(k) for k in range(8)}
    assert chapters <= ids
    expected = {"0.1", "0.2"} | {
        f"{c}.{k}"
        for c, n in ((1, 6), (2, 3), (3, 5), (4, 5), (5, 5), (6, 4))
        for k in range(1, n + 1)
    }
    assert expected <= ids, sorted(expected - ids)
    assert {f"E{k}" for k in range(1, 9)} <= ids


def test_citations_are_found() -> None:
    # guards the pattern: the suite cites the theory in many places
    assert len(_citations()) > 50


def test_every_citation_resolves() -> None:
    ids, bodies = _sections()
    bad = [
        f"{f}: {text!r} -> §{sid}"
        for f, text, sid in _citations()
        if not _resolves(sid, ids, bodies)
    ]
    assert not bad, "unresolved docs/theory.md citations:\n" + "\n".join(bad)


def test_citations_carry_the_section_sign() -> None:
    bad = [
        f"{p.relative_to(ROOT)}: {m.group(0)!r}"
        for p in _files()
        if p != THEORY_MD
        for m in UNMARKED.finditer(_text(p))
    ]
    assert not bad, "write docs/theory.md §N.M:\n" + "\n".join(bad)


def test_no_status_markers() -> None:
    """Where a statement is a reconstruction, the text says so in words (docs/theory.md too)."""
    bad = [
        f"{p.relative_to(ROOT)}:{_text(p)[: m.start()].count(chr(10)) + 1}: {m.group(0)}"
        for p in _files()
        if p != Path(__file__).resolve()
        for m in MARKER.finditer(_text(p))
    ]
    assert not bad, "status markers or the private note's name:\n" + "\n".join(bad)


@pytest.mark.parametrize("needle", FORBIDDEN)
def test_no_pointer_to_private_notes(needle: str) -> None:
    bad = [str(p.relative_to(ROOT)) for p in _files() if needle in p.read_text(encoding="utf-8")]
    assert not bad, f"{needle!r} mentioned in: {bad}"


@pytest.mark.parametrize(
    ("item", "ids"),
    [
        ("1.2-1.4", ["1.2", "1.3", "1.4"]),
        ("6.2-3", ["6.2", "6.3"]),
        ("E1-E3", ["E1", "E2", "E3"]),
        ("4.5", ["4.5"]),
    ],
)
def test_range_expansion(item: str, ids: list[str]) -> None:
    assert _expand(item) == ids


def test_pattern_reads_lists_and_line_breaks() -> None:
    text = (
        "see (docs/theory.md\n    §1.3, §1.5 and 6.2) and docs/theory.md §E2, E6;"
        " docs/theory.md tables (§2.3)"
    )
    found = [m.group(1) for m in CITATION.finditer(text)]
    assert found == ["1.3, §1.5 and 6.2", "E2, E6", "2.3"]
