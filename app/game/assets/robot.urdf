<?xml version="1.0"?>
<!-- navcoach robot: a TurtleBot3 Waffle Pi-like differential drive.
     Footprint 0.281 x 0.306 m, wheel radius 0.033 m, wheel separation 0.287 m (public spec).
     The base frame sits on the wheel axle (0.033 m above the ground). The wheels collide as
     spheres of the wheel radius: on flat ground they roll exactly like the real cylinders but
     give one contact point each instead of several, which keeps a physics step cheap.
     Two frictionless casters (front, back) carry the body; the body box stays clear of the
     ground, and the laser (0.17 m) passes above it. The visuals only draw it. RobotConfig.wheel_radius and
     wheel_separation must match this file; the simulator checks it on load. -->
<robot name="navcoach_waffle">
  <link name="base_link">
    <contact>
      <lateral_friction value="0.0"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.0"/>
    </contact>
    <inertial>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <mass value="1.8"/>
      <inertia ixx="0.0162" ixy="0" ixz="0" iyy="0.0140" iyz="0" izz="0.0259"/>
    </inertial>
    <!-- The look of a TurtleBot3 (visual only; physics uses the collision box below):
         three plates on a core, a laser puck on top at the laser's height (0.17 m above
         the ground) and a marker at the front. -->
    <visual>
      <origin xyz="0 0 -0.009" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1405" length="0.008"/></geometry>
      <material name="plate"><color rgba="0.22 0.23 0.26 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1405" length="0.008"/></geometry>
      <material name="plate"><color rgba="0.22 0.23 0.26 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1405" length="0.008"/></geometry>
      <material name="plate"><color rgba="0.22 0.23 0.26 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><cylinder radius="0.11" length="0.11"/></geometry>
      <material name="core"><color rgba="0.12 0.45 0.35 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0.124" rpy="0 0 0"/>
      <geometry><cylinder radius="0.036" length="0.04"/></geometry>
      <material name="laser"><color rgba="0.08 0.08 0.09 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.115 0 0.107" rpy="0 0 0"/>
      <geometry><box size="0.04 0.09 0.008"/></geometry>
      <material name="front"><color rgba="0.98 0.62 0.1 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><box size="0.281 0.306 0.12"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.11 0 -0.018" rpy="0 0 0"/>
      <geometry><sphere radius="0.015"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.11 0 -0.018" rpy="0 0 0"/>
      <geometry><sphere radius="0.015"/></geometry>
    </collision>
  </link>

  <link name="wheel_left">
    <contact>
      <lateral_friction value="1.0"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.0"/>
    </contact>
    <inertial>
      <mass value="0.1"/>
      <inertia ixx="3.0e-5" ixy="0" ixz="0" iyy="5.4e-5" iyz="0" izz="3.0e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.033" length="0.018"/></geometry>
      <material name="tyre"><color rgba="0.05 0.05 0.05 1"/></material>
    </visual>
    <collision>
      <geometry><sphere radius="0.033"/></geometry>
    </collision>
  </link>
  <joint name="wheel_left_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_left"/>
    <origin xyz="0 0.1435 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="wheel_right">
    <contact>
      <lateral_friction value="1.0"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.0"/>
    </contact>
    <inertial>
      <mass value="0.1"/>
      <inertia ixx="3.0e-5" ixy="0" ixz="0" iyy="5.4e-5" iyz="0" izz="3.0e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.033" length="0.018"/></geometry>
      <material name="tyre"><color rgba="0.05 0.05 0.05 1"/></material>
    </visual>
    <collision>
      <geometry><sphere radius="0.033"/></geometry>
    </collision>
  </link>
  <joint name="wheel_right_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_right"/>
    <origin xyz="0 -0.1435 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
</robot>
