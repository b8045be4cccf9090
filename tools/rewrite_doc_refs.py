#!/usr/bin/env python3
"""Rewrites references to the design documents' old names into `docs/<file>.md §n.m` references.

Before the design documents were in the repository, the code cited them as `network.md`,
`huprior3r.md`, `pipeline.md` and `engine.md`; they now are `docs/model.md`, `docs/pipeline.md`
and `docs/engine.md`, with other section numbers. This script applies the mapping below to the
reference text only: a document name, the chain of `§` sections after it (`§5, §14.3`, `§3–9`,
`§2 step 1`, `§4 "Crop box"`), and bare `§n` references of a file that cites one old document
(read as sections of the nearest old name before them). That text occurs only in comments, doc
strings, help and note strings, so code is never changed. `tests/doc_refs.rs` checks the result.

    python3 tools/rewrite_doc_refs.py --list            # files that still cite the old names
    python3 tools/rewrite_doc_refs.py --dry-run FILE…   # print the changes, write nothing
    python3 tools/rewrite_doc_refs.py FILE…             # rewrite these files in place
    python3 tools/rewrite_doc_refs.py --all             # every file of --list
"""

import argparse
import difflib
import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DIRS = ["src", "crates", "shaders", "tools", "tests", "benches", "examples", "docs"]
EXTS = (".rs", ".wgsl", ".py", ".md", ".sh")
SELF = os.path.join("tools", "rewrite_doc_refs.py")

OLD = ("network", "huprior3r", "pipeline", "engine")

# Phrases that start at an old name and need more than the section table.
PHRASES = [
    ("network.md / huprior3r.md §3-§5", "docs/model.md §12–§14"),
    ("network.md / huprior3r.md", "docs/model.md"),
    ("network.md §10 and huprior3r.md", "docs/model.md §10–§14"),
    ("network.md §4–6, §14 items 2, 5, 6", "docs/model.md §4–§6, §15.2, §15.5"),
    ("network.md §1 \"Loading rules that matter\", §16.1", "docs/model.md §1, §16"),
    ("huprior3r.md §4, §5 `ref.*`", "docs/model.md §13, §14.2 `ref.*`"),
    ("huprior3r.md §2 steps 1-5", "docs/model.md §11, steps 1–5"),
    ("huprior3r.md §4–5", "docs/model.md §13–§14"),
    ("pipeline.md marks VERIFY are settable", "docs/pipeline.md §6 calls unsettled are settable"),
    ("engine.md (1e-4", "docs/engine.md §8 (1e-4"),
    ("engine.md: wgpu-core", "docs/engine.md §9.5: wgpu-core"),
]

# (old document, old section) → (new document, new section). A section not listed maps by its
# nearest listed parent (`§7.2` before `§7`).
SECTIONS = {
    ("network", ""): ("model", ""),
    **{("network", s): ("model", s) for s in
       ["1", "2", "2.1", "2.2", "2.3", "3", "4", "5", "6", "7", "7.1", "7.2", "8", "9",
        "10", "10.1", "10.2", "10.3", "10.4"]},
    ("network", "2.3"): ("model", "2.2"),
    ("network", "10.4"): ("model", "10.3"),
    ("network", "11"): ("model", "1"),
    ("network", "12"): ("model", "14.1"),
    ("network", "13"): ("model", "9"),
    ("network", "14"): ("model", "15"),
    ("network", "14.1"): ("model", "15.1"),
    ("network", "14.2"): ("model", "15.2"),
    ("network", "14.3"): ("model", "15.3"),
    ("network", "14.4"): ("model", "15.4"),
    ("network", "14.5"): ("model", "15.2"),
    ("network", "14.6"): ("model", "15.5"),
    ("network", "14.7"): ("model", "15.6"),
    ("network", "14.8"): ("model", "15.6"),
    ("network", "14.9"): ("model", "15.7"),
    ("network", "14.10"): ("model", "15.7"),
    ("network", "14.11"): ("model", "15.8"),
    ("network", "14.12"): ("model", "15.8"),
    ("network", "14.13"): ("model", "15.9"),
    ("network", "14.14"): ("model", "15.7"),
    ("network", "14.15"): ("model", "15.10"),
    ("network", "14.16"): ("model", "15.10"),
    ("network", "15"): ("model", "11"),
    ("network", "16"): ("model", "16"),
    ("network", "16.11"): ("model", "14.4"),
    ("huprior3r", ""): ("model", ""),
    ("huprior3r", "1"): ("model", "11.1"),
    ("huprior3r", "2"): ("model", "11"),
    ("huprior3r", "3"): ("model", "12"),
    ("huprior3r", "4"): ("model", "13"),
    ("huprior3r", "5"): ("model", "14.2"),
    ("pipeline", ""): ("pipeline", ""),
    **{("pipeline", s): ("pipeline", s) for s in
       ["1", "1.1", "1.2", "1.3", "1.4", "2", "2.1", "2.2", "2.3", "2.4", "2.5", "2.6", "2.7",
        "3", "4", "5", "5.1", "5.2", "6", "6.1", "6.2", "6.3", "6.4", "6.5", "7", "8", "9"]},
    ("engine", ""): ("engine", ""),
}

