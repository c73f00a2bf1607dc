"""What each ``gap-tracking`` subcommand does, once its arguments are parsed
(``gap_tracking.cli`` parses them and turns a GapTrackingError into exit code 2)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from gap_tracking.config import load_config
from gap_tracking.errors import ConfigError, GapTrackingError


def cmd_synth(args: argparse.Namespace) -> int:
    """Render a scenario to a rosbag2 MCAP bag."""
    from gap_tracking.camera.scenarios import get_scenario
    from gap_tracking.camera.synth import write_scenario_bag
    scenario = get_scenario(args.scenario)
    config = load_config(args.config)
    if args.colour and args.bit_depth != 8:
        raise ConfigError("--colour gives bgr8: 8 bits (drop --bit-depth)")
    n = write_scenario_bag(scenario, config, args.out, seed=args.seed,
                           progress=not args.quiet, bit_depth=args.bit_depth,
                           colour=args.colour)
    depth = "mono8" if args.bit_depth == 8 else f"{args.bit_depth}-bit data in mono16"
    if args.colour:
        depth = "bgr8, the NIR in red"
    cam = config.camera
    if not cam.upright:
        depth += f", weld advancing {cam.advance}{', mirrored' if cam.mirror else ''}"
    print(f"wrote {n} frames of {scenario.name} (seed "
          f"{scenario.seed if args.seed is None else args.seed}, {depth}) to {args.out}")
    return 0


def cmd_reference(args: argparse.Namespace) -> int:
    """Run the paper's reference measurement over a bag and print its error statistics."""
    from gap_tracking.camera.replay import iter_bag_frames
    from gap_tracking.evaluation import error_stats, format_table, paper_rows, segment_slice
    from gap_tracking.measurement.frames import to_mono8
    from gap_tracking.measurement.reference import measure_reference
    config = load_config(args.config)
    measured, truth = [], []
    for f in iter_bag_frames(args.bag, config.camera):
        gray = to_mono8(f.image, config.camera.bit_depth)
        r = measure_reference(gray, config.camera, config.reference)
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
            paper = paper_rows(first, last)
            print(f"paper reference measurement (P1/P2 average, integer px), "
                  f"frames {first}-{last}:")
            print(format_table({"measured": stats}, paper))
    if args.json:
        print(json.dumps(result))
    return 0


def _compensator(config, weights: Path | None, no_bp: bool):
    """The BP compensator for a run: --weights, else the config's; warns on fallback."""
    from dataclasses import replace

    from gap_tracking.estimation.estimator import load_compensator
    if no_bp:
        return None
    if weights is not None:
        config = replace(config, compensator=replace(config.compensator, weights=str(
            weights.resolve()), fallback_to_pf=False))
    comp, warning = load_compensator(config)
    if warning:
        print(f"gap-tracking: warning: {warning}", file=sys.stderr)
    return comp


