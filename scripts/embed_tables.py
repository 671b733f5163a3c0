#!/usr/bin/env python3
"""Re-embed the result tables that REPORT.md and README.md show, from the files they come from.

A document marks each embedded piece with the file it is read from:

    <!-- from results/converged/claims.md -->
    ...the file's text...
    <!-- end -->

``rows="REGEX"`` keeps, of a markdown file, only its tables' header and separator lines and the table
rows that match REGEX (a headline table of a few rows); ``field="git.commit"`` embeds one value of a
JSON file, inline. Paths are relative to the repository root.

    python scripts/embed_tables.py            # rewrite every block from its file
    python scripts/embed_tables.py --check    # exit 1, naming each block that differs from its file
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = ("REPORT.md", "README.md")
BLOCK = re.compile(r'<!-- from (?P<spec>[\w./-]+(?: (?:rows|field)="[^"]*")?) -->(?P<body>.*?)<!-- end -->', re.S)
SPEC = re.compile(r'^(?P<path>\S+)(?: (?P<option>rows|field)="(?P<value>[^"]*)")?$')
_SEPARATOR = re.compile(r"^\|(\s*:?-{3,}:?\s*\|)+\s*$")


def select_rows(text: str, pattern: str, *, source: str) -> str:
    """The header and separator lines of ``text``'s markdown tables, and the rows matching ``pattern``."""
    lines = text.splitlines()
    keep, matched = [], 0
    for i, line in enumerate(lines):
        if not line.startswith("|"):
            continue
        is_header = i + 1 < len(lines) and _SEPARATOR.match(lines[i + 1])
        if _SEPARATOR.match(line) or is_header:
            keep.append(line)
        elif re.search(pattern, line):
            keep.append(line)
            matched += 1
    if not matched:
        raise ValueError(f"{source}: no table row matches rows={pattern!r}")
    return "\n".join(keep)


def json_field(text: str, dotted: str, *, source: str) -> str:
    """The value at ``dotted`` (``git.commit``) of a JSON document, as text."""
    value = json.loads(text)
    for key in dotted.split("."):
        if not isinstance(value, dict) or key not in value:
            raise ValueError(f"{source}: no field {dotted!r} (missing {key!r})")
        value = value[key]
    return str(value)


def render(spec: str, *, root: Path = ROOT) -> str:
    """The text a block with this ``spec`` embeds: a file's text (stripped), some of its table rows
    on their own lines, or one JSON field inline."""
    parsed = SPEC.match(spec.strip())
    if not parsed:
        raise ValueError(f"embedded block: cannot read the spec {spec!r} (PATH, PATH rows=\"RE\" or PATH field=\"a.b\")")
    path = root / parsed["path"]
    if not path.is_file():
        raise FileNotFoundError(f"embedded block names {parsed['path']}, which does not exist under {root}")
    text = path.read_text()
    if parsed["option"] == "field":
        return json_field(text, parsed["value"], source=parsed["path"])
    body = select_rows(text, parsed["value"], source=parsed["path"]) if parsed["option"] == "rows" else text.strip()
    return f"\n{body}\n"


def blocks(document: str) -> list[re.Match]:
    """The embedded blocks of ``document``; a marker that does not open a well-formed block is an error,
    so that a mistyped spec is not skipped in silence."""
    found = list(BLOCK.finditer(document))
    starts = {m.start() for m in found}
    for marker in re.finditer(r"<!-- from ", document):
        if marker.start() not in starts:
            line = document.count("\n", 0, marker.start()) + 1
            raise ValueError(f"line {line}: '{document[marker.start():].splitlines()[0]}' opens no block "
                             f"(PATH, PATH rows=\"RE\" or PATH field=\"a.b\", then <!-- end -->)")
    return found


def embed(document: str, *, root: Path = ROOT) -> str:
    """``document`` with every block's body replaced by what its spec renders now."""
    blocks(document)
    return BLOCK.sub(lambda m: f"<!-- from {m['spec']} -->{render(m['spec'], root=root)}<!-- end -->", document)


def stale_blocks(document: str, *, root: Path = ROOT) -> list[str]:
    """The specs of the blocks whose body differs from what they would embed now."""
    return [m["spec"] for m in blocks(document) if m["body"] != render(m["spec"], root=root)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if a block is stale")
    parser.add_argument("documents", nargs="*", default=DOCUMENTS, help="markdown files (default: REPORT.md README.md)")
    args = parser.parse_args(argv)
    stale = False
    for name in args.documents:
        path = ROOT / name
        text = path.read_text()
        if args.check:
            for spec in stale_blocks(text):
                print(f"{name}: the block from {spec} differs from its file (python scripts/embed_tables.py)")
                stale = True
        elif (new := embed(text)) != text:
            path.write_text(new)
            print(f"{name}: re-embedded")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
