<!--
  Franka Emika Panda with its parallel gripper, for MuJoCo 2.2.2, built from the
  ManiSkill panda_v2 / panda_v3 (wristcam) URDF numbers (joint origins, limits,
  link masses and inertias, finger boxes). Primitive geoms only: every geom is both
  the collision and the visual shape (no meshes).

  Include it at the top level of a scene after table_scene.xml:
      <include file="panda.xml"/>
  It adds: defaults (classes "panda*"), the arm under <worldbody> with its base
  at (-0.615, 0, 0), the actuators and the contact exclusions.

  Joint / dof order (qpos 0..8, qvel 0..8; free-jointed objects come after):
      panda_joint1..7, panda_finger_joint1 (left, +y), panda_finger_joint2 (right, -y).
  Actuator order: act_joint1..7, act_finger_left, act_finger_right.

  Drive. ManiSkill drives every joint with a PhysX force drive of stiffness 1e3,
  damping 1e2 and force limit 100 on the whole drive force (P + D), solved
  implicitly inside PhysX's position iterations. Here:
    * arm: the drive is computed in code (tasks/src/sim.rs, ArmDrive: the PhysX law,
      with the ShiftSpec's actuator_gain and joint_damping), so the arm joints carry no
      damping and no armature (PhysX sets neither), and the act_joint* actuators are
      plain motors through which the code applies the drive's torque each step;
    * fingers: <position kp="1000"> with forcerange +-100 plus joint damping 100, which
      MuJoCo's Euler integrator treats implicitly. The largest finger error is 0.05 m,
      so |kp e| <= 50 and PhysX's clamp on P + D never engages: the same law. The fingers
      keep a rotor armature of 0.01 (PhysX has none) for numerical margin: without it the
      15 g finger under kp = 1000 is near the explicit stability edge at 200 Hz and the
      pinch fails (measured: PickCube's solver 0.85, the fingers sinking into the cube).
  The gripper uses two independent position actuators that the controller always
  sets to the same target (ManiSkill's mimic controller does the same); ctrlrange
  [-0.01, 0.04] so a "closed" command keeps squeezing below the 0 joint limit.

  Gravity compensation. ManiSkill disables gravity on every robot link; MuJoCo 2.2.2
  has no gravcomp attribute. The `tasks` crate splits every physics step into
  mj_step1 / mj_step2 and in between writes each robot joint's gravity hold torque
  (from its subtree's mass and centre of mass) into qfrc_applied. Gravity only: PhysX
  keeps the Coriolis and centrifugal terms, and so do we; a grasped object's weight is
  not compensated, as in ManiSkill.

  Collision bits: robot geoms contype=2 conaffinity=1, world/objects contype=1
  conaffinity=1. So the robot collides with the table and the objects, and never with
  itself (ManiSkill's Panda has no self-collision that matters for these tasks).
  The base link0 has no collision geom (it sits on the table).

  Friction: fingers 2.0 (ManiSkill's finger material), condim 4 (adds torsional
  friction so a pinched cube does not spin about the finger normal). Everything else
  keeps MuJoCo's default sliding friction overridden to 0.3 by the scene defaults.

  Wrist camera: this file is the panda_wristcam robot (panda_v3): a 0.564 kg
  camera_link on the hand and the camera "hand_camera" looking along the hand +z
  (the approach direction), 128x128, fovy 90 deg. The camera is at the identity pose
  of camera_link; MuJoCo cameras look along their -z with y up, so in the hand frame
  the camera axes are x = hand +y, y = hand +x (xyaxes "0 1 0 1 0 0").
  Mount chain: realsense_joint (0.035, 0, 0.036) rpy (0, -pi/2, pi) then
  camera_link_joint (0, 0.02, 0.0115) gives hand-frame position (0.0465, -0.02, 0.036).
  The plain `panda` robot (panda_v2: PickCube, PushCube) has no camera; `tasks` makes it
  from this file at load (tasks::scene::load) by removing the mount's mass, inertia and
  collision, so one robot file serves both and the camera frame stays for renders.
-->
<mujoco model="panda">
  <default>
    <default class="panda">
      <joint damping="0" armature="0" limited="true"/>
      <!-- MuJoCo's actuator shortcuts share one default, so the arm motors and the finger
           servos each get a class of their own. -->
      <default class="panda_arm_motor">
        <motor ctrllimited="false" forcelimited="false"/>
      </default>
      <default class="panda_finger_joint">
        <joint damping="100" armature="0.01"/>
        <position kp="1000" forcelimited="true" forcerange="-100 100" ctrllimited="true"/>
      </default>
      <default class="panda_col">
        <geom contype="2" conaffinity="1" condim="3" friction="0.3 0.005 0.0001"
              group="1" rgba="0.95 0.95 0.95 1"/>
        <default class="panda_dark">
          <geom rgba="0.25 0.25 0.27 1"/>
        </default>
        <default class="panda_finger">
          <geom condim="4" friction="2.0 0.02 0.0001" rgba="0.3 0.3 0.32 1"/>
        </default>
      </default>
      <default class="panda_visual">
        <geom contype="0" conaffinity="0" group="1" rgba="0.95 0.95 0.95 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="panda_link0" pos="-0.615 0 0" childclass="panda">
      <inertial pos="-0.041018 -0.00014 0.049974" mass="0.629769"
                fullinertia="0.00315 0.00388 0.004285 8.2904e-07 0.00015 8.2299e-06"/>
      <geom class="panda_visual" type="cylinder" pos="-0.035 0 0.07" size="0.075 0.07"/>

      <body name="panda_link1" pos="0 0 0.333">
        <inertial pos="0.003875 0.002081 -0.04762" mass="4.970684"
                  fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <joint name="panda_joint1" axis="0 0 1" range="-2.8973 2.8973"/>
        <geom name="panda_link1_col" class="panda_col" type="capsule" fromto="0 0 -0.19 0 0 -0.02" size="0.06"/>

        <body name="panda_link2" quat="1 -1 0 0">
          <inertial pos="-0.003141 -0.02872 0.003495" mass="0.646926"
                    fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <joint name="panda_joint2" axis="0 0 1" range="-1.7628 1.7628"/>
          <geom name="panda_link2_housing" class="panda_col" type="capsule" fromto="0 0 -0.06 0 0 0.06" size="0.06"/>
          <geom name="panda_link2_col" class="panda_col" type="capsule" fromto="0 0 0 0 -0.2 0" size="0.06"/>

          <body name="panda_link3" pos="0 -0.316 0" quat="1 1 0 0">
            <inertial pos="0.027518 0.039252 -0.066502" mass="3.228604"
                      fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <joint name="panda_joint3" axis="0 0 1" range="-2.8973 2.8973"/>
            <geom name="panda_link3_col" class="panda_col" type="capsule" fromto="0 0 -0.12 0 0 0" size="0.06"/>
            <geom name="panda_link3_knuckle" class="panda_col" type="capsule" fromto="0 0 0 0.0825 0 0" size="0.055"/>

            <body name="panda_link4" pos="0.0825 0 0" quat="1 1 0 0">
              <inertial pos="-0.05317 0.104419 0.027454" mass="3.587895"
                        fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <joint name="panda_joint4" axis="0 0 1" range="-3.0718 -0.0698"/>
              <geom name="panda_link4_housing" class="panda_dark" type="capsule" fromto="0 0 -0.05 0 0 0.05" size="0.055"/>
              <geom name="panda_link4_col" class="panda_col" type="capsule" fromto="0 0 0 -0.0825 0.1 0" size="0.055"/>

              <body name="panda_link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
                <inertial pos="-0.011953 0.041065 -0.038437" mass="1.225946"
                          fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <joint name="panda_joint5" axis="0 0 1" range="-2.8973 2.8973"/>
                <geom name="panda_link5_col" class="panda_col" type="capsule" fromto="0 0 -0.27 0 0 -0.03" size="0.05"/>
                <geom name="panda_link5_housing" class="panda_col" type="capsule" fromto="0 -0.05 0 0 0.05 0" size="0.05"/>

                <body name="panda_link6" quat="1 1 0 0">
                  <inertial pos="0.060149 -0.014117 -0.010517" mass="1.666555"
                            fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <joint name="panda_joint6" axis="0 0 1" range="-0.0175 3.7525"/>
                  <geom name="panda_link6_col" class="panda_col" type="capsule" fromto="0 0 0 0.088 0 0" size="0.045"/>
                  <geom name="panda_link6_housing" class="panda_dark" type="capsule" fromto="0 0 -0.04 0 0 0.02" size="0.045"/>

                  <body name="panda_link7" pos="0.088 0 0" quat="1 1 0 0">
                    <inertial pos="0.010517 -0.004252 0.061597" mass="0.735522"
                              fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <joint name="panda_joint7" axis="0 0 1" range="-2.8973 2.8973"/>
                    <geom name="panda_link7_col" class="panda_dark" type="cylinder" pos="0 0 0.05" size="0.045 0.05"/>

                    <!-- flange (panda_joint8, +0.107 along z) and panda_hand_joint (yaw -pi/4) -->
                    <body name="panda_hand" pos="0 0 0.107" quat="0.9238795325 0 0 -0.3826834324">
                      <inertial pos="-0.01 0 0.03" mass="0.73" diaginertia="0.001 0.0025 0.0017"/>
                      <geom name="panda_hand_col" class="panda_col" type="box" pos="0 0 0.034" size="0.022 0.095 0.024"/>
                      <geom name="panda_hand_flange" class="panda_dark" type="cylinder" pos="0 0 0.005" size="0.04 0.005"/>
                      <!-- ManiSkill's panda_hand_tcp: 0.1034 along the hand z -->
                      <site name="tcp" pos="0 0 0.1034" size="0.005" rgba="1 0.5 0 1" group="4"/>

                      <!-- panda_wristcam (panda_v3): camera_base_link + camera_link -->
                      <body name="camera_link" pos="0.0465 -0.02 0.036">
                        <inertial pos="0 0 -0.011" mass="0.564" diaginertia="0.0005 0.00005 0.0005"/>
                        <!-- 0.02005 x 0.099 x 0.023 box, set 1.1 cm behind the lens so the camera
                             is not inside it -->
                        <geom name="camera_mount" class="panda_dark" type="box" pos="0 0 -0.011" size="0.0115 0.0495 0.010025"/>
                        <camera name="hand_camera" pos="0 0 0" xyaxes="0 1 0 1 0 0" fovy="90"/>
                      </body>

                      <body name="panda_leftfinger" pos="0 0 0.0584">
                        <inertial pos="0 0.01 0.03" mass="0.015" diaginertia="2.375e-06 2.375e-06 7.5e-07"/>
                        <joint name="panda_finger_joint1" class="panda_finger_joint" type="slide" axis="0 1 0" range="0 0.04"/>
                        <geom name="left_mount" class="panda_finger" type="box" pos="0 0.0185 0.011" size="0.011 0.0075 0.01"/>
                        <geom name="left_carriage" class="panda_finger" type="box" pos="0 0.0068 0.0022" size="0.011 0.0044 0.0019"/>
                        <geom name="left_diagonal" class="panda_finger" type="box" pos="0 0.0159 0.02835" euler="0.5236 0 0" size="0.00875 0.0035 0.01175"/>
                        <geom name="left_tip" class="panda_finger" type="box" pos="0 0.00758 0.04525" size="0.00875 0.0076 0.00925"/>
                      </body>
                      <body name="panda_rightfinger" pos="0 0 0.0584">
                        <inertial pos="0 -0.01 0.03" mass="0.015" diaginertia="2.375e-06 2.375e-06 7.5e-07"/>
                        <joint name="panda_finger_joint2" class="panda_finger_joint" type="slide" axis="0 -1 0" range="0 0.04"/>
                        <geom name="right_mount" class="panda_finger" type="box" pos="0 -0.0185 0.011" size="0.011 0.0075 0.01"/>
                        <geom name="right_carriage" class="panda_finger" type="box" pos="0 -0.0068 0.0022" size="0.011 0.0044 0.0019"/>
                        <geom name="right_diagonal" class="panda_finger" type="box" pos="0 -0.0159 0.02835" euler="-0.5236 0 0" size="0.00875 0.0035 0.01175"/>
                        <geom name="right_tip" class="panda_finger" type="box" pos="0 -0.00758 0.04525" size="0.00875 0.0076 0.00925"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="act_joint1" class="panda_arm_motor" joint="panda_joint1"/>
    <motor name="act_joint2" class="panda_arm_motor" joint="panda_joint2"/>
    <motor name="act_joint3" class="panda_arm_motor" joint="panda_joint3"/>
    <motor name="act_joint4" class="panda_arm_motor" joint="panda_joint4"/>
    <motor name="act_joint5" class="panda_arm_motor" joint="panda_joint5"/>
    <motor name="act_joint6" class="panda_arm_motor" joint="panda_joint6"/>
    <motor name="act_joint7" class="panda_arm_motor" joint="panda_joint7"/>
    <position name="act_finger_left" class="panda_finger_joint" joint="panda_finger_joint1" ctrlrange="-0.01 0.04"/>
    <position name="act_finger_right" class="panda_finger_joint" joint="panda_finger_joint2" ctrlrange="-0.01 0.04"/>
  </actuator>
</mujoco>
