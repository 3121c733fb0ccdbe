#!/usr/bin/env python3
"""Writes the documentation site's validation page from a test run's records.

Each validation test writes one JSON line per check it makes against an independent value
(tests/validation/record.hpp): the case, the measured value, the expected value and its source,
the tolerance and whether the check passed. This script turns the records of the tests that the
build tree still has (`ctest -N`) into one Markdown table per test.

usage: validation_page.py RECORDS_DIR OUT.md --tests TESTS.txt --version V
"""
import argparse
import datetime
import json
import pathlib
import re
import sys


def words(name: str) -> str:
    """'ConcentricSpheresObeyEnergy' -> 'Concentric spheres obey energy'."""
    w = re.sub(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", " ", name).split()
    return " ".join([w[0]] + [x if x.isupper() and len(x) > 1 else x.lower() for x in w[1:]]) if w else name


def number(x) -> str:
    if x is None:
        return "not finite"
    return f"{x:.6g}"


def tolerance(r) -> str:
    k = r["kind"]
    if k == "abs":
        return f"± {number(r['tolerance'])}"
    if k == "rel":
        return f"± {number(100 * r['tolerance'])} %"
    return "—"


def expected(r) -> str:
    k = r["kind"]
    if k == "max":
        return f"≤ {number(r['expected'])}"
    if k == "min":
        return f"≥ {number(r['expected'])}"
    return number(r["expected"])


def deviation(r) -> str:
    m, e = r["measured"], r["expected"]
    if m is None or e is None:
        return "—"
    if r["kind"] == "abs":
        return f"{m - e:+.3g}"
    if r["kind"] == "rel":
        return f"{100 * (m / e - 1):+.3g} %"
    return "—"


def cell(s: str) -> str:
    return s.replace("|", "\\|")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("records")
    ap.add_argument("out")
    ap.add_argument("--tests", required=True, help="file with the build tree's test names, one a line")
    ap.add_argument("--version", required=True)
    a = ap.parse_args()
    known = {line.strip() for line in pathlib.Path(a.tests).read_text().splitlines() if line.strip()}
    files = sorted(p for p in pathlib.Path(a.records).glob("*.jsonl") if p.stem in known)
    if not files:
        print(f"validation_page.py: no validation records in {a.records} (run the tests first)", file=sys.stderr)
        return 1
    groups = {}
    for f in files:
        rows = [json.loads(line) for line in f.read_text().splitlines() if line.strip()]
        if rows:
            groups[f.stem] = rows
    newest = max(f.stat().st_mtime for f in files)
    when = datetime.datetime.fromtimestamp(newest, datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    n = sum(len(r) for r in groups.values())
    failed = sum(1 for rows in groups.values() for r in rows if not r["passed"])
    suites = {}
    for test in groups:
        suites.setdefault(test.split(".")[0], []).append(test)
    out = ["# Validation", ""]
    out += [
        "Every row below is a check the test suite made against a value that does not come from",
        "photocharge: a closed form, a conservation law, a quadrature written out in the test, or a",
        "statistical bound. The measured column is what the suite's own run measured; the tolerance",
        "column says how far it may be from the expected value (Monte Carlo tolerances are stated in",
        "standard errors of the run's own statistics). The page is generated from the run's records",
        "(`tests/validation/record.hpp`, `scripts/validation_page.py`), not typed.",
        "",
        f"Test run: photocharge {a.version}, {when}; {n} checks in {len(groups)} tests, "
        + (f"**{failed} failed**." if failed else "all passed."),
        "",
    ]
    titles = {
        "RaytraceValidation": "Ray tracing",
        "Sampling": "Direction samplers",
        "Capacitance": "Capacitance by walk on spheres",
        "Field": "Finite-element field",
        "Electrons": "Photoelectrons through the field",
        "PaperVerdicts": "The paper's closed-loop verdicts",
    }
    for suite, tests in suites.items():
        out += [f"## {titles.get(suite, words(suite))}", ""]
        for test in tests:
            out += [f"### {words(test.split('.', 1)[1])}", "", f"`{test}`", ""]
            out += ["| case | expected | expected from; tolerance from | measured | deviation | tolerance | |",
                    "|---|---|---|---|---|---|---|"]
            for r in groups[test]:
                out.append(
                    f"| {cell(r['case'])} | {expected(r)} | {cell(r['source'])} | {number(r['measured'])} | "
                    f"{deviation(r)} | {tolerance(r)} | {'✓' if r['passed'] else '✗'} |"
                )
            out.append("")
    pathlib.Path(a.out).write_text("\n".join(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
