<?xml version="1.0"?>
<!--
  VISHARD7 7-DOF haptic interface, kinematic model of vishard7_qp (see SPEC.md section 1).
  Base frame {N}: origin on the floor on the axis of the linear column, z up,
  x towards the operator.
  Lengths [m]: l2 = 0.35 (assumed), l3 = 0.35 (assumed), l4h = 0.33 (paper), l4v = 0.15 (assumed);
  q1 origin at 0.60 m above the floor (assumed). Limits and speeds are assumed values.
  Link 1, the column of the linear axis, is a fixed box 0.08 x 0.08 m in section and
  1.2 m high on the column axis, standing on the floor (z in [0, 1.2] m).
  Frames used by vishard7_qp: "handle" (where the wrist axes meet), "link4_start"
  (on the axis of q4) and "link4_end" (the end of link 4, at the handle).
-->
<robot name="vishard7">
  <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>
  <material name="blue"><color rgba="0.2 0.35 0.8 1"/></material>
  <material name="orange"><color rgba="0.95 0.55 0.1 1"/></material>

  <link name="base_link">
    <inertial><origin xyz="0 0 0.6"/><mass value="20"/><inertia ixx="2.4" ixy="0" ixz="0" iyy="2.4" iyz="0" izz="0.02"/></inertial>
    <!-- link 1: the column of the linear axis -->
    <visual><origin xyz="0 0 0.6"/><geometry><box size="0.08 0.08 1.2"/></geometry><material name="grey"/></visual>
    <collision name="column"><origin xyz="0 0 0.6"/><geometry><box size="0.08 0.08 1.2"/></geometry></collision>
  </link>

  <!-- q1: vertical linear axis -->
  <joint name="q1" type="prismatic">
    <parent link="base_link"/><child link="carriage"/>
    <origin xyz="0 0 0.60"/><axis xyz="0 0 1"/>
    <limit lower="-0.25" upper="0.25" velocity="0.5" effort="200"/>
  </joint>
  <link name="carriage">
    <inertial><mass value="2"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><box size="0.12 0.12 0.10"/></geometry><material name="grey"/></visual>
  </link>

  <!-- q2: first joint of the planar 3R arm, on the column axis -->
  <joint name="q2" type="revolute">
    <parent link="carriage"/><child link="link2"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" velocity="3" effort="50"/>
  </joint>
  <link name="link2">
    <inertial><origin xyz="0.175 0 0"/><mass value="1"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><origin xyz="0.175 0 0"/><geometry><box size="0.35 0.05 0.04"/></geometry><material name="blue"/></visual>
    <collision><origin xyz="0.175 0 0"/><geometry><box size="0.35 0.05 0.04"/></geometry></collision>
  </link>

  <joint name="q3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0.35 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" velocity="3" effort="50"/>
  </joint>
  <link name="link3">
    <inertial><origin xyz="0.175 0 0"/><mass value="1"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><origin xyz="0.175 0 0"/><geometry><box size="0.35 0.05 0.04"/></geometry><material name="blue"/></visual>
    <collision><origin xyz="0.175 0 0"/><geometry><box size="0.35 0.05 0.04"/></geometry></collision>
  </link>

  <joint name="q4" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="0.35 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" velocity="3" effort="50"/>
  </joint>
  <!-- link 4: horizontal part of length l4h, then down by l4v to the wrist -->
  <link name="link4">
    <inertial><origin xyz="0.165 0 0"/><mass value="0.8"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.008" iyz="0" izz="0.008"/></inertial>
    <visual><origin xyz="0.165 0 0"/><geometry><box size="0.33 0.04 0.03"/></geometry><material name="orange"/></visual>
    <visual><origin xyz="0.33 0 -0.075"/><geometry><cylinder radius="0.015" length="0.15"/></geometry><material name="orange"/></visual>
    <collision name="link4_horizontal"><origin xyz="0.165 0 0"/><geometry><box size="0.33 0.04 0.03"/></geometry></collision>
    <collision name="link4_vertical"><origin xyz="0.33 0 -0.075"/><geometry><cylinder radius="0.015" length="0.15"/></geometry></collision>
  </link>
  <joint name="link4_start_joint" type="fixed">
    <parent link="link4"/><child link="link4_start"/><origin xyz="0 0 0"/>
  </joint>
  <link name="link4_start"/>
  <joint name="link4_end_joint" type="fixed">
    <parent link="link4"/><child link="link4_end"/><origin xyz="0.33 0 -0.15"/>
  </joint>
  <link name="link4_end"/>

  <!-- gimbal wrist: q5 (x), q6 (z), q7 (x), axes meeting at the handle -->
  <joint name="q5" type="revolute">
    <parent link="link4"/><child link="link5"/>
    <origin xyz="0.33 0 -0.15"/><axis xyz="1 0 0"/>
    <limit lower="-1.5" upper="1.5" velocity="6" effort="5"/>
  </joint>
  <link name="link5">
    <inertial><mass value="0.2"/><inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/></inertial>
    <visual><origin rpy="0 1.5708 0"/><geometry><cylinder radius="0.02" length="0.06"/></geometry><material name="grey"/></visual>
  </link>
  <joint name="q6" type="revolute">
    <parent link="link5"/><child link="link6"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-0.3" upper="3.44" velocity="6" effort="5"/>
  </joint>
  <link name="link6">
    <inertial><mass value="0.2"/><inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/></inertial>
    <visual><geometry><cylinder radius="0.02" length="0.06"/></geometry><material name="grey"/></visual>
  </link>
  <joint name="q7" type="revolute">
    <parent link="link6"/><child link="link7"/>
    <origin xyz="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-3.1" upper="3.1" velocity="6" effort="5"/>
  </joint>
  <link name="link7">
    <inertial><mass value="0.1"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <visual><origin rpy="0 1.5708 0"/><geometry><cylinder radius="0.015" length="0.10"/></geometry><material name="blue"/></visual>
    <collision name="handle_grip"><origin rpy="0 1.5708 0"/><geometry><cylinder radius="0.015" length="0.10"/></geometry></collision>
  </link>
  <joint name="handle_joint" type="fixed">
    <parent link="link7"/><child link="handle"/><origin xyz="0 0 0"/>
  </joint>
  <link name="handle"/>
</robot>
