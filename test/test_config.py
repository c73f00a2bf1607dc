"""The one config: defaults, validation, overlay."""

from dataclasses import fields
from pathlib import Path

import pytest
import yaml

from gap_tracking.config import (SECTIONS, CameraGeometry, Config, RendererParams,
                                 default_config_path, load_config)
from gap_tracking.errors import ConfigError


def test_yaml_and_dataclass_defaults_agree() -> None:
    """The YAML shipped in config/ and the declared defaults must not drift apart."""
    loaded = load_config()
    for f in fields(Config):
        if f.name == "source":
            continue
        assert getattr(loaded, f.name) == f.default_factory(), f.name  # type: ignore[misc]


def test_yaml_uses_ros_parameter_layout() -> None:
    """Every node's section under a key that matches the node in any namespace."""
    doc = yaml.safe_load(default_config_path().read_text())
    for node, _prefix in SECTIONS.values():
        key = node if node == "/**" else f"/**{node}"
        assert "ros__parameters" in doc[key]


def test_the_shipped_node_keys_reach_a_node_in_a_namespace_as_ros2_run_starts_it(
        tmp_path: Path) -> None:
    """rcl itself (``--ros-args -r __ns:=/cell1 --params-file``, as after ``ros2 run``)
    gives a node in /cell1 the shipped file's values: its own section's and the camera's;
    the config reads ``/**/gap_estimator`` and ``/gap_estimator`` as one node."""
    import rclpy
    from rclpy.context import Context
    overlay = tmp_path / "overlay.yaml"
    overlay.write_text("/**/gap_estimator:\n  ros__parameters:\n    filter:\n"
                       "      n_particles: 64\n/gap_estimator:\n  ros__parameters:\n"
                       "    filter:\n      jump_prob: 0.004\n")
    context = Context()
    rclpy.init(args=["--ros-args", "-r", "__ns:=/cell1", "--params-file",
                     str(default_config_path()), "--params-file", str(overlay)],
               context=context)
    try:
        node = rclpy.create_node("gap_estimator", context=context,
                                 automatically_declare_parameters_from_overrides=True)
        assert node.get_fully_qualified_name() == "/cell1/gap_estimator"
        assert node.get_parameter("filter.n_particles").value == 64
        assert node.get_parameter("filter.algorithm").value == "rao_blackwell"
        assert node.get_parameter("camera.width_px").value == 320
        assert not node.has_parameter("command.watchdog_s")  # another node's section
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    cfg = load_config(overlay)
    assert (cfg.filter.n_particles, cfg.filter.jump_prob) == (64, 0.004)


def test_geometry_is_the_papers() -> None:
    cam = load_config().camera
    assert cam.mm_per_px == pytest.approx(0.0088)
    assert cam.p1_row_px == 245
    assert cam.p1_row_px > cam.beam_row_px  # P1 row lies ahead of the keyhole
    assert cam.col_to_deviation_mm(cam.beam_col_px + 100) == pytest.approx(0.88)
    assert cam.deviation_to_col(0.088) == pytest.approx(cam.beam_col_px + 10)


@pytest.mark.parametrize("kwargs, word", [
    ({"mm_per_px": float("nan")}, "finite"),
    ({"mm_per_px": -1.0}, "below"),
    ({"p1_ahead_px": 100}, "ahead"),
    ({"p1_ahead_px": 170, "advance": "left"}, "outside the frame"),
    ({"advance": "sideways"}, "advance"),
    ({"channel": "infrared"}, "channel"),
    ({"beam_col_px": 400}, "outside"),
])
def test_bad_geometry_is_refused_with_its_name(kwargs: dict, word: str) -> None:
    with pytest.raises(ConfigError, match=word) as err:
        CameraGeometry(**kwargs)
    assert next(iter(kwargs)) in str(err.value)


def test_renderer_range_check() -> None:
    with pytest.raises(ConfigError, match="keyhole_fluct"):
        RendererParams(keyhole_fluct=2.0)


def test_overlay_changes_only_what_it_names(tmp_path: Path) -> None:
    user = tmp_path / "user.yaml"
    user.write_text("/**:\n  ros__parameters:\n    camera:\n      p1_ahead_px: 40\n")
    cfg = load_config(user)
    assert cfg.camera.p1_row_px == 240
    assert cfg.camera.mm_per_px == pytest.approx(0.0088)


