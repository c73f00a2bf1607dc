"""``gap-tracking regress``: suites, bounds, baselines, JUnit, the cache, a Dask cluster."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from conftest import REPO, BagFactory, run_cli
from gap_tracking.camera.scenarios import SCENARIOS
from gap_tracking.errors import SuiteError
from gap_tracking.regress.runner import CaseResult, worse_than_baseline
from gap_tracking.regress.suite import Bound, Check, check, load_suite

SCENARIO_SUITE = REPO / "bags" / "scenarios.yaml"


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def step_bag(scenario_bag: BagFactory) -> Path:
    """A rendered bag with ground truth (the step scenario, seed 3003)."""
    return scenario_bag("step", 3003)


@pytest.fixture(scope="module")
def real_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A bag of images without ground truth, as a recorded weld is."""
    import numpy as np

    from gap_tracking import topics, wire
    from gap_tracking.bagio import BagWriter
    out = tmp_path_factory.mktemp("real") / "weld"
    rng = np.random.default_rng(5)
    with BagWriter(out, {topics.IMAGE: topics.IMAGE_TYPE}) as w:
        for k in range(50):
            s = 1_000_000 * (k + 1)
            pixels = rng.integers(0, 40, (256, 320), np.uint8)
            w.write(topics.IMAGE, s, wire.image(s, "cam", "mono8", pixels))
    return out


# ------------------------------------------------------------------ bounds (pure)
def test_a_relative_bound_scales_with_its_metric() -> None:
    b = Bound("pf_bp.rmse_mm", hi=0.5, of="measured.rmse_mm")
    assert check(b, {"pf_bp.rmse_mm": 0.004, "measured.rmse_mm": 0.01}).passed
    fail = check(b, {"pf_bp.rmse_mm": 0.006, "measured.rmse_mm": 0.01})
    assert not fail.passed and "0.006 > 0.005" in fail.why


def test_a_metric_the_run_did_not_give_fails() -> None:
    c = check(Bound("pf_bp.rmse_mm", hi=1.0), {"pf_bp.rmse_mm": math.nan})
    assert not c.passed and c.why == "not measured in this run"
    assert not check(Bound("frames.dropped", hi=0.0), {}).passed


def test_a_baseline_catches_a_worsening_beyond_the_tolerance() -> None:
    def result(rmse: float, valid: float) -> CaseResult:
        metrics = {"pf_bp.rmse_mm": rmse, "measured.valid_fraction": valid}
        return CaseResult("c", "bag", "offline", metrics,
                          [Check(m, v, "", True) for m, v in metrics.items()])
    old = result(0.010, 0.99)
    assert worse_than_baseline(result(0.0104, 0.97), old, 0.05) == []
    worse = worse_than_baseline(result(0.0106, 0.93), old, 0.05)
    assert [w.split()[0] for w in worse] == ["pf_bp.rmse_mm", "measured.valid_fraction"]


# ------------------------------------------------------------------ bad suites: exit 2
BAD_SUITES = {
    "unknown metric": ("cases: [{bag: BAG, expect: {pf_bp.rmse: {max: 1}}}]",
                       "unknown metric 'pf_bp.rmse'"),
    "missing bag": ("cases: [{bag: nowhere, expect: {frames.count: {min: 1}}}]",
                    "bag nowhere does not exist"),
    "malformed yaml": ("cases: [{bag: BAG", "not valid YAML"),
    "no cases": ("defaults: {mode: offline}", "cases: must be a non-empty list"),
    "unknown key": ("cases: [{bag: BAG, exepct: {}}]", "unknown key(s) exepct"),
    "bad bound": ("cases: [{bag: BAG, expect: {pf.rmse_mm: {below: 1}}}]", "a bound is"),
    "latency offline": ("cases: [{bag: BAG, expect: {latency.p99_ms: {max: 5}}}]",
                        "latency.p99_ms only in mode: lockstep"),
    "bad mode": ("defaults: {mode: online}\ncases: [{bag: BAG, expect: {frames.count: "
                 "{min: 1}}}]", "mode must be one of offline, lockstep"),
    "twice": ("cases: [{bag: BAG, expect: {frames.count: {min: 1}}}, {bag: BAG, expect: "
              "{frames.count: {min: 1}}}]", "used twice"),
    "no bounds": ("cases: [{bag: BAG}]", "expects nothing"),
    "unknown scenario": ("cases: [{scenario: weave, expect: {frames.count: {min: 1}}}]",
                         "weave"),
}


