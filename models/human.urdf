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
<robot name="human">
  <link name="world"/>
  <link name="root_tx_link"/>
  <link name="root_ty_link"/>
  <link name="root_tz_link"/>
  <link name="root_yaw_link"/>
  <link name="root_pitch_link"/>
  <link name="root_roll_link"/>
  <link name="pelvis"/>
  <link name="spine_base"/>
  <link name="spine_flex_link"/>
  <link name="spine_lat_link"/>
  <link name="torso"/>
  <link name="thorax"/>
  <link name="l_clavicle"/>
  <link name="l_shoulder"/>
  <link name="l_shoulder_flex_link"/>
  <link name="l_shoulder_abd_link"/>
  <link name="l_upper_arm"/>
  <link name="l_elbow"/>
  <link name="l_forearm"/>
  <link name="l_wrist"/>
  <link name="l_hand"/>
  <link name="l_hand_tip"/>
  <link name="r_clavicle"/>
  <link name="r_shoulder"/>
  <link name="r_shoulder_flex_link"/>
  <link name="r_shoulder_abd_link"/>
  <link name="r_upper_arm"/>
  <link name="r_elbow"/>
  <link name="r_forearm"/>
  <link name="r_wrist"/>
  <link name="r_hand"/>
  <link name="r_hand_tip"/>
  <link name="neck_flex_link"/>
  <link name="neck_lat_link"/>
  <link name="neck"/>
  <link name="head_base"/>
  <link name="head_top"/>
  <link name="l_hip_width_link"/>
  <link name="l_hip"/>
  <link name="l_hip_flex_link"/>
  <link name="l_hip_abd_link"/>
  <link name="l_thigh"/>
  <link name="l_knee"/>
  <link name="l_shin"/>
  <link name="l_ankle"/>
  <link name="l_foot"/>
  <link name="l_toe"/>
  <link name="r_hip_width_link"/>
  <link name="r_hip"/>
  <link name="r_hip_flex_link"/>
  <link name="r_hip_abd_link"/>
  <link name="r_thigh"/>
  <link name="r_knee"/>
  <link name="r_shin"/>
  <link name="r_ankle"/>
  <link name="r_foot"/>
  <link name="r_toe"/>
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
    <child link="pelvis"/>
    <origin xyz="0 0 0" rpy="3.141592654 0 0"/>
  </joint>
  <!-- lumbar spine joint 10 cm above the hip-centre level -->
  <joint name="spine_base" type="fixed">
    <parent link="pelvis"/>
    <child link="spine_base"/>
    <origin xyz="0 0.1 0" rpy="0 0 0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): thoracolumbar extension 25 / flexion 80 -->
  <joint name="spine_flex" type="revolute">
    <parent link="spine_base"/>
    <child link="spine_flex_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.436332313" upper="1.396263402" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): thoracolumbar lateral flexion 35 -->
  <joint name="spine_lat" type="revolute">
    <parent link="spine_flex_link"/>
    <child link="spine_lat_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.6108652382" upper="0.6108652382" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): thoracolumbar rotation 45 -->
  <joint name="spine_rot" type="revolute">
    <parent link="spine_lat_link"/>
    <child link="torso"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.7853981634" upper="0.7853981634" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: spine joint to base of neck (thorax) -->
  <joint name="spine_length" type="prismatic">
    <parent link="torso"/>
    <child link="thorax"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.22" upper="0.58" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: half biacromial breadth (0.259 H / 2 ≈ 0.23, minus joint offset) -->
  <joint name="l_clavicle_width" type="prismatic">
    <parent link="thorax"/>
    <child link="l_clavicle"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.099" upper="0.261" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: shoulder joint below the base of the neck -->
  <joint name="l_clavicle_drop" type="prismatic">
    <parent link="l_clavicle"/>
    <child link="l_shoulder"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.022" upper="0.058" effort="0" velocity="0"/>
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
    <child link="l_forearm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0" upper="2.617993878" effort="0" velocity="0"/>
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
    <child link="l_hand"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-1.221730476" upper="1.396263402" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: 0.108 H -->
  <joint name="l_hand_length" type="prismatic">
    <parent link="l_hand"/>
    <child link="l_hand_tip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.10395" upper="0.27405" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: half biacromial breadth (0.259 H / 2 ≈ 0.23, minus joint offset) -->
  <joint name="r_clavicle_width" type="prismatic">
    <parent link="thorax"/>
    <child link="r_clavicle"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0.099" upper="0.261" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: shoulder joint below the base of the neck -->
  <joint name="r_clavicle_drop" type="prismatic">
    <parent link="r_clavicle"/>
    <child link="r_shoulder"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.022" upper="0.058" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): extension 60 / flexion 180 -->
  <joint name="r_shoulder_flex" type="revolute">
    <parent link="r_shoulder"/>
    <child link="r_shoulder_flex_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-1.047197551" upper="3.141592654" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): abduction 180; adduction widened to 45 for cross-body reach (horizontal adduction 135) -->
  <joint name="r_shoulder_abd" type="revolute">
    <parent link="r_shoulder_flex_link"/>
    <child link="r_shoulder_abd_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.7853981634" upper="3.141592654" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): internal rotation 70 / external rotation 90 -->
  <joint name="r_shoulder_rot" type="revolute">
    <parent link="r_shoulder_abd_link"/>
    <child link="r_upper_arm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.221730476" upper="1.570796327" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: 0.186 H -->
  <joint name="r_upper_arm_length" type="prismatic">
    <parent link="r_upper_arm"/>
    <child link="r_elbow"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.179025" upper="0.471975" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): elbow flexion 150 -->
  <joint name="r_elbow_flex" type="revolute">
    <parent link="r_elbow"/>
    <child link="r_forearm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0" upper="2.617993878" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: 0.146 H -->
  <joint name="r_forearm_length" type="prismatic">
    <parent link="r_forearm"/>
    <child link="r_wrist"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.140525" upper="0.370475" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): wrist extension 70 / flexion 80 -->
  <joint name="r_wrist_flex" type="revolute">
    <parent link="r_wrist"/>
    <child link="r_hand"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-1.221730476" upper="1.396263402" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: 0.108 H -->
  <joint name="r_hand_length" type="prismatic">
    <parent link="r_hand"/>
    <child link="r_hand_tip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.10395" upper="0.27405" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): cervical extension 45 / flexion 45 -->
  <joint name="neck_flex" type="revolute">
    <parent link="thorax"/>
    <child link="neck_flex_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.7853981634" upper="0.7853981634" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): cervical lateral flexion 45 -->
  <joint name="neck_lat" type="revolute">
    <parent link="neck_flex_link"/>
    <child link="neck_lat_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.7853981634" upper="0.7853981634" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): cervical rotation 60 -->
  <joint name="neck_rot" type="revolute">
    <parent link="neck_lat_link"/>
    <child link="neck"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.047197551" upper="1.047197551" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: base of neck to head base -->
  <joint name="neck_length" type="prismatic">
    <parent link="neck"/>
    <child link="head_base"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.055" upper="0.145" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: head base to skull tip (0.130 H) -->
  <joint name="head_height" type="prismatic">
    <parent link="head_base"/>
    <child link="head_top"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.121" upper="0.319" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: half distance between hip joint centres (0.191 H / 2 ≈ 0.17 breadth) -->
  <joint name="l_hip_width" type="prismatic">
    <parent link="pelvis"/>
    <child link="l_hip_width_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0495" upper="0.1305" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: hip joint centre below the pelvis origin -->
  <joint name="l_hip_drop" type="prismatic">
    <parent link="l_hip_width_link"/>
    <child link="l_hip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.1" upper="0.1" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): hip extension 30 / flexion 120 -->
  <joint name="l_hip_flex" type="revolute">
    <parent link="l_hip"/>
    <child link="l_hip_flex_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-0.5235987756" upper="2.094395102" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): hip adduction 30 / abduction 45 -->
  <joint name="l_hip_abd" type="revolute">
    <parent link="l_hip_flex_link"/>
    <child link="l_hip_abd_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.5235987756" upper="0.7853981634" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): hip internal rotation 45 / external rotation 45 -->
  <joint name="l_hip_rot" type="revolute">
    <parent link="l_hip_abd_link"/>
    <child link="l_thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.7853981634" upper="0.7853981634" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: 0.245 H -->
  <joint name="l_thigh_length" type="prismatic">
    <parent link="l_thigh"/>
    <child link="l_knee"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.2358125" upper="0.6216875" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): knee flexion 135 -->
  <joint name="l_knee_flex" type="revolute">
    <parent link="l_knee"/>
    <child link="l_shin"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="2.35619449" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: 0.246 H (knee to ankle) -->
  <joint name="l_shin_length" type="prismatic">
    <parent link="l_shin"/>
    <child link="l_ankle"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.236775" upper="0.624225" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): plantarflexion 50 / dorsiflexion 20 -->
  <joint name="l_ankle_flex" type="revolute">
    <parent link="l_ankle"/>
    <child link="l_foot"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-0.872664626" upper="0.3490658504" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: 0.152 H (heel to toe; ankle to toe here) -->
  <joint name="l_foot_length" type="prismatic">
    <parent link="l_foot"/>
    <child link="l_toe"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.1463" upper="0.3857" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: half distance between hip joint centres (0.191 H / 2 ≈ 0.17 breadth) -->
  <joint name="r_hip_width" type="prismatic">
    <parent link="pelvis"/>
    <child link="r_hip_width_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0.0495" upper="0.1305" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: hip joint centre below the pelvis origin -->
  <joint name="r_hip_drop" type="prismatic">
    <parent link="r_hip_width_link"/>
    <child link="r_hip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.1" upper="0.1" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): hip extension 30 / flexion 120 -->
  <joint name="r_hip_flex" type="revolute">
    <parent link="r_hip"/>
    <child link="r_hip_flex_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-0.5235987756" upper="2.094395102" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): hip adduction 30 / abduction 45 -->
  <joint name="r_hip_abd" type="revolute">
    <parent link="r_hip_flex_link"/>
    <child link="r_hip_abd_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.5235987756" upper="0.7853981634" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): hip internal rotation 45 / external rotation 45 -->
  <joint name="r_hip_rot" type="revolute">
    <parent link="r_hip_abd_link"/>
    <child link="r_thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.7853981634" upper="0.7853981634" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: 0.245 H -->
  <joint name="r_thigh_length" type="prismatic">
    <parent link="r_thigh"/>
    <child link="r_knee"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.2358125" upper="0.6216875" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): knee flexion 135 -->
  <joint name="r_knee_flex" type="revolute">
    <parent link="r_knee"/>
    <child link="r_shin"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="2.35619449" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: 0.246 H (knee to ankle) -->
  <joint name="r_shin_length" type="prismatic">
    <parent link="r_shin"/>
    <child link="r_ankle"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.236775" upper="0.624225" effort="0" velocity="0"/>
  </joint>
  <!-- AAOS (Norkin & White App. A): plantarflexion 50 / dorsiflexion 20 -->
  <joint name="r_ankle_flex" type="revolute">
    <parent link="r_ankle"/>
    <child link="r_foot"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-0.872664626" upper="0.3490658504" effort="0" velocity="0"/>
  </joint>
  <!-- internal proportion x_i: 0.152 H (heel to toe; ankle to toe here) -->
  <joint name="r_foot_length" type="prismatic">
    <parent link="r_foot"/>
    <child link="r_toe"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.1463" upper="0.3857" effort="0" velocity="0"/>
  </joint>
</robot>
