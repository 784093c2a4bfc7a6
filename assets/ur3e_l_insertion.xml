<mujoco model="ur3e_l_insertion">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="pyramidal" solver="Newton"
          iterations="4" ls_iterations="6" gravity="0 0 -9.81">
    <flag eulerdamp="disable"/>
  </option>
  <size memory="2M"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <default>
    <geom contype="0" conaffinity="0"/>
    <default class="arm_visual"><geom rgba="0.6 0.65 0.7 1" group="1"/></default>
    <default class="part"><geom group="2"/></default>
    <default class="fixture"><geom group="2"/></default>
  </default>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <geom name="table" type="plane" pos="0 0 0" size="1 1 0.01" rgba="0.9 0.9 0.9 1"/>
    <camera name="side" pos="-0.3 -0.481 0.23" xyaxes="1 0 0 0 0 1"/>
    <body name="shoulder_link" pos="0 0 0" quat="1 0 0 0" gravcomp="1">
  <inertial pos="0 0 0.075925" mass="1.98" diaginertia="0.00580939 0.00580939 0.00580939"/>
  <joint name="shoulder_pan" axis="0 0 1" range="-6.28318531 6.28318531" armature="0.2" damping="1.0"/>
  <geom class="arm_visual" type="capsule" fromto="0 0 -0.03 0 0 0.03" size="0.045"/>
  <geom class="arm_visual" type="capsule" fromto="0 0 0 0 0 0.15185" size="0.036"/>
<body name="upper_arm_link" pos="0 0 0.15185" quat="0.707106781187 0.707106781187 0 0" gravcomp="1">
  <inertial pos="-0.121775 0 0" mass="3.4445" diaginertia="0.0205139 0.0205139 0.0205139"/>
  <joint name="shoulder_lift" axis="0 0 1" range="-6.28318531 6.28318531" armature="0.2" damping="1.0"/>
  <geom class="arm_visual" type="capsule" fromto="0 0 -0.03 0 0 0.03" size="0.045"/>
  <geom class="arm_visual" type="capsule" fromto="0 0 0 -0.24355 0 0" size="0.036"/>
<body name="forearm_link" pos="-0.24355 0 0" quat="1 0 0 0" gravcomp="1">
  <inertial pos="-0.1066 0 0" mass="1.437" diaginertia="0.00648066 0.00648066 0.00648066"/>
  <joint name="elbow" axis="0 0 1" range="-3.14159265 3.14159265" armature="0.1" damping="0.5"/>
  <geom class="arm_visual" type="capsule" fromto="0 0 -0.03 0 0 0.03" size="0.038"/>
  <geom class="arm_visual" type="capsule" fromto="0 0 0 -0.2132 0 0" size="0.0304"/>
<body name="wrist_1_link" pos="-0.2132 0 0" quat="1 0 0 0" gravcomp="1">
  <inertial pos="0 0 0.065525" mass="0.871" diaginertia="0.00169251 0.00169251 0.00169251"/>
  <joint name="wrist_1" axis="0 0 1" range="-6.28318531 6.28318531" armature="0.02" damping="0.1"/>
  <geom class="arm_visual" type="capsule" fromto="0 0 -0.03 0 0 0.03" size="0.032"/>
  <geom class="arm_visual" type="capsule" fromto="0 0 0 0 0 0.13105" size="0.0256"/>
<body name="wrist_2_link" pos="0 0 0.13105" quat="0.707106781187 0.707106781187 0 0" gravcomp="1">
  <inertial pos="0 0 0.042675" mass="0.805" diaginertia="0.000900837 0.000900837 0.000900837"/>
  <joint name="wrist_2" axis="0 0 1" range="-6.28318531 6.28318531" armature="0.02" damping="0.1"/>
  <geom class="arm_visual" type="capsule" fromto="0 0 -0.03 0 0 0.03" size="0.032"/>
  <geom class="arm_visual" type="capsule" fromto="0 0 0 0 0 0.08535" size="0.0256"/>
<body name="wrist_3_link" pos="0 0 0.08535" quat="0.707106781187 -0.707106781187 0 0" gravcomp="1">
  <inertial pos="0 0 0.04605" mass="0.261" diaginertia="0.000318124 0.000318124 0.000318124"/>
  <joint name="wrist_3" axis="0 0 1" range="-6.28318531 6.28318531" armature="0.02" damping="0.1"/>
  <geom class="arm_visual" type="capsule" fromto="0 0 -0.03 0 0 0.03" size="0.032"/>
  <geom class="arm_visual" type="capsule" fromto="0 0 0 0 0 0.0921" size="0.0256"/>
