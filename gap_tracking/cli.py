"""``gap-tracking``: the command-line front end (SPEC section 5).

Every subcommand turns a GapTrackingError (bad bag, bad config, bad
argument) into one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from gap_tracking.config import load_config
from gap_tracking.errors import GapTrackingError

EXIT_BAD_INPUT = 2


def _add_config(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, default=None,
                   help="parameter YAML overlaid on the default config/gap_tracking.yaml")


def cmd_synth(args: argparse.Namespace) -> int:
    """Render a scenario to a rosbag2 MCAP bag."""
    from gap_tracking.camera.scenarios import get_scenario
    from gap_tracking.camera.synth import write_scenario_bag
    scenario = get_scenario(args.scenario)
    config = load_config(args.config)
    n = write_scenario_bag(scenario, config, args.out, seed=args.seed,
                           progress=not args.quiet)
    print(f"wrote {n} frames of {scenario.name} (seed "
          f"{scenario.seed if args.seed is None else args.seed}) to {args.out}")
    return 0


def cmd_reference(args: argparse.Namespace) -> int:
    """Run the paper's reference measurement over a bag and print its error statistics."""
    from gap_tracking.camera.replay import iter_bag_frames
    from gap_tracking.evaluation import PAPER_TABLE2, PAPER_TABLE3, error_stats, format_table
    from gap_tracking.evaluation import segment_slice
    from gap_tracking.measurement.frames import to_mono8
    from gap_tracking.measurement.reference import measure_reference
    config = load_config(args.config)
    measured, truth = [], []
    for f in iter_bag_frames(args.bag, config.camera):
        r = measure_reference(to_mono8(f.image), config.camera, config.reference)
        measured.append(r.deviation_mm)
        truth.append(f.truth_mm)
    if not np.isfinite(truth).any():
        raise GapTrackingError(f"{args.bag}: no ground truth (/gap/ground_truth) to compare with")
    segments = [segment_slice(len(truth), args.from_, args.to)] if args.from_ or args.to else \
        [(1, min(500, len(truth))), (min(501, len(truth)), len(truth))]
    result = {}
    for first, last in segments:
        stats = error_stats(measured[first - 1:last], truth[first - 1:last])
        result[f"{first}-{last}"] = stats
        if not args.json:
            paper = PAPER_TABLE2 if (first, last) == (1, 500) else \
                PAPER_TABLE3 if (first, last) == (501, 1000) else None
            print(f"paper reference measurement (P1/P2 average, integer px), "
                  f"frames {first}-{last}:")
            print(format_table({"measured": stats}, paper))
    if args.json:
        print(json.dumps(result))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(prog="gap-tracking", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("synth", help="render a scenario to a rosbag2 MCAP bag")
    p.add_argument("--scenario", required=True, help="paper_ramp, sine, step, vibration, dropout")
    p.add_argument("--out", required=True, type=Path, help="output bag folder (must not exist)")
    p.add_argument("--seed", type=int, default=None, help="weld seed (default: the scenario's)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_config(p)
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("reference", help="the paper's measurement over a bag, against truth")
    p.add_argument("bag", type=Path)
    p.add_argument("--from", dest="from_", type=int, default=None, help="first frame (1-based)")
    p.add_argument("--to", type=int, default=None, help="last frame (inclusive)")
    p.add_argument("--json", action="store_true")
    _add_config(p)
    p.set_defaults(func=cmd_reference)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``gap-tracking``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except (GapTrackingError, ValueError) as exc:
        print(f"gap-tracking {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"gap-tracking {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