@pytest.mark.slow
@pytest.mark.parametrize("problem", sorted(BAD_SUITES))
def test_a_bad_suite_is_one_line_and_exit_2_before_anything_runs(
        tmp_path: Path, step_bag: Path, problem: str) -> None:
    text, expected = BAD_SUITES[problem]
    suite = _write(tmp_path / "suite.yaml", text.replace("BAG", str(step_bag)))
    proc = run_cli("regress", suite, "--cache", tmp_path / "cache", "--quiet")
    assert proc.returncode == 2, proc.stderr
    assert expected in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert proc.stdout == "" and not (tmp_path / "cache").exists()


def test_error_figures_are_refused_for_a_bag_without_ground_truth(tmp_path: Path,
                                                                  real_bag: Path) -> None:
    suite = _write(tmp_path / "s.yaml", f"cases: [{{bag: {real_bag}, expect: "
                                        "{pf_bp.rmse_mm: {max: 1}}}]")
    with pytest.raises(SuiteError, match="has no ground truth"):
        load_suite(suite)


def test_no_case_matching_only_is_refused(tmp_path: Path, step_bag: Path) -> None:
    suite = _write(tmp_path / "s.yaml", f"cases: [{{bag: {step_bag}, name: a, expect: "
                                        "{frames.count: {min: 1}}}]")
    proc = run_cli("regress", suite, "--only", "b*", "--no-cache", "--quiet")
    assert proc.returncode == 2 and "no case matches --only 'b*'" in proc.stderr


# ------------------------------------------------------------------ runs
@pytest.mark.slow
def test_a_bag_without_ground_truth_is_judged_by_what_it_can_tell(tmp_path: Path,
                                                                  real_bag: Path) -> None:
    suite = _write(tmp_path / "s.yaml", f"""
cases:
  - bag: {real_bag}
    expect: {{measured.valid_fraction: {{max: 0.1}}, command.max_abs_offset_mm: {{max: 0.0}},
             frames.count: {{min: 50, max: 50}}}}
""")
    proc = run_cli("regress", suite, "--no-cache", "--quiet")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1/1 cases passed" in proc.stdout


@pytest.mark.slow
def test_a_regression_exits_1_and_is_a_junit_failure_naming_metric_and_bound(
        tmp_path: Path, step_bag: Path) -> None:
    suite = _write(tmp_path / "s.yaml", f"""
defaults: {{expect: {{measured.valid_fraction: {{min: 0.9}}}}}}
cases:
  - {{bag: {step_bag}, name: good}}
  - {{bag: {step_bag}, name: strict, expect: {{pf_bp.rmse_mm: {{max: 0.001}}}}}}
""")
    junit = tmp_path / "junit.xml"
    proc = run_cli("regress", suite, "--junit", junit, "--cache", tmp_path / "c", "--quiet")
    assert proc.returncode == 1, proc.stderr
    assert "1/2 cases passed" in proc.stdout and "failed: strict" in proc.stdout
    suite_el = ET.parse(junit).getroot().find("testsuite")
    assert suite_el is not None and suite_el.get("tests") == "2"
    assert suite_el.get("failures") == "1"
    cases = {tc.get("name"): tc for tc in suite_el.iter("testcase")}
    assert cases["good"].find("failure") is None
    failure = cases["strict"].find("failure")
    assert failure is not None
    assert failure.get("message", "").startswith("pf_bp.rmse_mm = ")
    assert "expected <= 0.001" in failure.get("message", "")


