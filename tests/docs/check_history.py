"""The documentation describes the product, not how it was built: no tracker issue numbers, no
accounts of earlier builds, no before/after narratives in README.md or docs/. Usage:
check_history.py FILE_OR_FOLDER ...; prints each offending line (file:line: text) and exits 1 if
there is one. `--self-test` runs it on a fixture that must be caught and one that must pass."""
import pathlib
import re
import sys
import tempfile

PHRASES = [
    r"\bissues?\s*#?\s*\d+",          # "issue 31", "issue #12"
    r"(?<![\w&/])#\d{1,5}\b",          # "#31" (not a heading, not an anchor or entity)
    r"\b(?:the|our|this)\s+tracker\b",
    r"\bthis session\b",
    r"\b(?:before|after) this (?:change|commit|session)\b",
    r"\b(?:earlier|previous|older|first) (?:build|version|implementation)s?\b",
    r"\bwhat the code did before\b",
    r"\bused to (?:be|run|take|give)\b",
    r"\bno longer\b",
    r"\bwas (?:fixed|slower|faster) (?:in|than before)\b",
    r"\bbefore/after\b",
]
PATTERN = re.compile("|".join(PHRASES), re.IGNORECASE)


def offences(path):
    out = []
    in_code = False
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if line.lstrip().startswith("```"):
            in_code = not in_code  # program output and code may quote anything
            continue
        if not in_code and PATTERN.search(line):
            out.append(f"{path}:{n}: {line.strip()}")
    return out


def files(args):
    for a in args:
        p = pathlib.Path(a)
        yield from (sorted(p.rglob("*.md")) if p.is_dir() else [p])


def main(args):
    if args == ["--self-test"]:
        with tempfile.TemporaryDirectory() as d:
            bad = pathlib.Path(d) / "bad.md"
            bad.write_text("# Trace\n\nThe first version ran 6e5/s; as issue 31 asked, this is faster.\n")
            good = pathlib.Path(d) / "good.md"
            good.write_text("# Trace\n\n## Options\n\nSee [the flags](#options); 3.9e5 photons/s.\n```text\nissue 4 in code is fine\n```\n")
            caught, passed = offences(bad), offences(good)
            if len(caught) != 1 or passed:
                print("check_history: self-test failed:", caught, passed)
                return 1
        return 0
    found = [o for f in files(args) for o in offences(f)]
    for o in found:
        print(o)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
