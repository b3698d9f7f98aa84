<?xml version="1.0"?>
<!--
Write the URDF and shape files under models/ from the specification below.

    python scripts/make_models.py [- -out models]

The committed files are this script's output; ``tests/test_models.py`` checks that they match.

Frames. Body frame (every link at zero angles): x = subject's left, y = up, z = forward.
World frame: a level OpenCV-like frame, y down (gravity), x and z horizontal. The root is
3 prismatic joints (world x, y, z) and 3 revolute joints, yaw about the world vertical y first,
then pitch (x) and roll (z), so that the Euler singularity (pitch = ±90°) is a body lying down,
not a body turning. A fixed rotation of π about x follows, so that all-zero root angles give an
upright body facing −z, i.e. facing a camera at the world origin that looks along +z.

Mirroring. A left-side revolute axis is the right-side axis a mapped by −M a, M = diag(−1, 1, 1)
(a prismatic one by M a), so that equal values on both sides give mirror-image poses and left
and right joints share their limits.

Joint limits (degrees) are the American Academy of Orthopaedic Surgeons' normal ranges of
motion, as tabulated in C. C. Norkin and D. J. White, *Measurement of Joint Motion: A Guide to
Goniometry*, 4th ed., F. A. Davis, 2009, Appendix A (AAOS, *Joint Motion: Method of Measuring
and Recording*, 1965). Where a 3-DOF Euler chain needs more than a single-plane range (shoulder
adduction across the body) the widening is noted beside the value.

Default proportions (metres) follow D. A. Winter, *Biomechanics and Motor Control of Human
Movement*, 4th ed., Wiley, 2009, Table 4.1 (segment lengths as fractions of stature H, after
Drillis & Contini), for H = 1.75 m; prior intervals are ±25 % (hard bounds ±45 %): the motion-capture subjects
retargeted to this skeleton come out at 0.77–1.2 of these defaults (clavicles, upper arms, neck).
-->
<robot name="arm_left">
  <link name="world"/>
  <link name="root_tx_link"/>
  <link name="root_ty_link"/>
  <link name="root_tz_link"/>
  <link name="root_yaw_link"/>
  <link name="root_pitch_link"/>
  <link name="root_roll_link"/>
  <link name="l_shoulder"/>
  <link name="l_shoulder_flex_link"/>
  <link name="l_shoulder_abd_link"/>
  <link name="l_upper_arm"/>
  <link name="l_elbow"/>
  <link name="l_elbow_link"/>
  <link name="l_forearm"/>
  <link name="l_wrist"/>
  <link name="l_wrist_flex_link"/>
  <link name="l_hand"/>
  <link name="l_hand_tip"/>
  <joint name="root_tx" type="prismatic">
    <parent link="world"/>
    <child link="root_tx_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-50" upper="50" effort="0" velocity="0"/>
  </joint>
  <joint name="root_ty" type="prismatic">
    <parent link="root_tx_link"/>
    <child link="root_ty_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-50" upper="50" effort="0" velocity="0"/>
  </joint>
  <joint name="root_tz" type="prismatic">
    <parent link="root_ty_link"/>
    <child link="root_tz_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-50" upper="50" effort="0" velocity="0"/>
  </joint>
  <!-- root: yaw about the world vertical (y down), wide to allow turning -->
  <joint name="root_yaw" type="revolute">
    <parent link="root_tz_link"/>
    <child link="root_yaw_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-12.56637061" upper="12.56637061" effort="0" velocity="0"/>
  </joint>
  <joint name="root_pitch" type="revolute">
    <parent link="root_yaw_link"/>
    <child link="root_pitch_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.45" upper="1.45" effort="0" velocity="0"/>
  </joint>
  <joint name="root_roll" type="revolute">
    <parent link="root_pitch_link"/>
    <child link="root_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.45" upper="1.45" effort="0" velocity="0"/>
  </joint>
  <!-- body frame (x left, y up, z forward) into the world (y down) -->
  <joint name="root_align" type="fixed">
    <parent link="root_roll_link"/>
    <child link="l_shoulder"/>
    <origin xyz="0 0 0" rpy="3.141592654 0 0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): extension 60 / flexion 180 -->
  <joint name="l_shoulder_flex" type="revolute">
    <parent link="l_shoulder"/>
    <child link="l_shoulder_flex_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-1.047197551" upper="3.141592654" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): abduction 180; adduction widened to 45 for cross-body reach (horizontal adduction 135) -->
  <joint name="l_shoulder_abd" type="revolute">
    <parent link="l_shoulder_flex_link"/>
    <child link="l_shoulder_abd_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.7853981634" upper="3.141592654" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): internal rotation 70 / external rotation 90 -->
  <joint name="l_shoulder_rot" type="revolute">
    <parent link="l_shoulder_abd_link"/>
    <child link="l_upper_arm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.221730476" upper="1.570796327" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: 0.186 H -->
  <joint name="l_upper_arm_length" type="prismatic">
    <parent link="l_upper_arm"/>
    <child link="l_elbow"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.179025" upper="0.471975" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): elbow flexion 150 -->
  <joint name="l_elbow_flex" type="revolute">
    <parent link="l_elbow"/>
    <child link="l_elbow_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0" upper="2.617993878" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): pronation 80 / supination 80 -->
  <joint name="l_forearm_rot" type="revolute">
    <parent link="l_elbow_link"/>
    <child link="l_forearm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.396263402" upper="1.396263402" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: 0.146 H -->
  <joint name="l_forearm_length" type="prismatic">
    <parent link="l_forearm"/>
    <child link="l_wrist"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.140525" upper="0.370475" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): wrist extension 70 / flexion 80 -->
  <joint name="l_wrist_flex" type="revolute">
    <parent link="l_wrist"/>
    <child link="l_wrist_flex_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-1.221730476" upper="1.396263402" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): radial deviation 20 / ulnar deviation 30 -->
  <joint name="l_wrist_dev" type="revolute">
    <parent link="l_wrist_flex_link"/>
    <child link="l_hand"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.3490658504" upper="0.5235987756" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: 0.108 H -->
  <joint name="l_hand_length" type="prismatic">
    <parent link="l_hand"/>
    <child link="l_hand_tip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.10395" upper="0.27405" effort="0" velocity="0"/>
  </joint>
</robot>