@pytest.mark.slow
def test_overlays_apply_in_turn_and_the_cli_takes_several(tmp_path: Path) -> None:
    """A camera block, then an estimator overlay: both apply, the later wins where both
    set a value; ``--config A --config B`` is the same (offline runs with both)."""
    from conftest import run_cli
    cam, est = tmp_path / "cam.yaml", tmp_path / "est.yaml"
    cam.write_text("/**:\n  ros__parameters:\n    camera:\n      p1_ahead_px: 40\n"
                   "/gap_estimator:\n  ros__parameters:\n    filter:\n"
                   "      meas_std_mm: 0.02\n")
    est.write_text("/gap_estimator:\n  ros__parameters:\n    filter:\n"
                   "      meas_std_mm: 0.04\n      find_vibration: false\n")
    cfg = load_config([cam, est])
    assert cfg.camera.p1_ahead_px == 40 and cfg.filter.meas_std_mm == 0.04
    assert not cfg.filter.find_vibration and cfg.source == str(est)
    assert load_config([est, cam]).filter.meas_std_mm == 0.02
    bag = tmp_path / "bag"
    run_cli("synth", "--scenario", "step", "--out", bag, check=True)
    proc = run_cli("offline", bag, "--out", tmp_path / "run", "--quiet", "--config", cam,
                   "--config", est)
    assert proc.returncode == 0, proc.stderr


def test_the_old_p1_row_is_refused_with_its_successor(tmp_path: Path) -> None:
    user = tmp_path / "user.yaml"
    user.write_text("/**:\n  ros__parameters:\n    camera:\n      p1_row_px: 240\n")
    with pytest.raises(ConfigError, match="p1_ahead_px"):
        load_config(user)


@pytest.mark.parametrize("text, word", [
    ("/**:\n  ros__parameters:\n    camera:\n      bogus: 1\n", "unknown"),
    ("/**:\n  ros__parameters:\n    camera:\n      width_px: wide\n", "must be int"),
    ("/**:\n  nothing: 1\n", "ros__parameters"),
    ("{{{", "not valid YAML"),
    ("/gap_estimator:\n  ros__parameters:\n    filter:\n      algorithm: kalman\n",
     "FilterParams.algorithm must be one of rao_blackwell, bootstrap, got 'kalman'"),
    ("/gap_estimator:\n  ros__parameters:\n    filter:\n      resampling: best\n",
     "FilterParams.resampling must be one of"),
])
def test_bad_overlay_is_refused(tmp_path: Path, text: str, word: str) -> None:
    user = tmp_path / "user.yaml"
    user.write_text(text)
    with pytest.raises(ConfigError, match=word):
        load_config(user)


@pytest.mark.parametrize("text, word", [
    # Every node reads /**, but the cores take filter.* from the estimator's key only.
    ("/**:\n  ros__parameters:\n    filter:\n      find_vibration: false\n",
     r"filter.find_vibration under /\*\* is not read there: filter.\* belongs under "
     r"/\*\*/gap_estimator"),
    # ... and the camera from /** only: one node's camera would disagree with the others.
    ("/**/gap_measurement:\n  ros__parameters:\n    camera:\n      beam_row_px: 100\n",
     r"camera.beam_row_px under /\*\*/gap_measurement is not read there"),
    ("/offset_command:\n  ros__parameters:\n    servo:\n      travel_mm: 2.0\n",
     r"servo.\* belongs under /\*\*/servo_sim"),
    # The renderer is the weld simulation's: a bag's replay renders nothing.
    ("/camera_replay:\n  ros__parameters:\n    renderer:\n      pool_peak: 0.6\n",
     r"renderer.\* belongs under /\*\*/weld_sim"),
])
def test_a_section_under_a_node_that_does_not_read_it_is_refused(
        tmp_path: Path, text: str, word: str) -> None:
    """A user's overlay that would be silently ignored (or taken one way by the nodes and
    another by the ROS-free cores) names where the parameter belongs."""
    user = tmp_path / "user.yaml"
    user.write_text(text)
    with pytest.raises(ConfigError, match=word):
        load_config(user)


def test_node_parameters_and_other_nodes_keys_are_not_judged(tmp_path: Path) -> None:
    user = tmp_path / "user.yaml"
    user.write_text("/**/gap_estimator:\n  ros__parameters:\n    head_wait_s: 0.008\n"
                    "    qos_overrides:\n      /gap/measurement:\n        subscription:\n"
                    "          depth: 10\n/**/live_view:\n  ros__parameters:\n"
                    "    measurement:\n      allow_p2_only: true\n")
    load_config(user)
    for shipped in sorted((Path(__file__).parent.parent / "config").glob("*.yaml")):
        load_config(shipped)


def test_missing_config_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.yaml")
