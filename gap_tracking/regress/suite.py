"""A regression suite: a YAML file of cases, each a bag and bounds on its metrics.

::

    defaults:
      mode: offline            # or lockstep: through the node graph
      config: cam.yaml         # optional parameter overlay
      weights: bp.json         # optional BP weights; bp: false runs the PF alone
      expect:
        pf_bp.rmse_mm: {max: 0.010}
        pf.rmse_mm: {max: 0.5, of: measured.rmse_mm}   # a bound relative to another metric
        pf_bp.p99_abs_mm: [{max: 0.03}, {max: 1.0, of: pf.p99_abs_mm}]  # a list: each holds
        measured.valid_fraction: {min: 0.95}
    cases:
      - bag: welds/weld_017
      - bag: welds/weld_018
        expect: {pf_bp.rmse_mm: {max: 0.02}}    # replaces the default bound of this metric
      - scenario: step                          # rendered by the suite itself (cached)
        seed: 3001
        from: 501                               # frames 501.. (1-based, inclusive)
        scored: both    # errors over the frames where measurement and PF + BP both have a
                        # value (default each: every method over its own frames)

Paths are relative to the suite file. A case's ``expect`` overrides the
defaults metric by metric (``null`` drops a default bound). Everything is
checked when the suite is read, before any case runs: unknown keys, unknown
metrics, metrics that the mode or the bag cannot give (error statistics of a
bag without ground truth, latency of an offline run), missing bags, configs
and weights. Each error is one ``SuiteError`` line naming the case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from gap_tracking import topics
from gap_tracking.errors import GapTrackingError, SuiteError
from gap_tracking.evaluation import METHOD_TOPICS, SCORED, STAT_KEYS

MODES = ("offline", "lockstep")
DEFAULT_KEYS = {"mode", "config", "weights", "bp", "from", "to", "scored", "expect"}
CASE_KEYS = DEFAULT_KEYS | {"name", "bag", "scenario", "seed"}
BOUND_KEYS = {"min", "max", "of"}

# Metrics, named method.key as in ``evaluate --json`` (methods.<method>.<key>).
ERROR_KEYS = STAT_KEYS
METHODS = tuple(METHOD_TOPICS)
# What every run gives, with or without ground truth.
RUN_METRICS = ("frames.count", "measured.valid_fraction", "pf_bp.valid_fraction",
               "command.max_abs_offset_mm")
# What only a run through the node graph gives.
GRAPH_METRICS = ("command.max_abs_velocity_mm_s", "frames.dropped",
                 "latency.p50_ms", "latency.p99_ms", "latency.max_ms")
TRUTH_METRICS = tuple(f"{m}.{k}" for m in METHODS for k in ERROR_KEYS + ("valid_fraction",)
                      if f"{m}.{k}" not in RUN_METRICS)
METRICS = RUN_METRICS + GRAPH_METRICS + TRUTH_METRICS
# Metrics where larger is better (for a baseline comparison); for the others, |value|
# nearer 0 is better. frames.count is neither.
HIGHER_IS_BETTER = ("valid_fraction",)
NEUTRAL = ("frames.count",)


@dataclass(frozen=True)
class Bound:
    """``lo <= metric <= hi``; with ``of``, the limits are multiples of another metric."""

    metric: str
    lo: float | None = None
    hi: float | None = None
    of: str | None = None

    def limits(self, metrics: Mapping[str, float]) -> tuple[float | None, float | None]:
        """The bound's absolute limits for a run's metrics."""
        scale = 1.0 if self.of is None else metrics.get(self.of, math.nan)
        return (None if self.lo is None else self.lo * scale,
                None if self.hi is None else self.hi * scale)

    def text(self) -> str:
        """The bound as the suite wrote it, e.g. ``<= 0.5 x measured.rmse_mm``."""
        of = f" x {self.of}" if self.of else ""
        parts = [f">= {self.lo:g}{of}"] if self.lo is not None else []
        parts += [f"<= {self.hi:g}{of}"] if self.hi is not None else []
        return ", ".join(parts)


@dataclass(frozen=True)
class Check:
    """One bound held against one run."""

    metric: str
    value: float
    bound: str
    passed: bool
    why: str = ""


def check(bound: Bound, metrics: Mapping[str, float]) -> Check:
    """Whether a run's metrics meet ``bound``; NaN (no such figure in the run) fails."""
    value = metrics.get(bound.metric, math.nan)
    lo, hi = bound.limits(metrics)
    if math.isnan(value):
        return Check(bound.metric, value, bound.text(), False, "not measured in this run")
    if lo is not None and not value >= lo:
        return Check(bound.metric, value, bound.text(), False, f"{value:.6g} < {lo:.6g}")
    if hi is not None and not value <= hi:
        return Check(bound.metric, value, bound.text(), False, f"{value:.6g} > {hi:.6g}")
    return Check(bound.metric, value, bound.text(), True)