def cmd_offline(args: argparse.Namespace) -> int:
    """Measurement -> PF -> BP over a bag, without ROS, into a run bag."""
    from gap_tracking.pipeline import run_offline
    config = load_config(args.config)
    comp = _compensator(config, args.weights, args.no_bp)
    summary = run_offline(args.bag, args.out, config, comp, progress=not args.quiet,
                          measurement=args.measurement, results_only=args.results_only)
    print(f"offline: {summary['frames']} frames ({summary['invalid_measurements']} without a "
          f"valid gap) in {summary['seconds']:.2f} s = {summary['frames_per_s']:.0f} frames/s "
          f"-> {args.out}")
    if np.isfinite(summary["vibration_hz"]):
        print(f"offline: vibration mode found and modelled: {summary['vibration_hz']:.2f} Hz, "
              f"amplitude {summary['vibration_amplitude_mm']:.4f} mm (modelled from "
              f"{summary['vibration_found_s'] * 1e3:.0f} ms into the run)")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Error statistics of a run bag against its ground truth."""
    from gap_tracking.evaluation import (evaluate_run, format_overview, format_table,
                                         format_width, has_truth, load_run, paper_rows,
                                         plot_run, run_overview, valid_fractions)
    seam = _seam(args)
    if seam is None and args.truth is None and not has_truth(args.run_bag):
        overview = run_overview(args.run_bag)  # a real weld: no error figures
        print(json.dumps(overview) if args.json else f"{args.run_bag}: "
              f"{format_overview(overview)}")
        return 0
    known = seam.deviation_mm(args.truth or args.run_bag) if seam is not None else None
    run = load_run(args.run_bag, args.truth, known)
    result = evaluate_run(run, args.from_, args.to, args.scored)
    first, last = result["segment"]  # type: ignore[misc]
    if args.plot:
        plot_run(run, first, last, args.plot, title=f"{args.run_bag.name}: frames {first}-{last}")
    if args.json:
        print(json.dumps(result))
        return 0
    paper = paper_rows(first, last)
    both = " where measurement and PF + BP both have a value" if args.scored == "both" else ""
    print(f"{args.run_bag}: frames {first}-{last} ({result['frames']} frames), errors in "
          f"mm{both}")
    print(format_table(result["methods"], paper))  # type: ignore[arg-type]
    valid = valid_fractions(run, first, last)
    print("valid frames: " + ", ".join(f"{k} {v:.1%}" for k, v in valid.items()))
    if "closed_loop" in result:
        cl = result["closed_loop"]
        print(f"closed loop: beam on gap {cl['beam_on_gap_fraction']:.2%} of frames after "
              f"100 ms, max |deviation| {cl['max_abs_deviation_mm']:.4f} mm")
    if result.get("gap_width"):
        print(format_width(result["gap_width"]))  # type: ignore[arg-type]
    if args.plot:
        print(f"plot: {args.plot}")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Propose a new camera's block from a bag of it, or check a config against a bag."""
    import yaml

    from gap_tracking.camera.calibrate import check, propose
    if args.check is not None:
        config = load_config(args.check)
        result = check(args.bag, config, args.frames)
        print(f"{args.bag} with {args.check}: {result.frames} frames, "
              f"{result.valid_fraction:.1%} valid, keyhole at the beam in "
              f"{result.keyhole_fraction:.1%}, ridge SNR median {result.ridge_snr_median:.1f}")
        for reason, n in result.reasons:
            print(f"  {n} frames: {reason}")
        print("fits" if result.fits else f"does not fit (needs {0.9:.0%} valid with a keyhole)")
        return 0 if result.fits else 1
    if args.out is None:
        raise ConfigError("calibrate needs --out CAM.yaml (or --check CAM.yaml)")
    if args.out.exists():
        raise ConfigError(f"{args.out} exists: not overwritten")
    proposal = propose(args.bag, load_config(args.config), args.mm_per_px, args.frames)
    for line in proposal.findings:
        print(f"  {line}")
    for line in proposal.warnings:
        print(f"warning: {line}")
    args.out.write_text("# gap-tracking calibrate " + str(args.bag) + ": the camera block "
                        "found; check it (gap-tracking calibrate BAG --check THIS)\n"
                        + yaml.safe_dump(proposal.overlay(), sort_keys=False))
    print(f"wrote {args.out}")
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    """Annotated frames of a run: a video (or PNG sequence) and a contact sheet."""
    from gap_tracking.view import view_frames, write_sheet, write_video
    config = load_config(args.config)
    image_bag = args.bag or args.run_bag
    if args.out is None and args.sheet is None and args.mcap is None:
        raise GapTrackingError("give --out VIDEO.mp4|FOLDER, --sheet SHEET.png and/or "
                               "--mcap FOXGLOVE.mcap")
    if args.mcap is not None and args.mcap.suffix.lower() != ".mcap":
        raise GapTrackingError(f"--mcap {args.mcap}: a .mcap file")
    for path in (args.out, args.sheet, args.mcap):
        if path is not None and path.exists():
            raise GapTrackingError(f"{path}: already exists")
    if args.sheet is not None and args.sheet.suffix.lower() != ".png":
        raise GapTrackingError(f"--sheet {args.sheet}: a .png file")
    if args.out is not None and args.out.suffix and args.out.suffix.lower() != ".mp4":
        raise GapTrackingError(f"--out {args.out}: a .mp4 file or a folder (PNG sequence)")
    frames, differ = view_frames(args.run_bag, image_bag, config, args.from_, args.to)
    first, last = frames[0].index + 1, frames[-1].index + 1
    if differ:
        print(f"gap-tracking view: warning: {differ} of {len(frames)} frames measure "
              "differently now than in the run (another config?)", file=sys.stderr)
    if args.out is not None:
        n = write_video(frames, config.camera, args.out, args.fps, progress=not args.quiet)
        print(f"view: {n} frames ({first}-{last}) -> {args.out}")
    if args.sheet is not None:
        shown = write_sheet(frames, config.camera, args.sheet,
                            title=f"{args.run_bag.name}: frames {first}-{last}")
        print(f"view: sheet of frames {', '.join(map(str, shown))} -> {args.sheet}")
    if args.mcap is not None:
        from gap_tracking.foxglove_view import write_foxglove_mcap
        n = write_foxglove_mcap(frames, config.camera, args.mcap)
        print(f"view: {n} Foxglove messages (image, annotations, deviation) -> {args.mcap}")
    return 0


def _seam(args: argparse.Namespace):  # -> SeamPath | None
    """The seam path ``--seam-line`` / ``--seam-csv`` give (None: the bag's truth)."""
    from gap_tracking.seam_path import SeamPath
    if args.seam_line is not None and args.seam_csv is not None:
        raise ConfigError("give --seam-line or --seam-csv, not both")
    if args.seam_line is not None:
        return SeamPath.parse_line(args.seam_line, args.weld_speed)
    if args.seam_csv is not None:
        return SeamPath.from_csv(args.seam_csv, args.weld_speed)
    return None


