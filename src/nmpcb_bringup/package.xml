<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>nmpcb_bringup</name>
  <version>0.1.0</version>
  <description>The nmpcb command, the launcher and graph table, launch files and configs</description>
  <maintainer email="nmpcb@example.com">nmpcb developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>nmpcb_common</exec_depend>
  <exec_depend>nmpcb_perception</exec_depend>
  <exec_depend>nmpcb_planner</exec_depend>
  <exec_depend>nmpcb_controller</exec_depend>
  <exec_depend>nmpcb_bag</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- foxglove-sdk (live_view's WebSocket server) comes from pip: requirements.txt -->
  <!-- nmpcb_sim (sim.launch.py, nmpcb demo) and nmpcb_evaluation (nmpcb bench, dataset) are
       used when installed; the robot needs neither. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
