<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kuka_cell</name>
  <version>0.3.0</version>
  <description>A ROS 2 robot cell where a learned agent drives a simulated Kuka IIWA: PyBullet simulator, VAE perception and PPO agent nodes.</description>
  <maintainer email="kuka-cell@example.com">kuka_cell developers</maintainer>
  <license>Apache-2.0</license>

  <depend>kuka_cell_msgs</depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- pybullet, torch, stable-baselines3, gymnasium, rosbags and mcap come from PyPI
       (requirements.lock); rosdep has no keys for them. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
