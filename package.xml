<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>exo_pneumatic</name>
  <version>0.1.0</version>
  <description>
    Pneumatic joint drives for an upper-limb rehabilitation exoskeleton: torque and stiffness
    set together through chamber pressures above and below atmosphere (Venev, Chakarov and
    Veneva), per-joint drive nodes, a mode manager (patient in charge / robot in charge), a
    simulated plant, an MCAP recorder and the paper's reproduction.
  </description>
  <maintainer email="exo-pneumatic@example.org">exo_pneumatic developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key resolves with rosdep against ros/rosdistro and rosdep/exo_pneumatic.yaml
       (the keys ending -pip that rosdistro lacks); test/test_dependencies.py checks it. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-zstandard-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- the live view: foxglove-sdk from PyPI (rosdep/exo_pneumatic.yaml), docs/live_view.md -->
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <!-- the Parquet tables of bag export (optional: the CSV tables need nothing) -->
  <exec_depend>python3-pyarrow-pip</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>mcap-ros2-support</test_depend>
  <test_depend>liburdfdom-tools</test_depend>
  <test_depend>python3-websockets</test_depend>
  <test_depend>python3-pandas</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-mypy</test_depend>
  <test_depend>python3-packaging</test_depend>
  <test_depend>python3-setuptools</test_depend>
  <test_depend>python3-colcon-common-extensions</test_depend>
  <test_depend>lifecycle_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