@dataclass(frozen=True)
class Case:
    """One bag (or rendered scenario) with its run settings and bounds."""

    name: str
    mode: str
    bag: Path | None = None
    scenario: str | None = None
    seed: int | None = None
    config: Path | None = None
    weights: Path | None = None
    bp: bool = True
    first: int | None = None
    last: int | None = None
    expect: tuple[Bound, ...] = field(default_factory=tuple)
    scored: str = "each"

    @property
    def source(self) -> str:
        """The bag path, or ``scenario:NAME:SEED``."""
        return str(self.bag) if self.bag is not None else f"scenario:{self.scenario}:{self.seed}"


@dataclass(frozen=True)
class Suite:
    """A suite file's cases."""

    path: Path
    cases: tuple[Case, ...]

    def only(self, pattern: str | None) -> Suite:
        """The cases whose name matches the shell pattern (all for None)."""
        from fnmatch import fnmatchcase
        if pattern is None:
            return self
        picked = tuple(c for c in self.cases if fnmatchcase(c.name, pattern))
        if not picked:
            raise SuiteError(f"{self.path}: no case matches --only {pattern!r}")
        return Suite(self.path, picked)


def _bound(where: str, metric: str, spec: Any) -> Bound:
    if metric not in METRICS:
        raise SuiteError(f"{where}: unknown metric {metric!r} (known: method.key with method "
                         f"in {', '.join(METHODS)} and key in {', '.join(ERROR_KEYS)}, "
                         f"valid_fraction; or {', '.join(RUN_METRICS + GRAPH_METRICS)})")
    if not isinstance(spec, dict) or not spec or set(spec) - BOUND_KEYS \
            or not {"min", "max"} & set(spec):
        raise SuiteError(f"{where}: {metric}: a bound is {{min: X}}, {{max: X}} or both, "
                         f"optionally with of: METRIC (or a list of such); got {spec!r}")
    limits = []
    for key in ("min", "max"):
        value = spec.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                  or math.isnan(value)):
            raise SuiteError(f"{where}: {metric}.{key} must be a number, got {value!r}")
        limits.append(None if value is None else float(value))
    of = spec.get("of")
    if of is not None and of not in METRICS:
        raise SuiteError(f"{where}: {metric}: of: unknown metric {of!r}")
    if limits[0] is not None and limits[1] is not None and limits[0] > limits[1]:
        raise SuiteError(f"{where}: {metric}: min {limits[0]:g} > max {limits[1]:g}")
    return Bound(metric, limits[0], limits[1], of)


def _path(base: Path, where: str, key: str, value: Any, must_be_file: bool) -> Path:
    if not isinstance(value, str) or not value:
        raise SuiteError(f"{where}: {key} must be a path, got {value!r}")
    path = (base / value).resolve()
    if not path.exists() or (must_be_file and not path.is_file()):
        raise SuiteError(f"{where}: {key} {value} does not exist ({path})")
    return path


def _frame(where: str, key: str, value: Any) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise SuiteError(f"{where}: {key} must be a frame number >= 1, got {value!r}")
    return value