def cmd_train(args: argparse.Namespace) -> int:
    """Train the BP compensator on bags that carry ground truth (or on a known seam)."""
    from gap_tracking.estimation.bp_training import TrainSettings
    from gap_tracking.pipeline import training_rows
    config = load_config(args.config)
    features = args.features.split(",")
    data = training_rows(args.bags, config, features, args.from_, args.to,
                         measurement=args.measurement, seam=_seam(args))
    if not len(data.y_mm):
        raise ConfigError("no frame of the bags has a true deviation: give the seam "
                          "(--seam-line or --seam-csv) for bags without /gap/ground_truth")
    record = {"training_bags": [str(b) for b in args.bags],
              "frames": [args.from_ or 1, args.to or "end"],
              "command": "gap-tracking " + " ".join(sys.argv[1:])}
    comp = data.train(TrainSettings(hidden=args.hidden, seed=args.seed,
                                    max_iter=args.max_iter, mse_goal=args.mse_goal,
                                    weight_decay=args.weight_decay, odd=not args.not_odd,
                                    bound_mm=args.bound_mm), record)
    comp.save(args.out)
    r = comp.record
    print(f"trained {len(features)}-{comp.hidden}-1 on {r['rows_train']} rows "
          f"({r['iterations']} iterations): PF rmse {r['pf_rmse_train_mm']:.4f} -> "
          f"PF+BP {r['pf_bp_rmse_train_mm']:.4f} mm (train); validation "
          f"{r['pf_rmse_validation_mm']:.4f} -> {r['pf_bp_rmse_validation_mm']:.4f} mm; "
          f"innovation gate reference {comp.innovation_reference_mm:.5f} mm -> {args.out}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """The performance suite (``--graph``: the node graph on the wall clock)."""
    from gap_tracking.run_spec import deployment_groups
    if args.soak:
        from gap_tracking.graph_bench import format_soak, run_soak
        deployment = args.deployment or "cell"
        deployment_groups(deployment)  # a bad layout is refused before anything runs
        soak = run_soak(args.soak, deployment, args.realtime, progress=not args.json)
        print(json.dumps(soak) if args.json else format_soak(soak))
        return 0 if "error" not in soak else 1
    if args.graph:
        from gap_tracking.graph_bench import MODES, format_graph_bench, run_graph_bench
        modes = MODES
        if args.deployment:  # one mode only, as launch takes it
            deployment_groups(args.deployment)
            modes = (args.deployment + (" --realtime" if args.realtime else ""),)
        graph = run_graph_bench(loops=args.loops, modes=modes, repeat=args.repeat,
                                progress=not args.json, floor_s=args.floor_s)
        print(json.dumps(graph) if args.json else format_graph_bench(graph))
        return 0
    from gap_tracking.bench import format_bench, run_bench
    report = run_bench(load_config(args.config), quick=args.quick, progress=not args.json)
    print(json.dumps(report) if args.json else format_bench(report))
    return 0


def cmd_regress(args: argparse.Namespace) -> int:
    """Run a regression suite: 0 when every case passes, 1 on any regression."""
    from tqdm import tqdm

    from gap_tracking.regress.report import (format_results, read_baseline, write_json,
                                             write_junit)
    from gap_tracking.regress.runner import default_cache_dir, run_suite, worse_than_baseline
    from gap_tracking.regress.suite import load_suite
    if args.workers < 1:
        raise GapTrackingError(f"--workers must be >= 1, got {args.workers}")
    if not args.tolerance >= 0:
        raise GapTrackingError(f"--tolerance must be >= 0, got {args.tolerance}")
    suite = load_suite(args.suite).only(args.only)
    baseline = read_baseline(args.baseline) if args.baseline else {}
    for out in (args.json, args.junit):
        if out is not None and not out.parent.is_dir():
            raise GapTrackingError(f"{out}: folder {out.parent} does not exist")
    cache = None if args.no_cache else (args.cache or default_cache_dir())
    tqdm.monitor_interval = 0  # no monitor thread: local workers fork from this process
    bar = tqdm(total=len(suite.cases), unit="case", desc="regress", file=sys.stderr,
               disable=args.quiet)
    failed = 0

    def progress(r) -> None:  # type: ignore[no-untyped-def]
        nonlocal failed
        failed += not r.passed
        bar.set_postfix_str(f"{failed} failed")
        bar.update()
    results = run_suite(suite.cases, cache, args.workers, args.scheduler, progress)
    bar.close()
    regressions = {r.name: worse_than_baseline(r, baseline[r.name], args.tolerance)
                   for r in results if r.name in baseline and not r.error}
    print(format_results(results, regressions))
    if args.json:
        write_json(results, regressions, suite.path, args.json)
    if args.junit:
        write_junit(results, regressions, suite.path.stem, args.junit)
    ok = all(r.passed and not regressions.get(r.name) for r in results)
    return 0 if ok else 1


def cmd_launch(args: argparse.Namespace) -> int:
    """Start the node graph."""
    from gap_tracking.launch import launch_main
    return launch_main(args)
