"""Run a suite's cases: offline or through the node graph, cached, serial or in parallel.

A case's result is cached under a key of everything it depends on: the bag's
content (or the scenario, seed and config it is rendered from), the config
overlay and weights files' content, the mode and frame segment, the package
version and the content of the package's own source files (so an edited
filter is never answered from the cache). Results are the same whichever
way the cases run: one after another, in local worker processes
(``workers``), or on a Dask distributed cluster (``scheduler``), whose
workers must see the bags, the cache folder and this package at the same
paths.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

from gap_tracking import __version__
from gap_tracking.errors import GapTrackingError, SuiteError
from gap_tracking.regress.suite import HIGHER_IS_BETTER, NEUTRAL, Case, Check, check

PACKAGE_DIR = Path(__file__).resolve().parent.parent
LOCKSTEP_TIMEOUT_S = 3600.0


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/gap_tracking/regress`` (``~/.cache`` without it)."""
    root = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(root) / "gap_tracking" / "regress"


@dataclass
class CaseResult:
    """A case's metrics and checks (``error``: it could not run, and fails)."""

    name: str
    source: str
    mode: str
    metrics: dict[str, float] = field(default_factory=dict)
    checks: list[Check] = field(default_factory=list)
    seconds: float = 0.0
    cached: bool = False
    error: str = ""

    @property
    def passed(self) -> bool:
        """No error and every bound met."""
        return not self.error and all(c.passed for c in self.checks)

    def as_json(self) -> dict[str, Any]:
        """The result as the ``--json`` report holds it."""
        doc = asdict(self)
        doc["passed"] = self.passed
        return doc

    @staticmethod
    def from_json(doc: dict[str, Any]) -> CaseResult:
        """Read back ``as_json``."""
        checks = [Check(**c) for c in doc.get("checks", [])]
        return CaseResult(doc["name"], doc["source"], doc["mode"], doc.get("metrics", {}),
                          checks, doc.get("seconds", 0.0), doc.get("cached", False),
                          doc.get("error", ""))


# ------------------------------------------------------------------ keys
def _file_hash(path: Path) -> bytes:
    h = hashlib.blake2b()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.digest()


def _digest_files(h: Any, paths: list[Path], root: Path) -> None:
    for p in sorted(paths):
        h.update(str(p.relative_to(root)).encode())
        h.update(_file_hash(p))


def code_digest() -> str:
    """The package version and its source files' content, as one hex digest."""
    h = hashlib.blake2b(__version__.encode())
    _digest_files(h, [p for p in PACKAGE_DIR.rglob("*.py") if "__pycache__" not in p.parts],
                  PACKAGE_DIR)
    from gap_tracking.config import default_config_path
    _digest_files(h, [default_config_path()], default_config_path().parent)
    return h.hexdigest()[:32]


def bag_digest(bag: Path) -> str:
    """A bag's content (every file of a bag folder, or the one file)."""
    h = hashlib.blake2b()
    if bag.is_dir():
        _digest_files(h, [p for p in bag.rglob("*") if p.is_file()], bag)
    else:
        _digest_files(h, [bag], bag.parent)
    return h.hexdigest()[:32]


def _file_digest(path: Path | None) -> str:
    return "" if path is None else _file_hash(path).hex()[:32]


def case_key(case: Case, code: str) -> str:
    """The cache key of a case's metrics."""
    source = bag_digest(case.bag) if case.bag is not None else f"{case.scenario}:{case.seed}"
    parts = [code, case.mode, source, _file_digest(case.config), _file_digest(case.weights),
             str(case.bp), str(case.first), str(case.last), case.scored]
    return hashlib.blake2b("|".join(parts).encode()).hexdigest()[:40]


# ------------------------------------------------------------------ one case
def _scenario_bag(case: Case, cache_dir: Path, code: str) -> Path:
    """Render (once) the case's scenario with the case's camera and renderer config."""
    from gap_tracking.camera.scenarios import get_scenario
    from gap_tracking.camera.synth import write_scenario_bag
    from gap_tracking.config import load_config
    key = hashlib.blake2b(f"{code}|{case.scenario}|{case.seed}|{_file_digest(case.config)}"
                          .encode()).hexdigest()[:24]
    bag = cache_dir / "bags" / f"{case.scenario}-{case.seed}-{key}"
    if bag.exists():
        return bag
    bag.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=bag.parent) as tmp:  # another worker may race us
        out = Path(tmp) / "bag"
        write_scenario_bag(get_scenario(case.scenario), load_config(case.config), out,
                           seed=case.seed, progress=False)
        try:
            out.rename(bag)
        except OSError:
            if not bag.exists():
                raise
    return bag


