<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hydro_ftc</name>
  <version>0.1.0</version>
  <description>Internal leakage fault detection and fault-tolerant control of a single-rod
    electro-hydraulic actuator (Yao et al. 2014): plant simulator, NRC/FTC controller,
    performance-oriented fault detector and MCAP recorder as ROS 2 nodes.</description>
  <maintainer email="dev@hydro-ftc.invalid">hydro_ftc developers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS 2 packages the nodes import (hydro_ftc/ros/) and the launch file
       (launch/hydro_ftc.launch.py) uses -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <!-- Python libraries of the core, the plots and the bag writer/reader (hydro_ftc/bag/) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- mcap, zstandard, lz4: no rosdep keys for them were found in ros/rosdistro
       rosdep/python.yaml when this was written. python3-zstandard and python3-lz4 are the
       Debian/Ubuntu package names (a key of that name is what rosdep would use);
       python3-mcap-pip follows the rosdep convention for a PyPI-only package (mcap is not
       packaged by Debian/Ubuntu). Until these keys exist, either install them from
       requirements.txt (pip) or run
       rosdep install with its skip-keys option for these three keys. -->
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-lz4</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- Also used by the tests, from PyPI only (requirements-dev.txt), no rosdep keys:
       rosbags (independent bag reader, test/test_bag_*.py) and colcon-core/colcon-ros
       (test/test_colcon.py builds the package). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