# A qualifier after a section that names a subsection: (old doc, section, qualifier) → new
# section, and the qualifier is dropped (the new section is that subsection).
NAMED = {
    ("huprior3r", "2", "step 1"): "11.2",
    ("huprior3r", "2", "step 2"): "11.3",
    ("huprior3r", "2", "step 3"): "11.3",
    ("huprior3r", "2", "step 4"): "11.3",
    ("huprior3r", "2", "step 5"): "11.4",
    ("huprior3r", "3", '"Fusion variants"'): "12.4",
    ("huprior3r", "3", "`MHA_8`"): "12.2",
    ("huprior3r", "4", '"Trigger"'): "13.1",
    ("huprior3r", "4", '"Crop box"'): "13.2",
    ("huprior3r", "4", "'Crop box'"): "13.2",
    ("huprior3r", "4", '"Crop inputs"'): "13.3",
    ("huprior3r", "4", '"Paste-back"'): "13.5",
    ("huprior3r", "5", '"Detection"'): "14.3",
    ("huprior3r", "5", "detection"): "14.3",
}
# Step numbers that stay meaningful inside the new section (its text numbers the same steps).
KEEP_STEPS = {("huprior3r", "2", "step 2"), ("huprior3r", "2", "step 3"), ("huprior3r", "2", "step 4")}

NAME_RE = re.compile(r"(?<![\w/.\-])(network|huprior3r|pipeline|engine)\.md")
# The gap between a name and its first `§` (may wrap onto the next comment line).
GAP_RE = re.compile(r"[ \t]*(?:\n[ \t]*(?://[/!]?|#|\*)?[ \t]*)?")
NUM = r"\d+(?:\.\d+)*"
ITEM_RE = re.compile(
    r"§(?P<sec>" + NUM + r")"
    r"(?P<range>[–-]§?(?P<end>" + NUM + r"))?"
    r"(?P<qual>(?: steps? \d+(?:[–-]\d+)?|(?: |\n[ \t]*(?://[/!]?|#)[ \t]*)\"[A-Z][\w -]*\"| '[A-Z][\w -]*'| `[\w*.]+`| detection)?)"
)
SEP_RE = re.compile(r"(, |; | and | / )(?=§)")


def lookup(doc, sec):
    """Maps one old section; `None` when neither it nor a parent is in the table."""
    s = sec
    while True:
        if (doc, s) in SECTIONS:
            return SECTIONS[(doc, s)]
        if "." not in s:
            return SECTIONS.get((doc, "")) if s == "" else None
        s = s.rsplit(".", 1)[0]


def map_item(doc, m):
    """One `§…` item of `doc` → (new doc, text after the doc name)."""
    sec, end, qual = m.group("sec"), m.group("end"), m.group("qual")
    q = qual.strip().lstrip("/!#").strip()
    named = NAMED.get((doc, sec, q))
    if named is not None:
        new_doc = SECTIONS[(doc, "")][0]
        # A qualifier wrapped onto the next line stays, so the comment keeps its line breaks.
        keep = qual if "\n" in qual else " " + q if (doc, sec, q) in KEEP_STEPS else ""
        return new_doc, f"§{named}{keep}"
    hit = lookup(doc, sec)
    if hit is None:
        raise ValueError(f"no mapping for {doc}.md §{sec}")
    new_doc, new_sec = hit
    text = f"§{new_sec}" if new_sec else ""
    if end:
        e = lookup(doc, end)
        if e is None or e[0] != new_doc:
            raise ValueError(f"no mapping for the range end {doc}.md §{end}")
        # A range of whole sections ends at a whole section (`§3–5` → `§12–§14`, not `§14.2`).
        e_sec = e[1] if "." in end else e[1].split(".")[0]
        text += f"–§{e_sec}"
    if qual:
        text += qual
    return new_doc, text


def rewrite_chain(text, pos, doc):
    """Parses the `§` chain at `pos` (after a name or at a bare `§`). Returns (end, [(new doc, text, sep)])."""
    items = []
    i = pos
    while True:
        m = ITEM_RE.match(text, i)
        if not m:
            break
        new_doc, t = map_item(doc, m)
        i = m.end()
        s = SEP_RE.match(text, i)
        items.append((new_doc, t, s.group(1) if s else ""))
        if not s:
            break
        i = s.end()
    return i, items


