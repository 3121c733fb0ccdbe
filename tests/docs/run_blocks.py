"""Runs the documentation's marked blocks and compares their output with what the page shows.
A block is marked by an HTML comment on the line before its fence:

    <!-- doc-test -->                 commands; numbers must match exactly
    <!-- doc-test rel=1e-3 -->        numbers within this relative tolerance (statistical noise)
    <!-- doc-test file=study.toml --> the block is a file: written to the page's folder
    <!-- doc-test python -->          a Python block: run with /usr/bin/python3 in the page's folder
    <!-- doc-test output rel=1e-3 --> the text the Python block before it prints (its stdout)

Inside a command block, a line starting with "$ " is a command (run without a shell: split like
a shell splits words; `photocharge` is the binary under test, also as a launcher's argument
such as mpirun's; a final `> FILE` sends its standard
output to FILE), the lines after it up to the next command are its expected output (stdout and
stderr together, whitespace runs collapsed). A line "..." stands for any number of lines.
Numbers followed by a time unit (s, ms, "s)", photons/s, rays/s, flights/s, e/s per second rates
of work) are timings and are not compared. The blocks of one page run in order in one fresh
folder, which holds a link `examples` to the source tree's examples (with --source).

Usage: run_blocks.py BINARY [--source DIR] PAGE.md ...   exit 1 on the first mismatch, with a diff
       run_blocks.py BINARY --self-test                  a fixture with good and deliberately broken blocks
"""
import os
import re
import shlex
import subprocess
import sys
import tempfile

MARK = re.compile(r"^<!--\s*doc-test(?:\s+(python|output|file=[\w./-]+))?(?:\s+rel=([0-9.eE+-]+))?\s*-->\s*$")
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
            yield i + 2, m.group(1) or "commands", float(m.group(2) or 0.0), body
            i = j
        i += 1


def unmarked(page):
    """Fenced blocks that look runnable (```python, or a line starting with "$ ") but carry no mark."""
    lines = open(page, encoding="utf-8").read().splitlines()
    out, i = [], 0
    while i < len(lines):
        if lines[i].startswith("```"):
            j = i + 1
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            runnable = lines[i].strip() == "```python" or any(l.startswith("$ ") for l in lines[i + 1:j])
            if runnable and not (i > 0 and MARK.match(lines[i - 1])):
                out.append(i + 1)
            i = j
        i += 1
    return out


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


def report(page, line_no, what, code, rel, expected, actual):
    print(f"{page}:{line_no}: {what} (exit {code}) does not print what the page shows (numbers within {rel:g}):")
    print("--- shown\n" + "\n".join(expected) + "\n--- printed\n" + "\n".join(actual))


def nonblank(text):
    return [l for l in text.splitlines() if l.strip()]


