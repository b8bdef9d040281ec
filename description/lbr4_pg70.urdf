<?xml version="1.0"?>
<!--
  KUKA LBR4 + Schunk PG70 + wrist camera, for visualisation (Foxglove 3D panel). See README.md.

  Made from the standard DH model in shared-types/src/kinematics.rs (fri-1x.md §10) and the
  gripper and camera values in config/tidyarm.toml; shared-types/tests/urdf_matches_dh.rs checks
  every frame against Lbr4::joint_frames / fk_flange / fk_tool. Change the numbers there first.

  Link k is the DH frame after joint k (Lbr4::joint_frames()[k]). The DH step of joint k is
  Rz(q_k)·Tz(d_k)·Rx(α_k) (a_k = 0 for every LBR4 joint). Since Tz(d) commutes with Rz,
    Rz(q)·Tz(d)·Rx(α) = Tz(d)·Rx(α) · R(u, q)   with   u = Rx(−α)·z = (0, sin α, cos α),
  so joint k's origin is the constant Tz(d_k)·Rx(α_k) (xyz = 0 0 d_k, rpy = α_k 0 0) and its
  axis is u_k, expressed in link k. (This needs a_k = 0; with a_k ≠ 0 the axis would not pass
  through the child origin.)

  Joint order = FRI order A1, A2, E1, A3, A4, A5, A6. Limits: position Q_MIN/Q_MAX_RAD (±170°,
  ±120°), velocity QD_MAX_RADPS (LBR4+), effort TAU_MAX_NM.

  Visuals are simple primitives (no meshes, no collision or inertial elements): they are for
  looking at, not for planning.
