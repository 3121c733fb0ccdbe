"""Runs the documentation's marked command blocks and compares their output with what the page
shows. A block is marked by an HTML comment on the line before its fence:

    <!-- doc-test -->                 run it; numbers must match exactly
    <!-- doc-test rel=1e-3 -->        numbers within this relative tolerance (statistical noise)

Inside the block, a line starting with "$ " is a command (run without a shell: split like a
shell splits words; `photocharge` is the binary under test), the lines after it up to the next
command are its expected output (stdout and stderr together, whitespace runs collapsed). A line
"..." stands for any number of lines. Numbers followed by a time unit (s, ms, "s)", photons/s,
rays/s, flights/s, e/s per second rates of work) are timings and are not compared. The blocks of
one page run in order in one fresh folder.

Usage: run_blocks.py BINARY PAGE.md ...      exit 1 on the first mismatch, with a diff
       run_blocks.py BINARY --self-test      a fixture with a good and a deliberately broken block
"""
import os
import re
import shlex
import subprocess
import sys
import tempfile

MARK = re.compile(r"^<!--\s*doc-test(?:\s+rel=([0-9.eE+-]+))?\s*-->\s*$")
NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
# A timing: a number followed by a unit of time or of work per second.
TIMING = re.compile(r"^\s*(?:s\b|s\)|ms\b|photons/s|rays/s|flights/s|electrons/s|threads?\b)")


def blocks(page):
    lines = open(page, encoding="utf-8").read().splitlines()
    i = 0
    while i < len(lines):
        m = MARK.match(lines[i])
        if m and i + 1 < len(lines) and lines[i + 1].startswith("```"):
            j = i + 2
            body = []
            while j < len(lines) and not lines[j].startswith("```"):
                body.append(lines[j])
                j += 1
            yield i + 2, float(m.group(1) or 0.0), body
            i = j
        i += 1


def tokens(line):
    """The line as (kind, value) tokens: numbers, timings and words."""
    out, pos = [], 0
    line = " ".join(line.split())
    for m in NUMBER.finditer(line):
        if m.start() > pos:
            out.append(("w", line[pos:m.start()]))
        kind = "t" if TIMING.match(line[m.end():]) else "n"
        out.append((kind, m.group(0)))
        pos = m.end()
    if pos < len(line):
        out.append(("w", line[pos:]))
    return out


def same_line(expected, actual, rel):
    a, b = tokens(expected), tokens(actual)
    if len(a) != len(b):
        return False
    for (ka, va), (kb, vb) in zip(a, b):
        if ka != kb:
            return False
        if ka == "w" and va != vb:
            return False
        if ka == "n":
            x, y = float(va), float(vb)
            if rel == 0.0:
                if va != vb:
                    return False
            elif abs(x - y) > rel * max(abs(x), abs(y)):
                return False
    return True


def matches(expected, actual, rel):
    """expected may hold '...' lines (any number of actual lines)."""
    def go(i, j):
        if i == len(expected):
            return j == len(actual)
        if expected[i].strip() == "...":
            return any(go(i + 1, k) for k in range(j, len(actual) + 1))
        return j < len(actual) and same_line(expected[i], actual[j], rel) and go(i + 1, j + 1)
    return go(0, 0)


def run_page(binary, page):
    with tempfile.TemporaryDirectory(prefix="doc-blocks-") as work:
        for line_no, rel, body in blocks(page):
            cmds = [k for k, l in enumerate(body) if l.startswith("$ ")]
            for n, k in enumerate(cmds):
                end = cmds[n + 1] if n + 1 < len(cmds) else len(body)
                argv = shlex.split(body[k][2:])
                if argv and argv[0] == "photocharge":
                    argv[0] = binary
                expected = [l for l in body[k + 1:end] if l.strip()]
                r = subprocess.run(argv, cwd=work, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                actual = [l for l in r.stdout.splitlines() if l.strip()]
                if r.returncode != 0 or not matches(expected, actual, rel):
                    print(f"{page}:{line_no + k}: `{body[k][2:]}` (exit {r.returncode}) does not print what the page shows"
                          f" (numbers within {rel:g}):")
                    print("--- shown\n" + "\n".join(expected) + "\n--- printed\n" + "\n".join(actual))
                    return False
    return True


def self_test(binary):
    good = ("<!-- doc-test rel=0.01 -->\n```text\n$ echo 1.0 2.0 took 3.5 s\n1.005 2.0 took 9 s\n```\n"
            "<!-- doc-test -->\n```text\n$ printf 'a\\nb\\nc\\n'\na\n...\nc\n```\n")
    broken = "<!-- doc-test rel=0.01 -->\n```text\n$ echo 1.5\n1.6\n```\n"
    with tempfile.TemporaryDirectory() as d:
        g, b = os.path.join(d, "good.md"), os.path.join(d, "broken.md")
        open(g, "w").write(good)
        open(b, "w").write(broken)
        if not run_page(binary, g):
            print("run_blocks: self-test: the good fixture failed")
            return 1
        print("(the broken fixture's mismatch, expected:)")
        if run_page(binary, b):
            print("run_blocks: self-test: the broken fixture passed")
            return 1
    return 0


def main(args):
    binary, pages = os.path.abspath(args[0]), args[1:]
    if pages == ["--self-test"]:
        return self_test(binary)
    for p in pages:
        if not any(True for _ in blocks(p)):
            print(f"{p}: no doc-test block")
            return 1
        if not run_page(binary, p):
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