def run_page(binary, page, source=None):
    env = dict(os.environ, MPLBACKEND="Agg")
    with tempfile.TemporaryDirectory(prefix="doc-blocks-") as work:
        if source:
            os.symlink(os.path.join(source, "examples"), os.path.join(work, "examples"))
        python = None  # the last Python block's (line, exit code, stdout, stderr)
        for line_no, kind, rel, body in blocks(page):
            if kind.startswith("file="):
                name = kind[5:]
                path = os.path.normpath(os.path.join(work, name))
                if os.path.isabs(name) or not path.startswith(work + os.sep):
                    print(f"{page}:{line_no}: file={name} leaves the page's folder")
                    return False
                os.makedirs(os.path.dirname(path), exist_ok=True)
                with open(path, "w", encoding="utf-8") as f:
                    f.write("\n".join(body) + "\n")
                continue
            if kind == "python":
                r = subprocess.run(["/usr/bin/python3", "-c", "\n".join(body)], cwd=work, env=env,
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                if r.returncode != 0:
                    print(f"{page}:{line_no}: the Python block exits {r.returncode}:\n{r.stderr}")
                    return False
                python = (line_no, r.returncode, r.stdout, r.stderr)
                continue
            if kind == "output":
                if python is None:
                    print(f"{page}:{line_no}: an output block with no Python block before it")
                    return False
                expected, actual = [l for l in body if l.strip()], nonblank(python[2])
                if not matches(expected, actual, rel):
                    report(page, python[0], "the Python block", python[1], rel, expected, actual)
                    return False
                python = None
                continue
            cmds = [k for k, l in enumerate(body) if l.startswith("$ ")]
            for n, k in enumerate(cmds):
                end = cmds[n + 1] if n + 1 < len(cmds) else len(body)
                argv = shlex.split(body[k][2:])
                target = None
                if len(argv) >= 3 and argv[-2] == ">":
                    target, argv = os.path.join(work, argv[-1]), argv[:-2]
                argv = [binary if w == "photocharge" else w for w in argv]  # also after a launcher (mpirun)
                expected = [l for l in body[k + 1:end] if l.strip()]
                if target:
                    with open(target, "w", encoding="utf-8") as out:
                        r = subprocess.run(argv, cwd=work, env=env, stdout=out, stderr=subprocess.PIPE, text=True)
                    printed = r.stderr
                else:
                    r = subprocess.run(argv, cwd=work, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                    printed = r.stdout
                actual = nonblank(printed)
                if r.returncode != 0 or not matches(expected, actual, rel):
                    report(page, line_no + k, f"`{body[k][2:]}`", r.returncode, rel, expected, actual)
                    return False
    return True


def self_test(binary):
    good = ("<!-- doc-test rel=0.01 -->\n```text\n$ echo 1.0 2.0 took 3.5 s\n1.005 2.0 took 9 s\n```\n"
            "<!-- doc-test -->\n```text\n$ printf 'a\\nb\\nc\\n'\na\n...\nc\n```\n"
            "<!-- doc-test file=sub/x.txt -->\n```text\nfirst\nsecond\n```\n"
            "<!-- doc-test -->\n```text\n$ cat sub/x.txt > y.txt\n$ wc -l y.txt\n2 y.txt\n```\n"
            "<!-- doc-test python -->\n```python\nprint(open('y.txt').read().split()[1], 2 / 3)\n```\n"
            "<!-- doc-test output rel=1e-3 -->\n```text\nsecond 0.6667\n```\n")
    broken = {
        "a changed number": "<!-- doc-test rel=0.01 -->\n```text\n$ echo 1.5\n1.6\n```\n",
        "a changed Python output": "<!-- doc-test python -->\n```python\nprint(1.5)\n```\n<!-- doc-test output -->\n```text\n1.6\n```\n",
        "a failing Python block": "<!-- doc-test python -->\n```python\nraise SystemExit(3)\n```\n",
        "a file outside the folder": "<!-- doc-test file=../x.txt -->\n```text\nx\n```\n",
    }
    with tempfile.TemporaryDirectory() as d:
        g = os.path.join(d, "good.md")
        open(g, "w").write(good)
        if not run_page(binary, g):
            print("run_blocks: self-test: the good fixture failed")
            return 1
        loose = os.path.join(d, "loose.md")
        open(loose, "w").write("```text\n$ echo 1\n1\n```\n")
        if not unmarked(loose) or unmarked(g):
            print("run_blocks: self-test: an unmarked runnable block was not found, or a marked one was")
            return 1
        for what, text in broken.items():
            b = os.path.join(d, "broken.md")
            open(b, "w").write(text)
            print(f"(the broken fixture's mismatch, {what}, expected:)")
            if run_page(binary, b):
                print(f"run_blocks: self-test: the broken fixture with {what} passed")
                return 1
    return 0


def main(args):
    binary, rest = os.path.abspath(args[0]), args[1:]
    if rest == ["--self-test"]:
        return self_test(binary)
    source = None
    if rest[:1] == ["--source"]:
        source, rest = os.path.abspath(rest[1]), rest[2:]
    for p in rest:
        if not any(True for _ in blocks(p)):
            print(f"{p}: no doc-test block")
            return 1
        loose = unmarked(p)
        if loose:
            print(f"{p}: runnable blocks without a doc-test mark at lines {', '.join(map(str, loose))}")
            return 1
        if not run_page(binary, p, source):
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
