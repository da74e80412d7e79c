<!--
  kangaroo_mjx's own Kangaroo-class biped, written from public figures (see README.md beside
  this file for every figure, its source and how the inertias follow from it).

  Frames: world z up; the robot faces +x in the keyframe, +y is its left.
  Each leg is PAL's serial reduction: hip yaw (z) -> hip pitch (y) -> hip roll (x) ->
  prismatic leg length (along the leg, hip to ankle) -> ankle pitch (y) -> ankle roll (x).
  All actuators are torque/force motors (the whole-body controller outputs torques).

  Collision bits (contype / conaffinity):
    floor               1 / 1
    foot boxes          1 / 0   -> floor only
    torso capsule       1 / 0   -> floor only (fall detection)
    left shank          3 / 4   -> floor and the right leg
    left thigh, foot    2 / 4   -> the right leg only
    right shank         5 / 2   -> floor and the left leg
    right thigh, foot   4 / 2   -> the left leg only
  so a leg never collides with itself or with the torso, and the two legs collide with each
  other (self-collision during cross-over steps).
-->
<mujoco model="kangaroo_mjx">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>

  <!-- 1 ms step, as the paper's 1 kHz control. Newton with few iterations and a dense
       Jacobian is the fast MJX setting; a pyramidal cone keeps the constraint rows linear. -->
  <option timestep="0.001" integrator="Euler" solver="Newton" iterations="4"
          ls_iterations="8" cone="pyramidal" jacobian="dense"/>

  <default>
    <default class="kangaroo">
      <joint armature="0.02" damping="0" frictionloss="0" limited="true"/>
      <!-- inertia carriers: uniform solids that set each link's mass and inertia; no contacts -->
      <default class="inertia">
        <geom contype="0" conaffinity="0" group="1" rgba="0.75 0.45 0.15 1"/>
      </default>
      <!-- colliders carry no mass -->
      <default class="collision">
        <geom density="0" group="3" rgba="0.2 0.6 0.9 0.4" condim="3" friction="1.0 0.005 0.0001"/>
      </default>
      <default class="foot">
        <geom type="box" size="0.105 0.045 0.02" density="0" group="3" contype="1" conaffinity="0"
              condim="3" friction="1.0 0.005 0.0001" rgba="0.1 0.1 0.1 1"/>
      </default>
      <default class="leg_left_col">
        <geom type="capsule" density="0" group="3" contype="2" conaffinity="4" condim="3"
              rgba="0.2 0.6 0.9 0.4"/>
      </default>
      <default class="leg_right_col">
        <geom type="capsule" density="0" group="3" contype="4" conaffinity="2" condim="3"
              rgba="0.9 0.3 0.2 0.4"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0.96" childclass="kangaroo">
      <freejoint name="root"/>
      <site name="imu" pos="0 0 0.05" size="0.01"/>
      <!-- pelvis + torso lumped: 16.8 kg, top of the torso at 1.45 m in the keyframe -->
      <geom name="torso_inertia" class="inertia" type="box" size="0.10 0.15 0.245" pos="0 0 0.245" mass="14.0"/>
      <geom name="pelvis_inertia" class="inertia" type="box" size="0.08 0.12 0.05" pos="0 0 -0.01" mass="2.8"/>
      <geom name="torso_col" class="collision" type="capsule" fromto="0 0 0.06 0 0 0.43" size="0.06"
            contype="1" conaffinity="0"/>

      <!-- ================= left leg ================= -->
      <body name="leg_left_hip_yaw" pos="0 0.08 -0.0585">
        <joint name="leg_left_hip_yaw" type="hinge" axis="0 0 1" range="-0.262 0.698" actuatorfrcrange="-80 80"/>
        <geom class="inertia" type="cylinder" size="0.05 0.05" pos="0 0 -0.04" mass="2.7"/>
        <body name="leg_left_hip_pitch" pos="0 0 -0.1175">
          <joint name="leg_left_hip_pitch" type="hinge" axis="0 1 0" range="-0.742 0.663" actuatorfrcrange="-230 230"/>
          <geom class="inertia" type="sphere" size="0.04" mass="0.4"/>
          <body name="leg_left_hip_roll" pos="0 0 0">
            <joint name="leg_left_hip_roll" type="hinge" axis="1 0 0" range="-0.471 0.471" actuatorfrcrange="-139 139"/>
            <geom class="inertia" type="box" size="0.05 0.06 0.14" pos="0 0.03 -0.12" mass="5.6"/>
            <geom name="leg_left_thigh_col" class="leg_left_col" fromto="0 0.04 -0.06 0 0.0669 -0.30" size="0.055"/>
            <!-- the slide carries the shank along -z; qpos = ref = 0.6 m is the pose written here -->
            <body name="leg_left_shank" pos="0 0.0669 -0.69">
              <joint name="leg_left_length" type="slide" axis="0 0 -1" ref="0.6" range="0.132 0.714" actuatorfrcrange="-1100 1100"/>
              <geom class="inertia" type="cylinder" size="0.03 0.15" pos="0 0 0.25" mass="1.2"/>
              <geom name="leg_left_shank_col" class="leg_left_col" fromto="0 0 0.05 0 0 0.40" size="0.035" contype="3"/>
              <body name="leg_left_ankle_pitch" pos="0 0 0">
                <joint name="leg_left_ankle_pitch" type="hinge" axis="0 1 0" range="-0.742 0.663" actuatorfrcrange="-140 140"/>
                <geom class="inertia" type="sphere" size="0.03" mass="0.2"/>
                <body name="leg_left_foot" pos="0 0 0">
                  <joint name="leg_left_ankle_roll" type="hinge" axis="1 0 0" range="-0.471 0.471" actuatorfrcrange="-82 82"/>
                  <geom class="inertia" type="box" size="0.105 0.045 0.02" pos="0.02 0 -0.074" mass="1.5"/>
                  <geom name="leg_left_foot_col" class="foot" pos="0.02 0 -0.074"/>
                  <geom name="leg_left_foot_cap" class="leg_left_col" fromto="-0.06 0 -0.065 0.10 0 -0.065" size="0.035"/>
                  <site name="leg_left_sole" pos="0.02 0 -0.094" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- ================= right leg (mirror of the left) ================= -->
      <body name="leg_right_hip_yaw" pos="0 -0.08 -0.0585">
        <joint name="leg_right_hip_yaw" type="hinge" axis="0 0 1" range="-0.698 0.262" actuatorfrcrange="-80 80"/>
        <geom class="inertia" type="cylinder" size="0.05 0.05" pos="0 0 -0.04" mass="2.7"/>
        <body name="leg_right_hip_pitch" pos="0 0 -0.1175">
          <joint name="leg_right_hip_pitch" type="hinge" axis="0 1 0" range="-0.742 0.663" actuatorfrcrange="-230 230"/>
          <geom class="inertia" type="sphere" size="0.04" mass="0.4"/>
          <body name="leg_right_hip_roll" pos="0 0 0">
            <joint name="leg_right_hip_roll" type="hinge" axis="1 0 0" range="-0.471 0.471" actuatorfrcrange="-139 139"/>
            <geom class="inertia" type="box" size="0.05 0.06 0.14" pos="0 -0.03 -0.12" mass="5.6"/>
            <geom name="leg_right_thigh_col" class="leg_right_col" fromto="0 -0.04 -0.06 0 -0.0669 -0.30" size="0.055"/>
            <body name="leg_right_shank" pos="0 -0.0669 -0.69">
              <joint name="leg_right_length" type="slide" axis="0 0 -1" ref="0.6" range="0.132 0.714" actuatorfrcrange="-1100 1100"/>
              <geom class="inertia" type="cylinder" size="0.03 0.15" pos="0 0 0.25" mass="1.2"/>
              <geom name="leg_right_shank_col" class="leg_right_col" fromto="0 0 0.05 0 0 0.40" size="0.035" contype="5"/>
              <body name="leg_right_ankle_pitch" pos="0 0 0">
                <joint name="leg_right_ankle_pitch" type="hinge" axis="0 1 0" range="-0.742 0.663" actuatorfrcrange="-140 140"/>
                <geom class="inertia" type="sphere" size="0.03" mass="0.2"/>
                <body name="leg_right_foot" pos="0 0 0">
                  <joint name="leg_right_ankle_roll" type="hinge" axis="1 0 0" range="-0.471 0.471" actuatorfrcrange="-82 82"/>
                  <geom class="inertia" type="box" size="0.105 0.045 0.02" pos="0.02 0 -0.074" mass="1.5"/>
                  <geom name="leg_right_foot_col" class="foot" pos="0.02 0 -0.074"/>
                  <geom name="leg_right_foot_cap" class="leg_right_col" fromto="-0.06 0 -0.065 0.10 0 -0.065" size="0.035"/>
                  <site name="leg_right_sole" pos="0.02 0 -0.094" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="leg_left_hip_yaw" joint="leg_left_hip_yaw" ctrlrange="-80 80"/>
    <motor name="leg_left_hip_pitch" joint="leg_left_hip_pitch" ctrlrange="-230 230"/>
    <motor name="leg_left_hip_roll" joint="leg_left_hip_roll" ctrlrange="-139 139"/>
    <motor name="leg_left_length" joint="leg_left_length" ctrlrange="-1100 1100"/>
    <motor name="leg_left_ankle_pitch" joint="leg_left_ankle_pitch" ctrlrange="-140 140"/>
    <motor name="leg_left_ankle_roll" joint="leg_left_ankle_roll" ctrlrange="-82 82"/>
    <motor name="leg_right_hip_yaw" joint="leg_right_hip_yaw" ctrlrange="-80 80"/>
    <motor name="leg_right_hip_pitch" joint="leg_right_hip_pitch" ctrlrange="-230 230"/>
    <motor name="leg_right_hip_roll" joint="leg_right_hip_roll" ctrlrange="-139 139"/>
    <motor name="leg_right_length" joint="leg_right_length" ctrlrange="-1100 1100"/>
    <motor name="leg_right_ankle_pitch" joint="leg_right_ankle_pitch" ctrlrange="-140 140"/>
    <motor name="leg_right_ankle_roll" joint="leg_right_ankle_roll" ctrlrange="-82 82"/>
  </actuator>

  <keyframe>
    <!-- nominal stance: both feet flat, soles on the floor, leg length 0.6 m -->
    <key name="stance"
         qpos="0 0 0.96 1 0 0 0
               0 0 0 0.6 0 0
               0 0 0 0.6 0 0"/>
  </keyframe>
</mujoco>