def join(items, first_doc_written):
    """Joins mapped items, naming a document again where it changes."""
    out = []
    current = first_doc_written
    for k, (doc, t, sep) in enumerate(items):
        if doc != current:
            out.append(f"docs/{doc}.md {t}" if t else f"docs/{doc}.md")
            current = doc
        else:
            out.append(t)
        if k + 1 < len(items):
            out.append(items[k][2])
    return "".join(out)


TOKEN_RE = re.compile(r"(?<![\w/.\-])(network|huprior3r|pipeline|engine)\.md|docs/[\w\-]+\.md|§(?=\d)")


def skip_chain(text, i):
    """The end of a chain that is already in the new form (left as it is)."""
    while True:
        m = ITEM_RE.match(text, i)
        if not m:
            return i
        i = m.end()
        s = SEP_RE.match(text, i)
        if not s:
            return i
        i = s.end()


def rewrite(text):
    """The rewritten text of one file."""
    out = []
    i = 0
    last_doc = None
    while True:
        m = TOKEN_RE.search(text, i)
        if not m:
            out.append(text[i:])
            return "".join(out)
        out.append(text[i:m.start()])
        tok = m.group(0)
        if tok.startswith("docs/"):
            # Already a new reference: keep it and its chain.
            end = skip_chain(text, GAP_RE.match(text, m.end()).end())
            out.append(text[m.start():end])
            i = max(end, m.end())
            continue
        if tok == "§":
            # A bare section: of the last old name before it, else of the next one.
            doc = last_doc
            if doc is None:
                nxt = NAME_RE.search(text, m.end())
                doc = nxt.group(1) if nxt else None
            end, items = rewrite_chain(text, m.start(), doc) if doc else (m.end(), [])
            if not items:
                out.append(tok)
                i = m.end()
                continue
            out.append(join(items, None))
            i = end
            continue
        doc = m.group(1)
        last_doc = doc
        phrase = next((p for p in PHRASES if text.startswith(p[0], m.start())), None)
        if phrase:
            out.append(phrase[1])
            i = m.start() + len(phrase[0])
            continue
        g = GAP_RE.match(text, m.end())
        end, items = rewrite_chain(text, g.end(), doc)
        if items:
            first = items[0][0]
            gap = text[m.end():g.end()] or " "
            out.append(f"docs/{first}.md" + gap + join(items, first))
            i = end
        else:
            out.append(f"docs/{SECTIONS[(doc, '')][0]}.md")
            i = m.end()


def scanned():
    files = [os.path.join(ROOT, "README.md")]
    for d in DIRS:
        for base, dirs, names in os.walk(os.path.join(ROOT, d)):
            dirs[:] = sorted(x for x in dirs if not x.startswith(".") and x != "target")
            files += [os.path.join(base, n) for n in sorted(names) if n.endswith(EXTS)]
    return [f for f in files if os.path.relpath(f, ROOT) != SELF]


def needs(path):
    try:
        text = open(path, encoding="utf-8").read()
    except (OSError, UnicodeDecodeError):
        return False
    return NAME_RE.search(text) is not None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="*")
    ap.add_argument("--list", action="store_true", help="print the files that cite the old names")
    ap.add_argument("--all", action="store_true", help="rewrite every file of --list")
    ap.add_argument("--dry-run", action="store_true", help="print a diff, write nothing")
    a = ap.parse_args()
    todo = [f for f in scanned() if needs(f)]
    if a.list:
        for f in todo:
            print(os.path.relpath(f, ROOT))
        return 0
    files = todo if a.all else [os.path.join(ROOT, f) if not os.path.isabs(f) else f for f in a.files]
    if not files:
        ap.error("no file given (or --all)")
    status = 0
    for f in files:
        old = open(f, encoding="utf-8").read()
        try:
            new = rewrite(old)
        except ValueError as e:
            print(f"{os.path.relpath(f, ROOT)}: {e}", file=sys.stderr)
            status = 1
            continue
        if new == old:
            continue
        if a.dry_run:
            sys.stdout.writelines(difflib.unified_diff(
                old.splitlines(True), new.splitlines(True), os.path.relpath(f, ROOT), os.path.relpath(f, ROOT)))
        else:
            with open(f, "w", encoding="utf-8") as fh:
                fh.write(new)
            print(f"rewrote {os.path.relpath(f, ROOT)}")
    return status


if __name__ == "__main__":
    sys.exit(main())