def _run_offline(case: Case, bag: Path, run: Path) -> None:
    from dataclasses import replace

    from gap_tracking.config import load_config
    from gap_tracking.estimation.estimator import load_compensator
    from gap_tracking.pipeline import run_offline
    config = load_config(case.config)
    comp = None
    if case.bp:
        if case.weights is not None:
            config = replace(config, compensator=replace(
                config.compensator, weights=str(case.weights), fallback_to_pf=False))
        comp, _ = load_compensator(config)
    # The paper's reference measurement and the Kalman baseline only where a bound
    # asks for them: without, a case runs at the chain's speed.
    extras = ("reference.", "kf.")
    results_only = not any(b.metric.startswith(extras) or (b.of or "").startswith(extras)
                           for b in case.expect)
    run_offline(bag, run, config, comp, progress=False, results_only=results_only)


def _run_lockstep(case: Case, bag: Path, run: Path) -> None:
    cmd = [sys.executable, "-m", "gap_tracking.cli", "launch", "--bag", str(bag),
           "--lockstep", "--rate", "0", "--record", str(run),
           "--timeout", str(LOCKSTEP_TIMEOUT_S)]
    if case.config is not None:
        cmd += ["--config", str(case.config)]
    if not case.bp:
        cmd += ["--no-bp"]
    elif case.weights is not None:
        cmd += ["--weights", str(case.weights)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise GapTrackingError(f"launch exited {proc.returncode}: {last}")


def run_metrics(run: Path, case: Case) -> dict[str, float]:
    """Every metric a run bag gives (the catalogue in ``regress.suite``)."""
    import numpy as np

    from gap_tracking.evaluation import evaluate_run, has_truth, load_run, run_overview
    from gap_tracking.recorded_run import run_counts, run_latency_ms
    metrics: dict[str, float] = {}
    if has_truth(run):
        result = evaluate_run(load_run(run), case.first, case.last, case.scored)
        for method, stats in result["methods"].items():  # type: ignore[union-attr]
            metrics.update({f"{method}.{k}": float(v) for k, v in stats.items()})
    overview = run_overview(run)
    metrics["frames.count"] = float(overview["frames"])  # type: ignore[arg-type]
    for method, v in overview["valid_fraction"].items():  # type: ignore[union-attr]
        metrics.setdefault(f"{method}.valid_fraction", float(v))
    for key, name in (("command_offset_mm", "command.max_abs_offset_mm"),
                      ("command_velocity_mm_s", "command.max_abs_velocity_mm_s")):
        extent = overview[key]
        if extent is not None:
            metrics[name] = float(max(abs(e) for e in extent))  # type: ignore[union-attr]
    if case.mode == "lockstep":
        lat, n_sent, n_cmd = run_latency_ms(run)
        metrics["frames.dropped"] = float(run_counts(run, n_sent, n_cmd).dropped)
        if lat.size:
            metrics.update({"latency.p50_ms": float(np.percentile(lat, 50)),
                            "latency.p99_ms": float(np.percentile(lat, 99)),
                            "latency.max_ms": float(lat.max())})
    return metrics


def run_case(case: Case, cache_dir: Path, code: str) -> CaseResult:
    """Run one case (no cache lookup here) and check its bounds; errors become results."""
    started = time.perf_counter()
    result = CaseResult(case.name, case.source, case.mode)
    try:
        bag = case.bag if case.bag is not None else _scenario_bag(case, cache_dir, code)
        with tempfile.TemporaryDirectory(prefix="gap-regress-") as tmp:
            run = Path(tmp) / "run"
            (_run_offline if case.mode == "offline" else _run_lockstep)(case, bag, run)
            result.metrics = run_metrics(run, case)
    except GapTrackingError as exc:
        result.error = str(exc)
    except (OSError, ValueError, KeyError) as exc:  # a bag that breaks while it is read
        result.error = f"{type(exc).__name__}: {exc}"
    result.checks = [check(b, result.metrics) for b in case.expect] if not result.error else []
    result.seconds = time.perf_counter() - started
    return result


# ------------------------------------------------------------------ the suite
class Cache:
    """Metrics by case key, one JSON file each (None: no cache)."""

    def __init__(self, folder: Path | None) -> None:
        self.folder = folder

    def get(self, key: str) -> dict[str, float] | None:
        """The cached metrics, or None."""
        if self.folder is None:
            return None
        path = self.folder / "results" / f"{key}.json"
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        return {k: float(v) for k, v in doc["metrics"].items()}

    def put(self, key: str, result: CaseResult) -> None:
        """Store a result's metrics (not an errored one)."""
        if self.folder is None or result.error:
            return
        path = self.folder / "results" / f"{key}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"case": result.name, "source": result.source,
                                   "metrics": result.metrics}))
        tmp.replace(path)