<body name="tool" pos="0 0 0.0921" quat="1 0 0 0" gravcomp="1">
<site name="flange" size="0.004" rgba="1 0 0 1"/>
<site name="part_nominal" pos="0 0 0.065" quat="0 0.70710678118 0.70710678118 0" size="0.002"/>
<body name="part" pos="0 0 0.065" quat="0 0.70710678118 0.70710678118 0">
  <inertial pos="0.01 0 0.03" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
  <site name="part" size="0.003" rgba="0 1 0 1"/>
  <geom name="part_leg" class="part" type="box" pos="0 0 0.03" size="0.005 0.01 0.03" rgba="0.85 0.55 0.15 1"/>
  <geom name="part_foot" class="part" type="box" pos="0.015 0 0.004" size="0.01 0.01 0.004" rgba="0.85 0.55 0.15 1"/>
</body>
</body>
</body>
</body>
</body>
</body>
</body>
</body>

    <body name="fixture" pos="-0.3 -0.13105 0.2">
  <site name="task" size="0.003" rgba="0 0 1 1"/>
  <geom name="fix_floor" class="fixture" type="plane" size="0.06 0.06 0.01" rgba="0.5 0.5 0.55 1"/>
  <geom name="fix_ridge" class="fixture" type="box" pos="-0.013 0 0.001" size="0.0075 0.0185 0.001" rgba="0.3 0.45 0.7 1"/>
  <geom name="fix_lip" class="fixture" type="box" pos="0.0225 0 0.014" size="0.003 0.0105 0.005" rgba="0.3 0.45 0.7 1"/>
  <geom name="fix_end" class="fixture" type="box" pos="0.0295 0 0.0095" size="0.004 0.0185 0.0095" rgba="0.3 0.45 0.7 1"/>
  <geom name="fix_side_pos" class="fixture" type="box" pos="0.0205 0.0145 0.0095" size="0.005 0.004 0.0095" rgba="0.3 0.45 0.7 1"/>
  <geom name="fix_side_neg" class="fixture" type="box" pos="0.0205 -0.0145 0.0095" size="0.005 0.004 0.0095" rgba="0.3 0.45 0.7 1"/>
</body>
  </worldbody>
  <contact>
<pair geom1="part_foot" geom2="fix_floor" condim="3" friction="0.3 0.3 0.005 0.0001 0.0001"/>
<pair geom1="part_foot" geom2="fix_ridge" condim="3" friction="0.3 0.3 0.005 0.0001 0.0001"/>
<pair geom1="part_foot" geom2="fix_lip" condim="3" friction="0.3 0.3 0.005 0.0001 0.0001"/>
<pair geom1="part_foot" geom2="fix_end" condim="3" friction="0.3 0.3 0.005 0.0001 0.0001"/>
<pair geom1="part_foot" geom2="fix_side_pos" condim="3" friction="0.3 0.3 0.005 0.0001 0.0001"/>
<pair geom1="part_foot" geom2="fix_side_neg" condim="3" friction="0.3 0.3 0.005 0.0001 0.0001"/>
<pair geom1="part_leg" geom2="fix_floor" condim="3" friction="0.3 0.3 0.005 0.0001 0.0001"/>
<pair geom1="part_leg" geom2="fix_ridge" condim="3" friction="0.3 0.3 0.005 0.0001 0.0001"/>
<pair geom1="part_leg" geom2="fix_lip" condim="3" friction="0.3 0.3 0.005 0.0001 0.0001"/>
  </contact>
  <actuator>
<position name="servo_shoulder_pan" joint="shoulder_pan" kp="2000.0" kv="80.0" ctrlrange="-6.28318531 6.28318531" forcerange="-56.0 56.0"/>
<position name="servo_shoulder_lift" joint="shoulder_lift" kp="2000.0" kv="80.0" ctrlrange="-6.28318531 6.28318531" forcerange="-56.0 56.0"/>
<position name="servo_elbow" joint="elbow" kp="1500.0" kv="50.0" ctrlrange="-3.14159265 3.14159265" forcerange="-28.0 28.0"/>
<position name="servo_wrist_1" joint="wrist_1" kp="500.0" kv="10.0" ctrlrange="-6.28318531 6.28318531" forcerange="-12.0 12.0"/>
<position name="servo_wrist_2" joint="wrist_2" kp="500.0" kv="10.0" ctrlrange="-6.28318531 6.28318531" forcerange="-12.0 12.0"/>
<position name="servo_wrist_3" joint="wrist_3" kp="300.0" kv="6.0" ctrlrange="-6.28318531 6.28318531" forcerange="-12.0 12.0"/>
  </actuator>
  <sensor>
    <force name="ft_force" site="flange"/>
    <torque name="ft_torque" site="flange"/>
  </sensor>
</mujoco>
