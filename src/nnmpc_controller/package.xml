<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>nnmpc_controller</name>
  <version>0.1.0</version>
  <description>Neural-ODE MPC and baseline controllers for the quadrotor, MCAP recorder and the nnmpc launcher.</description>
  <maintainer email="maintainers@nnmpc.invalid">nnmpc maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>quad_common</exec_depend>
  <!-- the simulator and trajectories only for the tools (nnmpc fly, collect, bench, experiments), not the node -->
  <exec_depend>quad_sim</exec_depend>
  <exec_depend>traj_gen</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