def _start_method() -> str:
    """How local workers start. ``fork`` from this process with the cores imported and
    their kernels loaded, when it runs no other thread (nothing can be forked
    mid-flight): each worker then starts at once, where a fresh interpreter (``spawn``,
    the fallback) takes ~3 s to import and load them, which on 2 workers of a short
    suite cost more than the second worker gained."""
    import threading
    if sys.platform != "linux" or threading.active_count() > 1:
        return "spawn"
    from gap_tracking.config import load_config
    from gap_tracking.warm_up import warm_estimator, warm_measurer
    from gap_tracking.estimation.estimator import load_compensator
    from gap_tracking.measurement.robust import GapMeasurer
    config = load_config()
    warm_measurer(GapMeasurer(config.camera, config.measurement), config.camera)
    warm_estimator(config.filter, config.camera.period_s, load_compensator(config)[0],
                   config.compensator)
    return "fork"


def _dispatch(cases: list[Case], workers: int, scheduler: str | None, cache_dir: Path,
              code: str) -> Iterator[CaseResult]:
    """Run cases, yielding each result as it finishes."""
    if scheduler is not None:
        try:
            from distributed import Client, as_completed
        except ImportError:
            raise SuiteError("--scheduler needs Dask distributed: pip install "
                             "'distributed>=2024.1'") from None
        try:
            client = Client(scheduler, timeout="5s")
        except (OSError, TimeoutError) as exc:
            raise SuiteError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        with client:
            futures = client.map(run_case, cases, cache_dir=cache_dir, code=code, pure=False)
            for future in as_completed(futures):
                yield future.result()
        return
    if workers <= 1 or len(cases) == 1:
        for case in cases:
            yield run_case(case, cache_dir, code)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed as done
    with ProcessPoolExecutor(max_workers=workers,
                             mp_context=multiprocessing.get_context(_start_method())) as pool:
        pending = [pool.submit(run_case, case, cache_dir, code) for case in cases]
        for f in done(pending):
            yield f.result()


def run_suite(cases: tuple[Case, ...], cache_dir: Path | None, workers: int = 1,
              scheduler: str | None = None,
              on_result: Callable[[CaseResult], None] | None = None) -> list[CaseResult]:
    """Every case's result, in the suite's order; cached cases are not run again.

    ``cache_dir`` None: nothing read from or written to a cache (rendered
    scenario bags then go to a temporary folder).
    """
    code = code_digest()
    cache = Cache(cache_dir)
    results: dict[str, CaseResult] = {}
    todo: list[tuple[Case, str]] = []
    for case in cases:
        key = case_key(case, code)
        metrics = cache.get(key)
        if metrics is None:
            todo.append((case, key))
            continue
        r = CaseResult(case.name, case.source, case.mode, metrics,
                       [check(b, metrics) for b in case.expect], 0.0, True)
        results[case.name] = r
        if on_result:
            on_result(r)
    keys = {case.name: key for case, key in todo}
    with tempfile.TemporaryDirectory(prefix="gap-regress-bags-") as scratch:
        folder = cache_dir if cache_dir is not None else Path(scratch)
        for r in _dispatch([c for c, _ in todo], workers, scheduler, folder, code):
            cache.put(keys[r.name], r)
            results[r.name] = r
            if on_result:
                on_result(r)
    return [results[c.name] for c in cases]


def worse_than_baseline(result: CaseResult, old: CaseResult, tolerance: float) -> list[str]:
    """The checked metrics of ``result`` that got worse than in ``old`` by more than the
    relative ``tolerance`` (|value| up, or a valid fraction down)."""
    worse = []
    for c in result.checks:
        before = old.metrics.get(c.metric)
        if before is None or c.metric in NEUTRAL or not math.isfinite(before):
            continue
        now = c.value
        if c.metric.endswith(HIGHER_IS_BETTER):
            bad = not now >= before * (1.0 - tolerance)
        else:
            bad = not abs(now) <= abs(before) * (1.0 + tolerance) + 1e-12
        if bad:
            worse.append(f"{c.metric} {now:.6g} vs baseline {before:.6g} "
                         f"(tolerance {tolerance:.0%})")
    return worse
