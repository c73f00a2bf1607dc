"""``gap-tracking bench --graph``: the node graph on the wall clock, in each deployment mode.

Two runs per deployment mode (``launch --deployment``; ``cell`` and
``single`` also with ``--realtime``), each through the project's own
launcher in a subprocess, as a user starts them:

* **replay**: a rendered ``paper_ramp`` bag replayed at rate 1, ``loops``
  times (10 = 10 000 frames, 10 s), recorded. Frame-to-command latency
  from the recorded send-time probes (``recorded_run.run_latency_ms``): overall
  and per second of the run; frames without a measurement and estimate.
* **closed loop**: ``sine`` rendered in closed loop on the system clock, not
  recorded (the recorder competes for the same 2 cores): beam on gap and
  whether the replay kept real time (the replay's own figures), and the
  exposure-to-command latency the command node measured.

For both, the CPU time (user + system, from /proc) and the peak resident
memory of every process of the run. Beside each run, the machine's own
floor: a bare loop waking every 1 ms for ``FLOOR_S`` under the scheduling
the tracker's processes get in that mode, measured just before the replay
(``realtime.wakeup_floor``): how late the machine itself wakes a process.
``repeat`` runs each mode that many times back to back, and the report
gives each run and the worst (a run is judged by its worst). Figures are
this machine's: a benchmark, not a test.
"""

from __future__ import annotations

import json
import math
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

# Deployment modes (``launch --deployment``), each optionally with the launcher's own flags.
MODES = ("per-node", "cell", "cell --realtime", "single", "single --realtime")
POLL_S = 0.1
FLOOR_S = 5.0  # the wake-up floor beside each replay: 5 000 wake-ups
SOAK_SETTLE_S = 20.0  # a soak's "start" memory: this long after the launch began
TICKS = os.sysconf("SC_CLK_TCK")


@dataclass
class ProcessUse:
    """CPU seconds and resident memory (peak, first and last sample) of one process;
    its CPU share (of one core) while the frames streamed."""

    cpu_s: float = 0.0
    rss_mb: float = 0.0
    rss_first_mb: float = 0.0
    rss_last_mb: float = 0.0
    streaming_cpu_share: float = math.nan
    cpu_at_start_s: float = math.nan


@dataclass
class GraphRun:
    """What one launch printed, its run report (``launch --report``: each node's
    figures, the recorded run's counts), how long it took, what its processes used."""

    returncode: int
    stdout: str
    wall_s: float
    processes: dict[str, ProcessUse] = field(default_factory=dict)
    report: dict[str, Any] = field(default_factory=dict)

    def node(self, *names: str) -> dict[str, Any]:
        """The report of the first of these nodes that wrote one ({} when none did)."""
        return next((r for n in names if (r := self.report.get("nodes", {}).get(n))), {})


def _process_name(cmdline: list[str]) -> str:
    """'gap_measurement', 'recorder', 'gap_measurement+gap_estimator+offset_command', ..."""
    module = cmdline[cmdline.index("-m") + 1].rsplit(".", 1)[-1]
    if module in ("group", "all_in_one"):
        names = cmdline[cmdline.index("-m") + 2:]
        names = names[:names.index("--ros-args")] if "--ros-args" in names else names
        return "+".join(names) or module
    return module


def _sample(domain: int, into: dict[str, ProcessUse], settled: bool = True,
            history: dict[str, list[tuple[float, float]]] | None = None) -> None:
    """Read CPU time and resident memory of the run's node processes from /proc
    (``settled``: the run is past its start-up, so this is a "start" memory sample);
    each process's (Unix time, CPU s) added to ``history``."""
    tag = f"ROS_DOMAIN_ID={domain}\0".encode()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes()
            if b"gap_tracking.nodes" not in cmd or tag not in (entry / "environ").read_bytes():
                continue
            stat = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            status = (entry / "status").read_text()
        except OSError:
            continue
        name = _process_name(cmd.decode().split("\0"))
        use = into.setdefault(name, ProcessUse())
        use.cpu_s = max(use.cpu_s, (int(stat[11]) + int(stat[12])) / TICKS)
        if history is not None:
            history.setdefault(name, []).append((time.time(), use.cpu_s))
        rss = re.search(r"VmRSS:\s+(\d+) kB", status)
        if rss:
            mb = int(rss.group(1)) / 1024
            use.rss_mb = max(use.rss_mb, mb)
            use.rss_first_mb = use.rss_first_mb or (mb if settled else 0.0)
            use.rss_last_mb = mb


