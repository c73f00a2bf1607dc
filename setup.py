"""ament_python package set-up: `pip install .` or `colcon build` alike."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "gap_tracking"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={PACKAGE: ["nodes/common/fastdds.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml") + glob("config/*.json"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
    ],
    python_requires=">=3.10",
    install_requires=[
        "setuptools",
        "numpy>=1.24",
        "numba>=0.59",
        "scipy>=1.10",  # numba's np.linalg (the ridge fit's 4x4 solve) calls SciPy's LAPACK
        "opencv-python-headless>=4.8",
        "torch>=2.0",
        "rosbags>=0.10",
        "mcap>=1.1",
        "PyYAML>=6.0",
        "tqdm>=4.60",
        "matplotlib>=3.7",
    ],
    extras_require={"test": ["pytest>=7.4", "pytest-benchmark>=4.0", "pytest-xdist>=3.5",
                             "mcap-ros2-support>=0.5",
                             "flake8>=6.0", "filterpy>=1.4", "distributed>=2024.1",
                             "foxglove-sdk>=0.30", "websockets>=12.0", "protobuf>=4.25"],
                    "cluster": ["distributed>=2024.1"],
                    "live": ["foxglove-sdk>=0.30"]},
    zip_safe=True,
    maintainer="gap_tracking maintainers",
    maintainer_email="maintainers@gap-tracking.invalid",
    description="Online gap tracking for high-power laser butt welding (ROS 2 Jazzy)",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "gap-tracking = gap_tracking.cli:main",
            "camera_replay = gap_tracking.nodes.camera_replay:main",
            "weld_sim = gap_tracking.nodes.weld_sim:main",
            "gap_measurement = gap_tracking.nodes.gap_measurement:main",
            "gap_estimator = gap_tracking.nodes.gap_estimator:main",
            "offset_command = gap_tracking.nodes.offset_command:main",
            "servo_sim = gap_tracking.nodes.servo_sim:main",
            "recorder = gap_tracking.nodes.recorder:main",
            "live_view = gap_tracking.nodes.live_view:main",
            "all_in_one = gap_tracking.nodes.all_in_one:main",
            "tracker = gap_tracking.nodes.tracker:main",
            "debug_image = gap_tracking.nodes.debug_image:main",
        ],
    },
)