-->
<robot name="tidyarm_lbr4_pg70">

  <material name="kuka_orange"><color rgba="1.0 0.40 0.0 1.0"/></material>
  <material name="joint_grey"><color rgba="0.62 0.62 0.62 1.0"/></material>
  <material name="base_grey"><color rgba="0.30 0.30 0.32 1.0"/></material>
  <material name="pg70_grey"><color rgba="0.55 0.60 0.66 1.0"/></material>
  <material name="finger_black"><color rgba="0.15 0.15 0.15 1.0"/></material>
  <material name="camera_black"><color rgba="0.08 0.08 0.08 1.0"/></material>
  <material name="lens_blue"><color rgba="0.20 0.35 0.80 1.0"/></material>
  <material name="tcp_red"><color rgba="0.90 0.10 0.10 1.0"/></material>

  <!-- ===================== arm ===================== -->

  <!-- Base: z along A1; the housing up to the A1 bearing (0.11 m, fri-1x.md §10). -->
  <link name="base">
    <visual>
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.11"/></geometry>
      <material name="base_grey"/>
    </visual>
  </link>

  <!-- link1: turns with A1; DH frame 1 sits on the A2 axis (0.31 m up), its y is base z. -->
  <link name="link1">
    <visual>
      <origin xyz="0 -0.1 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="kuka_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.065"/></geometry>
      <material name="joint_grey"/>
    </visual>
  </link>

  <!-- link2: turns with A2; the upper arm from A2 to E1 (0.2 m along z2). -->
  <link name="link2">
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="kuka_orange"/>
    </visual>
  </link>

  <!-- link3: turns with E1; DH frame 3 sits on the A3 axis, its −y points back to E1. -->
  <link name="link3">
    <visual>
      <origin xyz="0 0.1 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="kuka_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.065"/></geometry>
      <material name="joint_grey"/>
    </visual>
  </link>

  <!-- link4: turns with A3; the forearm from A3 to A4 (0.2 m along z4). -->
  <link name="link4">
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.2"/></geometry>
      <material name="kuka_orange"/>
    </visual>
  </link>

  <!-- link5: turns with A4; DH frame 5 sits on the A5 axis (wrist centre), its y is link4 z. -->
  <link name="link5">
    <visual>
      <origin xyz="0 -0.095 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.055" length="0.19"/></geometry>
      <material name="kuka_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="joint_grey"/>
    </visual>
  </link>

  <!-- link6: turns with A5; the wrist housing towards the flange. -->
  <link name="link6">
    <visual>
      <origin xyz="0 0 0.029" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.058"/></geometry>
      <material name="kuka_orange"/>
    </visual>
  </link>

  <!-- link7: turns with A6 (same origin as link6 at q6 = 0); the flange disc. -->
  <link name="link7">
    <visual>
      <origin xyz="0 0 0.068" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.02"/></geometry>
      <material name="joint_grey"/>
    </visual>
  </link>

  <joint name="a1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0.31" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.92" effort="176"/>
  </joint>

  <joint name="a2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="1.92" effort="176"/>
  </joint>

  <joint name="e1" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 0.4" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="2.234" effort="100"/>
  </joint>

  <joint name="a3" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="2.234" effort="100"/>
  </joint>

  <joint name="a4" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0 0.39" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="3.56" effort="100"/>
  </joint>

  <joint name="a5" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="3.211" effort="38"/>
  </joint>

  <joint name="a6" type="revolute">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="3.211" effort="38"/>
  </joint>

  <!-- ===================== flange, PG70, tool, camera ===================== -->

  <!-- Flange: FLANGE_OFFSET_M = 0.078 along A6; z out of the flange. Carries the PG70 body:
       0.07 (x) × 0.09 (y, the jaw direction) × 0.095 (z) m, so that the 0.080 m fingers end at
       the TCP 0.175 m out ([cell] T_flange_tool). -->
  <link name="flange">
    <visual>
      <origin xyz="0 0 0.0475" rpy="0 0 0"/>
      <geometry><box size="0.07 0.09 0.095"/></geometry>
      <material name="pg70_grey"/>
    </visual>
  </link>

  <joint name="flange_joint" type="fixed">
    <parent link="link7"/>
    <child link="flange"/>
    <origin xyz="0 0 0.078" rpy="0 0 0"/>
  </joint>

  <!-- Tool (TCP between the jaw tips): [cell] T_flange_tool; z approach, y the closing direction. -->
  <link name="tool">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.004"/></geometry>
      <material name="tcp_red"/>
    </visual>
  </link>

  <joint name="tool_joint" type="fixed">
    <parent link="flange"/>
    <child link="tool"/>
    <origin xyz="0 0 0.175" rpy="0 0 0"/>
  </joint>

  <!-- Fingers, fixed at mid opening (0.0345 m of the 0–0.069 m stroke between the inner faces).
       Frame origin = the finger's inner face at the jaw (0.095 m out of the flange); the finger,
       finger_thickness_m 0.010 (along y) × pad_width_m 0.020 (x) × finger_length_m 0.080 (z),
       extends outwards and down to the TCP plane. finger_left is on tool +y. -->
  <link name="finger_left">
    <visual>
      <origin xyz="0 0.005 0.04" rpy="0 0 0"/>
      <geometry><box size="0.02 0.01 0.08"/></geometry>
      <material name="finger_black"/>
    </visual>
  </link>

  <joint name="finger_left_joint" type="fixed">
    <parent link="flange"/>
    <child link="finger_left"/>
    <origin xyz="0 0.01725 0.095" rpy="0 0 0"/>
  </joint>

  <link name="finger_right">
    <visual>
      <origin xyz="0 -0.005 0.04" rpy="0 0 0"/>
      <geometry><box size="0.02 0.01 0.08"/></geometry>
      <material name="finger_black"/>
    </visual>
  </link>

  <joint name="finger_right_joint" type="fixed">
    <parent link="flange"/>
    <child link="finger_right"/>
    <origin xyz="0 -0.01725 0.095" rpy="0 0 0"/>
  </joint>

  <!-- Wrist camera (Logitech Webcam Pro 9000): [camera] T_flange_camera, OpenCV axes (x right,
       y down, z forward = the optical axis). Housing 0.07 × 0.03 × 0.03 m behind the lens. -->
  <link name="camera">
    <visual>
      <origin xyz="0 0 -0.015" rpy="0 0 0"/>
      <geometry><box size="0.07 0.03 0.03"/></geometry>
      <material name="camera_black"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.003" rpy="0 0 0"/>
      <geometry><cylinder radius="0.009" length="0.006"/></geometry>
      <material name="lens_blue"/>
    </visual>
  </link>

  <joint name="camera_joint" type="fixed">
    <parent link="flange"/>
    <child link="camera"/>
    <origin xyz="-0.075 0 0.1" rpy="0 0 3.141592653589793"/>
  </joint>

</robot>