def run_launch(args: list[str], timeout_s: float = 600.0, settle_s: float = 0.0) -> GraphRun:
    """``gap-tracking launch ARGS`` on a fresh domain, its processes sampled meanwhile
    (memory "at the start": the first sample ``settle_s`` after the launch began; the CPU
    share over the stream: between the start and end its replay reports)."""
    domain = random.randint(1, 101)
    processes: dict[str, ProcessUse] = {}
    history: dict[str, list[tuple[float, float]]] = {}
    start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="gap_tracking_bench_") as tmp:
        report_path = Path(tmp) / "report.json"
        cmd = [sys.executable, "-m", "gap_tracking.cli", "launch", *args, "--domain-id",
               str(domain), "--report", str(report_path)]
        with open(Path(tmp) / "out.log", "w+") as out:
            proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, text=True,
                                    env={**os.environ, "PYTHONUNBUFFERED": "1"})
            while proc.poll() is None:
                _sample(domain, processes, time.monotonic() - start >= settle_s, history)
                if time.monotonic() - start > timeout_s:
                    proc.kill()
                time.sleep(POLL_S)
            out.seek(0)
            text = out.read()
        report = json.loads(report_path.read_text()) if report_path.exists() else {}
    run = GraphRun(proc.returncode, text, time.monotonic() - start, processes, report)
    replay = run.node("camera_replay", "weld_sim").get("replay", {})
    t0, t1 = replay.get("started_unix_s", 0.0), replay.get("finished_unix_s", 0.0)
    if 0 < t0 < t1:
        for name, samples in history.items():
            at = np.array(samples)
            cpu = np.interp([t0, t1], at[:, 0], at[:, 1])
            processes[name].streaming_cpu_share = float((cpu[1] - cpu[0]) / (t1 - t0))
    return run


def _percentiles(ms: np.ndarray) -> dict[str, float]:
    return {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max())}


def _scheduled(mode: str) -> list[str]:
    """A mode's launch arguments, its scheduling said either way: without
    ``--realtime``, ``--no-realtime``."""
    words = mode.split()
    return words if "--realtime" in words else words + ["--no-realtime"]


def bench_replay(bag: Path, mode: str, loops: int, work: Path) -> dict[str, Any]:
    """The recorded real-time replay of ``bag`` in one deployment mode."""
    from gap_tracking.recorded_run import run_latency_ms
    run_bag = work / f"replay_{mode.replace(' ', '_')}"
    run = run_launch(["--bag", str(bag), "--loop", str(loops), "--rate", "1",
                      "--record", str(run_bag), "--deployment", *_scheduled(mode)])
    out: dict[str, Any] = {"returncode": run.returncode, "wall_s": run.wall_s,
                           "processes": {k: vars(v) for k, v in run.processes.items()}}
    counts = run.report.get("run")
    if run.returncode != 0 or not counts:
        out["error"] = run.stdout[-800:]
        return out
    lat, _, _ = run_latency_ms(run_bag)
    shutil.rmtree(run_bag)  # figures taken: the next run of this mode records anew
    out.update(frames=counts.get("source_sent", counts["sent"]), recorded=counts["sent"],
               dropped=counts["dropped"], latency=_percentiles(lat),
               p99_per_second_ms=[float(np.percentile(lat[i:i + 1000], 99))
                                  for i in range(0, lat.size, 1000)])
    return out


