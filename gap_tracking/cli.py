"""``gap-tracking``: the command-line front end.

Every subcommand turns a GapTrackingError (bad bag, bad config, bad
argument) into one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable, Sequence

from gap_tracking import commands
from gap_tracking.errors import GapTrackingError
from gap_tracking.measurement import MEASUREMENTS

EXIT_BAD_INPUT = 2
DEFAULT_FEATURES = "pf_estimate"


def _positive_int(text: str) -> int:
    """An integer >= 1 (argparse type): exit 2 naming the value otherwise."""
    value = int(text) if text.strip().lstrip("+").isdigit() else 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value


def _positive_float(text: str) -> float:
    """A number > 0 (argparse type): exit 2 naming the value otherwise."""
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def _add_config(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, default=None, action="append",
                   help="parameter YAML overlaid on the default config/gap_tracking.yaml; "
                        "repeatable, each overlaid in turn (a camera block, then an "
                        "estimator overlay)")


def _add_seam(p: argparse.ArgumentParser) -> None:
    from gap_tracking.seam_path import PAPER_SPEED_MM_S
    p.add_argument("--seam-line", default=None, metavar="ANGLE_DEG,OFFSET_MM",
                   help="the truth is a straight seam at this angle to the path (+: toward + "
                        "deviation) and this deviation at the first frame (a real weld)")
    p.add_argument("--seam-csv", type=Path, default=None,
                   help="the truth is this seam: rows distance_mm,lateral_mm along the weld")
    p.add_argument("--weld-speed", type=float, default=PAPER_SPEED_MM_S, metavar="MM_S",
                   help=f"welding speed along the seam (default {PAPER_SPEED_MM_S:.2f}: "
                        f"2.5 m/min)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(prog="gap-tracking", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("synth", help="render a scenario to a rosbag2 MCAP bag")
    p.add_argument("--scenario", required=True,
                   help="paper_ramp, sine, step, vibration, dropout, tacks, mismatch, narrowing")
    p.add_argument("--out", required=True, type=Path, help="output bag folder (must not exist)")
    p.add_argument("--seed", type=int, default=None, help="weld seed (default: the scenario's)")
    p.add_argument("--bit-depth", type=int, default=8, choices=range(8, 17), metavar="8-16",
                   help="8: mono8 frames (default); 10, 12, ...: a camera of that many bits, "
                        "in mono16 (read it with camera.bit_depth set to the same)")
    p.add_argument("--colour", action="store_true",
                   help="bgr8 frames of a colour sensor behind an NIR filter: the NIR in the "
                        "red channel (read it with camera.channel: red)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_config(p)
    p.set_defaults(func=commands.cmd_synth)

    p = sub.add_parser("reference", help="the paper's measurement over a bag, against truth")
    p.add_argument("bag", type=Path)
    p.add_argument("--from", dest="from_", type=int, default=None, help="first frame (1-based)")
    p.add_argument("--to", type=int, default=None, help="last frame (inclusive)")
    p.add_argument("--json", action="store_true")
    _add_config(p)
    p.set_defaults(func=commands.cmd_reference)

    p = sub.add_parser("offline", help="measurement + PF + BP over a bag, no ROS")
    p.add_argument("bag", type=Path)
    p.add_argument("--out", required=True, type=Path, help="run bag to write (MCAP)")
    p.add_argument("--weights", type=Path, default=None, help="BP weights (default: config)")
    p.add_argument("--no-bp", action="store_true", help="PF only")
    p.add_argument("--measurement", choices=MEASUREMENTS, default="robust",
                   help="what the filter is fed: robust (the production measurement, as "
                        "the nodes) or reference (the paper's method, its noise)")
    p.add_argument("--results-only", action="store_true",
                   help="record what the tracker publishes and the bag's truth only: not "
                        "the paper's reference measurement beside every frame nor the Kalman "
                        "baseline (a bag library at the chain's speed)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_config(p)
    p.set_defaults(func=commands.cmd_offline)

    p = sub.add_parser("evaluate", help="error statistics of a run bag")
    p.add_argument("run_bag", type=Path)
    p.add_argument("--truth", type=Path, default=None, help="bag with /gap/ground_truth")
    p.add_argument("--from", dest="from_", type=int, default=None, help="first frame (1-based)")
    p.add_argument("--to", type=int, default=None, help="last frame (inclusive)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--plot", type=Path, default=None, help="PNG of deviation and error curves")
    p.add_argument("--scored", choices=("each", "both"), default="each",
                   help="errors of each method over its own frames (default), or of all over "
                        "the frames where the measurement and PF + BP both have a value")
    _add_seam(p)
    p.set_defaults(func=commands.cmd_evaluate)

    p = sub.add_parser("view", help="a run's frames with what the measurement found on them")
    p.add_argument("run_bag", type=Path, help="run bag (offline, or a recorded launch)")
    p.add_argument("--bag", type=Path, default=None,
                   help="the bag of the run's images (default: the run bag itself)")
    p.add_argument("--out", type=Path, default=None, help="VIDEO.mp4, or a folder of PNGs")
    p.add_argument("--sheet", type=Path, default=None, help="contact sheet PNG")
    p.add_argument("--mcap", type=Path, default=None,
                   help="an MCAP for the Foxglove app: images, overlays, deviations")
    p.add_argument("--from", dest="from_", type=int, default=None, help="first frame (1-based)")
    p.add_argument("--to", type=int, default=None, help="last frame (inclusive)")
    p.add_argument("--fps", type=float, default=30.0, help="video frame rate (default 30)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_config(p)
    p.set_defaults(func=commands.cmd_view)

    p = sub.add_parser("calibrate", help="a new camera's block from a bag of its first "
                       "seconds, or --check a config against a bag")
    p.add_argument("bag", type=Path, help="a bag of the first seconds of a weld")
    p.add_argument("--out", type=Path, default=None, help="the camera overlay to write (YAML)")
    p.add_argument("--mm-per-px", type=float, default=None,
                   help="your calibration (mm per pixel); the image cannot tell it")
    p.add_argument("--frames", type=int, default=1000, help="frames read (default 1000)")
    p.add_argument("--check", type=Path, default=None, metavar="CAM.yaml",
                   help="measure the bag with this config and say whether it fits (exit 1: "
                        "it does not)")
    _add_config(p)
    p.set_defaults(func=commands.cmd_calibrate)

    p = sub.add_parser("train", help="train the BP compensator")
    p.add_argument("bags", type=Path, nargs="+")
    p.add_argument("--out", required=True, type=Path, help="weights file (JSON)")
    p.add_argument("--features", default=DEFAULT_FEATURES,
                   help=f"comma-separated online features (default {DEFAULT_FEATURES})")
    p.add_argument("--from", dest="from_", type=int, default=None, help="first frame of each bag")
    p.add_argument("--to", type=int, default=None, help="last frame of each bag")
    p.add_argument("--hidden", type=int, default=None, help="hidden neurons (default 2p+1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-iter", type=int, default=3000)
    p.add_argument("--mse-goal", type=float, default=1e-3)
    p.add_argument("--weight-decay", type=float, default=0.01, help="L2 penalty (Adam)")
    p.add_argument("--not-odd", action="store_true",
                   help="do not impose mirror symmetry (odd network)")
    p.add_argument("--bound-mm", type=float, default=0.05, help="clip of the correction")
    _add_seam(p)
    p.add_argument("--measurement", choices=MEASUREMENTS, default="robust",
                   help="what the filter is fed while training (as offline --measurement)")
    _add_config(p)
    p.set_defaults(func=commands.cmd_train)

    p = sub.add_parser("launch", help="start the ROS 2 node graph and run to the end")
    p.add_argument("--bag", type=Path, default=None, help="bag to replay (open loop)")
    p.add_argument("--scenario", default=None, help="scenario to render (closed loop)")
    p.add_argument("--mode", choices=["replay", "closed-loop"], default=None,
                   help="with --nodes without a frame source: the whole graph's (replay: "
                        "a bag replayed elsewhere; closed-loop, the default: a camera on the "
                        "head); with one it is implied (--bag: replay, --scenario: "
                        "closed-loop)")
    p.add_argument("--rate", type=float, default=1.0, help="replay rate (0 = as fast as possible)")
    p.add_argument("--lockstep", action="store_true", help="frame k+1 after estimate k")
    p.add_argument("--loop", type=int, default=1, help="replay the bag this many times")
    p.add_argument("--weights", type=Path, default=None, help="BP weights (default: config)")
    p.add_argument("--no-bp", action="store_true", help="PF only")
    p.add_argument("--record", type=Path, default=None, help="record a run bag (MCAP)")
    p.add_argument("--view", nargs="?", const="8765", default=None, metavar="[HOST:]PORT",
                   help="serve a live view to the Foxglove app (WebSocket, default "
                        "127.0.0.1:8765)")
    p.add_argument("--view-mcap", type=Path, default=None, metavar="FILE.mcap",
                   help="also record the live view (frames, overlays, deviations at 30 Hz) "
                        "to a Foxglove MCAP; implies --view")
    p.add_argument("--deployment", default="cell", metavar="MODE|LAYOUT",
                   help="processes of the run. cell (default): measurement, estimator and "
                        "command in one, the simulated camera and servo in another; single: "
                        "all in one; per-node: one per node; or a layout of your own, e.g. "
                        "servo_sim+weld_sim,gap_measurement,gap_estimator+offset_command")
    p.add_argument("--single-process", dest="deployment", action="store_const",
                   const="single", help="same as --deployment single")
    p.add_argument("--nodes", default=None, metavar="NODE,NODE",
                   help="start only these nodes (e.g. gap_measurement,gap_estimator,"
                        "offset_command: the cell's part of the graph), until SIGINT/SIGTERM")
    p.add_argument("--namespace", default=None, metavar="NS",
                   help="run every node under this namespace (topics /NS/gap/estimate, ...)")
    p.add_argument("--domain-id", type=int, default=None,
                   help="ROS_DOMAIN_ID (default: random for the whole graph, the environment's "
                        "for --nodes)")
    p.add_argument("--discovery", choices=["localhost", "subnet", "off"], default=None,
                   help="ROS_AUTOMATIC_DISCOVERY_RANGE (default: localhost for the whole "
                        "graph, subnet for --nodes)")
    p.add_argument("--static-peers", default=None, metavar="HOST;HOST",
                   help="ROS_STATIC_PEERS: hosts to discover beyond the range")
    p.add_argument("--timeout", type=float, default=None,
                   help="give up after this many s (default 600; none for --nodes without "
                        "a frame source)")
    p.add_argument("--wait-for", action="append", default=[], metavar="TOPIC:N",
                   help="also wait for N subscribers of TOPIC (e.g. a robot cell's) before "
                        "the first frame; repeatable")
    p.add_argument("--wait-ready", default=None, metavar="NODE,NODE",
                   help="also wait for these nodes of another launch to be matched (e.g. the "
                        "robot PC's gap_estimator,recorder) before the first frame")
    p.add_argument("--filter-topics", action="store_true",
                   help="also publish /gap/estimate_pf and /gap/estimate_kf (always in "
                        "lock-step)")
    p.add_argument("--realtime", action=argparse.BooleanOptionalAction, default=None,
                   help="SCHED_FIFO + mlockall for the tracker's processes (needs root, "
                        "CAP_SYS_NICE or an rtprio limit; the first line says whether this "
                        "machine allows it); default: on with --nodes without a frame source "
                        "(beside a cell's camera) where allowed, else normal scheduling")
    p.add_argument("--debug-image", action=argparse.BooleanOptionalAction, default=None,
                   help="also publish /gap/debug_image and /gap/markers (at most 30 Hz, "
                        "for RViz); default: on with --nodes that run gap_measurement "
                        "without a frame source (the host the camera's frames come to)")
    p.add_argument("--use-sim-time", action="store_true",
                   help="run the graph on bag time: the replay publishes /clock at each "
                        "frame's stamp and every other node takes it (use_sim_time:=true)")
    p.add_argument("--verbose", action="store_true", help="print every node log line")
    p.add_argument("--report", type=Path, default=None, metavar="FILE.json",
                   help="write each node's end-of-run figures (and the recorded run's) as JSON")
    _add_config(p)
    p.set_defaults(func=commands.cmd_launch)

    p = sub.add_parser("regress", help="run a regression suite of bags against bounds")
    p.add_argument("suite", type=Path, help="suite YAML (cases: bags and expected bounds)")
    p.add_argument("--json", type=Path, default=None, help="write every case's metrics here")
    p.add_argument("--junit", type=Path, default=None, help="write JUnit XML here (CI)")
    p.add_argument("--baseline", type=Path, default=None,
                   help="an earlier --json report: fail a metric that got worse than there")
    p.add_argument("--tolerance", type=float, default=0.05,
                   help="relative worsening allowed against --baseline (default 0.05)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a Dask distributed scheduler (tcp://host:8786) to run the cases on")
    p.add_argument("--only", default=None, metavar="PATTERN", help="cases whose name matches")
    p.add_argument("--cache", type=Path, default=None,
                   help="result cache folder (default ~/.cache/gap_tracking/regress)")
    p.add_argument("--no-cache", action="store_true", help="run every case, store nothing")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=commands.cmd_regress)

    p = sub.add_parser("bench", help="performance suite (figures, targets, peer ratios)")
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.add_argument("--graph", action="store_true",
                   help="the node graph on the wall clock, in each deployment mode: latency "
                        "per second, drops, beam on gap, CPU and RSS per process")
    p.add_argument("--soak", type=float, default=0.0, metavar="MINUTES",
                   help="a real-time replay this long, recorded: drops, RSS at start and "
                        "end, latency per minute")
    p.add_argument("--deployment", default=None, metavar="MODE|LAYOUT",
                   help="--soak: how the nodes share processes, as for launch (default cell: "
                        "measurement, estimator and command in one, camera and servo in "
                        "another); --graph: this deployment only (default: every mode)")
    p.add_argument("--realtime", action="store_true",
                   help="--soak, --graph --deployment: as launch --realtime")
    p.add_argument("--loops", type=int, default=10,
                   help="--graph: seconds of replay (1000-frame loops of paper_ramp)")
    p.add_argument("--repeat", type=_positive_int, default=1, metavar="N",
                   help="--graph: run each deployment N times back to back and print each "
                        "run and the worst")
    p.add_argument("--floor-s", type=_positive_float, default=5.0, metavar="S",
                   help="--graph: how long the bare 1 kHz wake-up loop beside each run "
                        "measures the machine's own floor (default 5 s: 5000 wake-ups)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    _add_config(p)
    p.set_defaults(func=commands.cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``gap-tracking``."""
    args = build_parser().parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except GapTrackingError as exc:
        print(f"gap-tracking {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"gap-tracking {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