@pytest.mark.slow
def test_a_baseline_run_fails_the_case_that_got_worse(tmp_path: Path, step_bag: Path
                                                      ) -> None:
    suite = _write(tmp_path / "s.yaml", f"cases: [{{bag: {step_bag}, name: step, expect: "
                                        "{pf_bp.rmse_mm: {max: 1.0}}}]")
    report = tmp_path / "now.json"
    assert run_cli("regress", suite, "--json", report, "--cache", tmp_path / "c",
                   "--quiet").returncode == 0
    doc = json.loads(report.read_text())
    now = doc["cases"][0]["metrics"]["pf_bp.rmse_mm"]
    assert run_cli("regress", suite, "--baseline", report, "--cache", tmp_path / "c",
                   "--quiet").returncode == 0  # against itself: nothing got worse
    doc["cases"][0]["metrics"]["pf_bp.rmse_mm"] = now / 1.2  # an earlier, better run
    better = _write(tmp_path / "old.json", json.dumps(doc))
    proc = run_cli("regress", suite, "--baseline", better, "--cache", tmp_path / "c",
                   "--quiet")
    assert proc.returncode == 1 and "vs baseline" in proc.stdout


def _metrics(report: Path) -> dict[str, dict[str, float]]:
    return {c["name"]: c["metrics"] for c in json.loads(report.read_text())["cases"]}


@pytest.mark.slow
def test_our_scenario_suite_passes_and_a_second_run_comes_from_the_cache(tmp_path: Path
                                                                         ) -> None:
    """Every scenario, two unseen seeds, through ``regress`` (bags/scenarios.yaml)."""
    first, second = tmp_path / "first.json", tmp_path / "second.json"
    junit = tmp_path / "junit.xml"
    proc = run_cli("regress", SCENARIO_SUITE, "--workers", "2", "--cache", tmp_path / "c",
                   "--json", first, "--junit", junit, "--quiet")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    cases = load_suite(SCENARIO_SUITE).cases
    assert {c.scenario for c in cases} == set(SCENARIOS)
    suite_el = ET.parse(junit).getroot().find("testsuite")
    assert suite_el is not None
    assert (suite_el.get("tests"), suite_el.get("failures")) == (str(len(cases)), "0")
    metrics = _metrics(first)
    # Through the node graph in lock-step: exactly the offline figures.
    offline, graph = metrics["step-6001"], metrics["step-6001-lockstep"]
    for key in ("measured.rmse_mm", "pf.rmse_mm", "pf_bp.rmse_mm",
                "command.max_abs_offset_mm"):
        assert graph[key] == offline[key], key
    proc = run_cli("regress", SCENARIO_SUITE, "--cache", tmp_path / "c", "--json", second,
                   "--quiet")
    assert proc.returncode == 0
    assert f"({len(cases)} from the cache)" in proc.stdout
    assert _metrics(second) == metrics


@pytest.mark.slow
def test_a_dask_cluster_and_local_workers_give_the_serial_results(tmp_path: Path) -> None:
    """A local Dask cluster started here; its results equal the serial run's."""
    distributed = pytest.importorskip("distributed")
    suite = _write(tmp_path / "s.yaml", """
defaults: {expect: {pf.rmse_mm: {max: 1.0, of: measured.rmse_mm}}}
cases:
  - {scenario: step, seed: 3004}
  - {scenario: sine, seed: 3004}
  - {scenario: paper_ramp, seed: 3004}
""")
    reports = {k: tmp_path / f"{k}.json" for k in ("serial", "workers", "dask")}
    assert run_cli("regress", suite, "--no-cache", "--json", reports["serial"],
                   "--quiet").returncode == 0
    assert run_cli("regress", suite, "--no-cache", "--workers", "2", "--json",
                   reports["workers"], "--quiet").returncode == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        proc = run_cli("regress", suite, "--cache", tmp_path / "shared", "--scheduler",
                       cluster.scheduler_address, "--json", reports["dask"], "--quiet")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    serial = _metrics(reports["serial"])
    assert len(serial) == 3
    assert _metrics(reports["workers"]) == serial
    assert _metrics(reports["dask"]) == serial


@pytest.mark.slow
def test_an_unreachable_scheduler_is_one_line(tmp_path: Path, step_bag: Path) -> None:
    pytest.importorskip("distributed")
    suite = _write(tmp_path / "s.yaml", f"cases: [{{bag: {step_bag}, expect: "
                                        "{frames.count: {min: 1}}}]")
    proc = run_cli("regress", suite, "--no-cache", "--scheduler", "tcp://127.0.0.1:9",
                   "--quiet")
    assert proc.returncode == 2 and "cannot connect" in proc.stderr
