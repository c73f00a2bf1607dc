"""A suite's results as a table, a JSON report and JUnit XML (Jenkins, GitLab CI)."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

from gap_tracking.errors import SuiteError
from gap_tracking.regress.runner import CaseResult


def _value(v: float) -> str:
    return f"{v:.6g}" if math.isfinite(v) or math.isinf(v) else "n/a"


def format_results(results: list[CaseResult], regressions: dict[str, list[str]]) -> str:
    """One line per bound: case, metric, value, bound, pass/FAIL; then the totals."""
    rows = [("case", "metric", "value", "bound", "result")]
    for r in results:
        if r.error:
            rows.append((r.name, "-", "-", "-", f"ERROR {r.error}"))
            continue
        for c in r.checks:
            rows.append((r.name, c.metric, _value(c.value), c.bound,
                         "pass" if c.passed else f"FAIL ({c.why})"))
        for why in regressions.get(r.name, []):
            rows.append((r.name, why.split()[0], "", "baseline", f"FAIL ({why})"))
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row[:4], widths)) + "  " + row[4]
             for row in rows]
    lines.insert(1, "-" * len(lines[0]))
    failed = [r.name for r in results if not r.passed or regressions.get(r.name)]
    cached = sum(r.cached for r in results)
    lines.append(f"{len(results) - len(failed)}/{len(results)} cases passed"
                 f" ({cached} from the cache)" + (f"; failed: {', '.join(failed)}"
                                                  if failed else ""))
    return "\n".join(lines)


def write_json(results: list[CaseResult], regressions: dict[str, list[str]], suite: Path,
               out: Path) -> None:
    """Every case's metrics, checks and verdict: the next run's ``--baseline``."""
    doc = {"suite": str(suite), "passed": all(r.passed and not regressions.get(r.name)
                                              for r in results),
           "cases": [{**r.as_json(), "baseline_regressions": regressions.get(r.name, [])}
                     for r in results]}
    out.write_text(json.dumps(doc, indent=1, allow_nan=True))


def read_baseline(path: Path) -> dict[str, CaseResult]:
    """An earlier ``--json`` report, by case name."""
    try:
        doc = json.loads(path.read_text())
        return {c["name"]: CaseResult.from_json(c) for c in doc["cases"]}
    except OSError as exc:
        raise SuiteError(f"--baseline {path}: {exc.strerror}") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise SuiteError(f"--baseline {path}: not a regress --json report ({exc})") from None


def write_junit(results: list[CaseResult], regressions: dict[str, list[str]], suite_name: str,
                out: Path) -> None:
    """JUnit XML: one testcase per case; a failure names each metric and its bound."""
    failures = sum(1 for r in results if not r.error and (not r.passed
                                                          or regressions.get(r.name)))
    root = ET.Element("testsuites")
    ts = ET.SubElement(root, "testsuite", name=suite_name, tests=str(len(results)),
                       failures=str(failures), errors=str(sum(bool(r.error) for r in results)),
                       time=f"{sum(r.seconds for r in results):.3f}")
    for r in results:
        tc = ET.SubElement(ts, "testcase", classname=f"gap_tracking.regress.{suite_name}",
                           name=r.name, time=f"{r.seconds:.3f}")
        if r.error:
            ET.SubElement(tc, "error", message=r.error, type="CaseError").text = r.error
            continue
        bad = [f"{c.metric} = {_value(c.value)}, expected {c.bound}: {c.why}"
               for c in r.checks if not c.passed] + regressions.get(r.name, [])
        if bad:
            ET.SubElement(tc, "failure", message=bad[0], type="RegressionFailure").text = \
                "\n".join(bad)
        ET.SubElement(tc, "system-out").text = "\n".join(
            f"{k} = {_value(v)}" for k, v in sorted(r.metrics.items()))
    ET.indent(root)
    ET.ElementTree(root).write(out, encoding="utf-8", xml_declaration=True)
