<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gap_tracking</name>
  <version>0.1.0</version>
  <description>
    Online butt-joint gap tracking for high-power laser welding at 1000 frames/s:
    near-infrared keyhole/molten-pool measurement, particle filter with BP-network
    error compensation, offset commands and a servo simulator (Zhang et al. 2018).
  </description>
  <maintainer email="maintainers@gap-tracking.invalid">gap_tracking maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- Python libraries with a rosdep rule for Ubuntu 24.04 (noble), Jazzy's platform.
       numba, torch, rosbags and mcap have none there (rosdistro rosdep/python.yaml:
       python3-numba is bionic/focal only, python3-pytorch-pip is end-of-life, the
       others are absent): setup.py's install_requires brings them, e.g.
       `pip install -r requirements-dev.txt` in the workspace. So does scipy: numba's
       np.linalg, in the measurement's kernels, calls SciPy's LAPACK, and without it
       a process that measures aborts at its first ridge fit, the warm-up at its start
       ("Specified LAPACK function could not be found"). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-benchmark</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-pytest-xdist</test_depend>
  <test_depend>mcap-ros2-support</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