def _case(base: Path, index: int, raw: Any, defaults: Mapping[str, Any]) -> Case:
    where = f"case {index + 1}"
    if not isinstance(raw, dict):
        raise SuiteError(f"{where}: must be a mapping with bag: or scenario:, got {raw!r}")
    unknown = set(raw) - CASE_KEYS
    if unknown:
        raise SuiteError(f"{where}: unknown key(s) {', '.join(sorted(unknown))} "
                         f"(known: {', '.join(sorted(CASE_KEYS))})")
    if ("bag" in raw) == ("scenario" in raw):
        raise SuiteError(f"{where}: give exactly one of bag: or scenario:")
    spec = {**defaults, **{k: v for k, v in raw.items() if k != "expect"}}
    if raw.get("name") is not None and not isinstance(raw["name"], str):
        raise SuiteError(f"{where}: name must be a string, got {raw['name']!r}")
    bag = scenario = seed = None
    if "bag" in raw:
        bag = _path(base, where, "bag", raw["bag"], must_be_file=False)
        name = raw.get("name") or str(raw["bag"])
    else:
        from gap_tracking.camera.scenarios import get_scenario
        try:
            scenario = get_scenario(str(raw["scenario"])).name
        except GapTrackingError as exc:
            raise SuiteError(f"{where}: {exc}") from None
        seed = raw.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise SuiteError(f"{where}: seed must be an integer, got {seed!r}")
        name = raw.get("name") or f"{scenario}-{'default' if seed is None else seed}"
    where = f"case {name!r}"
    mode = spec.get("mode", "offline")
    if mode not in MODES:
        raise SuiteError(f"{where}: mode must be one of {', '.join(MODES)}, got {mode!r}")
    bp = spec.get("bp", True)
    if not isinstance(bp, bool):
        raise SuiteError(f"{where}: bp must be true or false, got {bp!r}")
    config = _path(base, where, "config", spec["config"], True) if spec.get("config") else None
    weights = _path(base, where, "weights", spec["weights"], True) \
        if spec.get("weights") else None
    if weights is not None and not bp:
        raise SuiteError(f"{where}: weights given with bp: false")
    first, last = _frame(where, "from", spec.get("from")), _frame(where, "to", spec.get("to"))
    if first is not None and last is not None and first > last:
        raise SuiteError(f"{where}: from {first} > to {last}")
    scored = spec.get("scored", "each")
    if scored not in SCORED:
        raise SuiteError(f"{where}: scored must be one of {', '.join(SCORED)}, got {scored!r}")
    expect_raw = dict(defaults.get("expect") or {})
    case_expect = raw.get("expect") or {}
    if not isinstance(case_expect, dict):
        raise SuiteError(f"{where}: expect must map metrics to bounds")
    expect_raw.update(case_expect)
    bounds = tuple(_bound(where, m, one) for m, s in expect_raw.items() if s is not None
                   for one in (s if isinstance(s, list) and s else [s]))
    if not bounds:
        raise SuiteError(f"{where}: expects nothing (give expect: in the case or defaults)")
    case = Case(name, mode, bag, scenario, seed, config, weights, bp, first, last, bounds,
                scored)
    _check_available(case, where)
    return case


def _check_available(case: Case, where: str) -> None:
    """Refuse metrics this case's run cannot give: before anything runs."""
    needed = {b.metric for b in case.expect} | {b.of for b in case.expect if b.of}
    if case.mode == "offline":
        graph_only = sorted(needed & set(GRAPH_METRICS))
        if graph_only:
            raise SuiteError(f"{where}: {', '.join(graph_only)} only in mode: lockstep "
                             "(a run through the node graph)")
    if case.bag is not None and needed & set(TRUTH_METRICS):
        from gap_tracking.bagio import BagReader
        with BagReader(case.bag) as bag:
            bag.require(topics.IMAGE, topics.IMAGE_TYPE)
            truth = bag.count(topics.GROUND_TRUTH) > 0
        if not truth:
            raise SuiteError(f"{where}: {case.bag} has no ground truth "
                             f"({topics.GROUND_TRUTH}); only {', '.join(RUN_METRICS)} "
                             f"(and in lockstep {', '.join(GRAPH_METRICS)}) can be judged")


def load_suite(path: str | Path) -> Suite:
    """Read and check a suite file (SuiteError on the first problem found)."""
    path = Path(path)
    if not path.is_file():
        raise SuiteError(f"suite file {path} does not exist")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise SuiteError(f"{path}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(doc, dict) or set(doc) - {"defaults", "cases"}:
        raise SuiteError(f"{path}: a suite is a mapping with defaults: (optional) and cases:")
    defaults = doc.get("defaults") or {}
    if not isinstance(defaults, dict) or set(defaults) - DEFAULT_KEYS:
        raise SuiteError(f"{path}: defaults may hold {', '.join(sorted(DEFAULT_KEYS))}")
    if defaults.get("expect") is not None and not isinstance(defaults["expect"], dict):
        raise SuiteError(f"{path}: defaults: expect must map metrics to bounds")
    cases_raw = doc.get("cases")
    if not isinstance(cases_raw, list) or not cases_raw:
        raise SuiteError(f"{path}: cases: must be a non-empty list")
    base = path.resolve().parent
    try:
        cases = tuple(_case(base, i, c, defaults) for i, c in enumerate(cases_raw))
    except SuiteError as exc:
        raise SuiteError(f"{path}: {exc}") from None
    except GapTrackingError as exc:  # a bag that cannot be opened
        raise SuiteError(f"{path}: {exc}") from None
    names = [c.name for c in cases]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise SuiteError(f"{path}: case name(s) {', '.join(twice)} used twice (add name:)")
    return Suite(path, cases)