def bench_closed_loop(mode: str) -> dict[str, Any]:
    """``sine`` in closed loop on the system clock in one deployment mode (not recorded)."""
    run = run_launch(["--scenario", "sine", "--deployment", *_scheduled(mode)])
    out: dict[str, Any] = {"returncode": run.returncode, "wall_s": run.wall_s,
                           "processes": {k: vars(v) for k, v in run.processes.items()}}
    replay = run.node("camera_replay", "weld_sim").get("replay", {})
    lat = run.node("offset_command").get("latency")
    if run.returncode != 0 or "beam_on_gap" not in replay or not lat:
        out["error"] = run.stdout[-800:]
        return out
    out.update(beam_on_gap=replay["beam_on_gap"], kept_real_time=replay["kept_real_time"],
               latency={k: lat[k] for k in ("p50_ms", "p99_ms", "max_ms")},
               p99_per_second_ms=lat["p99_per_second_ms"])
    return out


def bench_wakeup_floor(mode: str, seconds: float = FLOOR_S) -> dict[str, Any]:
    """The machine's wake-up floor (``realtime.wakeup_floor``) under the scheduling the
    critical path gets in ``mode`` (``run_plan.scheduling``), in a process of its own."""
    from gap_tracking.run_plan import scheduling
    spec = scheduling("gap_measurement", "--realtime" in mode.split())
    out = subprocess.run([sys.executable, "-m", "gap_tracking.realtime", "floor",
                          str(seconds), *([spec] if spec else [])],
                         capture_output=True, text=True, timeout=seconds + 60)
    if out.returncode != 0:
        return {"error": out.stderr[-300:]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def worst_of(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The worst of repeated runs of one kind: the highest latency p99 and max, the most
    frames dropped, the lowest beam on gap, the highest floor p99; failed runs counted."""
    ok = [r for r in runs if "error" not in r]
    worst: dict[str, Any] = {"runs": len(runs), "failed": len(runs) - len(ok)}
    if not ok:
        return worst
    worst["p99_ms"] = max(r["latency"]["p99_ms"] for r in ok)
    worst["max_ms"] = max(r["latency"]["max_ms"] for r in ok)
    if all("dropped" in r for r in ok):
        worst["dropped"] = max(r["dropped"] for r in ok)
    if all("beam_on_gap" in r for r in ok):
        worst["beam_on_gap"] = min(r["beam_on_gap"] for r in ok)
    floors = [r["floor"]["p99_ms"] for r in ok if "p99_ms" in r.get("floor", {})]
    if floors:
        worst["floor_p99_ms"] = max(floors)
    return worst


def bench_messaging_floor(seconds: float = 5.0) -> dict[str, float]:
    """What one message a millisecond costs here, apart from any work: a publisher and a
    subscriber process, 1000 messages/s; each one's CPU share of a core (its last line)."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(random.randint(1, 101)),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}

    def start(role: str, s: float) -> subprocess.Popen[str]:
        return subprocess.Popen([sys.executable, "-m", "gap_tracking.nodes.floor", role, str(s)],
                                stdout=subprocess.PIPE, text=True, env=env)
    sub = start("sub", seconds + 2.0)
    time.sleep(1.0)
    pub = start("pub", seconds)
    out = {}
    for proc in (pub, sub):
        role, share, taken = proc.communicate(timeout=seconds + 30)[0].splitlines()[-1].split()
        out[f"{role}_cpu_share"] = float(share)
        if role == "sub":
            out["taken"] = int(taken)
    return out


def run_soak(minutes: float, deployment: str = "cell", realtime: bool = False,
             progress: bool = True) -> dict[str, Any]:
    """A long real-time replay with the recorder on, in one deployment mode: drops, the
    memory of every process at the start and the end, and the latency per minute."""
    from gap_tracking.camera.scenarios import get_scenario
    from gap_tracking.camera.synth import write_scenario_bag
    from gap_tracking.config import load_config
    from gap_tracking.recorded_run import run_latency_ms
    loops = max(1, int(round(minutes * 60)))
    with tempfile.TemporaryDirectory(prefix="gap_tracking_soak_") as tmp:
        work = Path(tmp)
        bag = work / "paper_ramp"
        write_scenario_bag(get_scenario("paper_ramp"), load_config(), bag, progress=False)
        if progress:
            print(f"soak: {loops} s of real-time replay, recorded, deployment {deployment} ...",
                  file=sys.stderr, flush=True)
        run = run_launch(["--bag", str(bag), "--loop", str(loops), "--rate", "1",
                          "--record", str(work / "run"), "--timeout", str(loops + 300),
                          "--deployment", deployment,
                          "--realtime" if realtime else "--no-realtime"],
                         timeout_s=loops + 600,
                         settle_s=SOAK_SETTLE_S)
        out: dict[str, Any] = {"seconds": loops, "deployment": deployment, "realtime": realtime,
                               "returncode": run.returncode,
                               "wall_s": run.wall_s,
                               "processes": {k: vars(v) for k, v in run.processes.items()}}
        counts = run.report.get("run")
        if run.returncode != 0 or not counts:
            out["error"] = run.stdout[-800:]
            return out
        lat, _, _ = run_latency_ms(work / "run")
    out.update(frames=counts.get("source_sent", counts["sent"]), recorded=counts["sent"],
               dropped=counts["dropped"], latency=_percentiles(lat),
               per_minute=[_percentiles(lat[i:i + 60_000]) for i in range(0, lat.size, 60_000)])
    return out


def format_soak(r: dict[str, Any]) -> str:
    """The human-readable soak report."""
    if "error" in r:
        return f"soak: FAILED (exit {r['returncode']}): {r['error'][-300:]}"
    lat = r["latency"]
    rt = " --realtime" if r.get("realtime") else ""
    lines = [f"soak: {r['seconds']} s, deployment {r['deployment']}{rt}, {r['frames']} frames, "
             f"{r.get('recorded')} recorded, {r['dropped']} dropped; latency p50 "
             f"{lat['p50_ms']:.2f} ms, p99 {lat['p99_ms']:.2f} ms, max {lat['max_ms']:.2f} ms",
             "  per minute (p50 / p99 / max ms): " + "; ".join(
                 f"{m['p50_ms']:.1f} / {m['p99_ms']:.1f} / {m['max_ms']:.0f}"
                 for m in r["per_minute"])]
    for name, use in sorted(r["processes"].items()):
        lines.append(f"  {name:<44} RSS {use['rss_first_mb']:6.0f} MB "
                     f"{SOAK_SETTLE_S:.0f} s in, "
                     f"{use['rss_last_mb']:6.0f} MB at the end (peak {use['rss_mb']:.0f}); "
                     f"CPU {use['cpu_s']:.0f} s")
    return "\n".join(lines)


def run_graph_bench(loops: int = 10, modes: tuple[str, ...] = MODES, repeat: int = 1,
                    progress: bool = True, floor_s: float = FLOOR_S) -> dict[str, Any]:
    """Every mode ``repeat`` times back to back, each time the wake-up floor, the replay
    and the closed loop; the report of ``format_graph_bench``."""
    from gap_tracking.camera.scenarios import get_scenario
    from gap_tracking.camera.synth import write_scenario_bag
    from gap_tracking.config import load_config
    report: dict[str, Any] = {"loops": loops, "repeat": repeat, "modes": {},
                              "messaging_floor": bench_messaging_floor()}
    with tempfile.TemporaryDirectory(prefix="gap_tracking_graph_bench_") as tmp:
        work = Path(tmp)
        bag = work / "paper_ramp"
        write_scenario_bag(get_scenario("paper_ramp"), load_config(), bag, progress=False)
        for i, mode in enumerate(modes, 1):
            runs: dict[str, list[dict[str, Any]]] = {"replay": [], "closed_loop": []}
            for k in range(1, repeat + 1):
                if progress:
                    print(f"[{i}/{len(modes)}] {mode}, run {k}/{repeat}: floor {floor_s:g} s, "
                          f"replay of {loops} s, then closed loop ...", file=sys.stderr,
                          flush=True)
                floor = bench_wakeup_floor(mode, floor_s)
                for kind, run in (("replay", bench_replay(bag, mode, loops, work)),
                                  ("closed_loop", bench_closed_loop(mode))):
                    run["floor"] = floor
                    runs[kind].append(run)
            report["modes"][mode] = {kind: {"runs": r, "worst": worst_of(r)}
                                     for kind, r in runs.items()}
    return report


def format_graph_bench(report: dict[str, Any]) -> str:
    """The human-readable report."""
    f = report["messaging_floor"]
    lines = [f"messaging floor, 1000 messages/s between two processes, no work: publisher "
             f"{f['pub_cpu_share']:.0%} of a core, subscriber {f['sub_cpu_share']:.0%} "
             f"({f['taken']} taken)"]
    for mode, kinds in report["modes"].items():
        lines.append(f"deployment {mode}")
        for kind, both in kinds.items():
            runs = both["runs"]
            for k, r in enumerate(runs, 1):
                lines.extend(_format_run(kind if len(runs) == 1 else f"{kind} {k}", r))
            if len(runs) > 1:
                lines.append(f"  {kind}: worst of {len(runs)}: " + _format_worst(both["worst"]))
    return "\n".join(lines)


def _format_worst(w: dict[str, Any]) -> str:
    if "p99_ms" not in w:
        return f"all {w['runs']} failed"
    out = f"p99 {w['p99_ms']:.2f} ms, max {w['max_ms']:.2f} ms"
    if "floor_p99_ms" in w:
        out += f" (floor p99 {w['floor_p99_ms']:.2f} ms)"
    if "dropped" in w:
        out += f", {w['dropped']} dropped"
    if "beam_on_gap" in w:
        out += f", beam on gap {w['beam_on_gap']:.2%}"
    return out + (f"; {w['failed']} runs FAILED" if w["failed"] else "")


def _format_run(kind: str, r: dict[str, Any]) -> list[str]:
    """One run's lines."""
    if "error" in r:
        return [f"  {kind}: FAILED (exit {r['returncode']}): {r['error'][-300:]}"]
    lat = r["latency"]
    head = (f"  {kind}: latency p50 {lat['p50_ms']:.2f} ms, p99 {lat['p99_ms']:.2f} "
            f"ms, max {lat['max_ms']:.2f} ms")
    floor = r.get("floor", {})
    if "p99_ms" in floor:
        head += (f" (the machine's floor, the same scheduling: wake-up p99 "
                 f"{floor['p99_ms']:.2f} ms, max {floor['max_ms']:.2f} ms)")
    if "frames" in r:
        head += f"; {r['frames']} frames, {r.get('recorded')} recorded, {r['dropped']} dropped"
    else:
        head += (f"; beam on gap {r['beam_on_gap']:.2%}, "
                 f"{'kept' if r['kept_real_time'] else 'did NOT keep'} real time")
    lines = [head, "    p99 per second (ms): " +
             " ".join(f"{v:.1f}" for v in r["p99_per_second_ms"])]
    shares = [u["streaming_cpu_share"] for u in r["processes"].values()]
    for name, use in sorted(r["processes"].items()):
        lines.append(f"    {name:<48} CPU {use['cpu_s']:6.2f} s in a "
                     f"{r['wall_s']:.0f} s launch, {use['streaming_cpu_share']:4.0%} "
                     f"of a core while streaming, peak RSS {use['rss_mb']:6.0f} MB")
    if all(math.isfinite(x) for x in shares):
        lines.append(f"    all processes while streaming: {sum(shares):.0%} of a core "
                     f"({os.cpu_count()} cores)")
    return lines
