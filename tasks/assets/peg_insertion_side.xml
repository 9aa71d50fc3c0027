<!--
  PegInsertionSide-v1 (ManiSkill3) on MuJoCo 2.2.2: pick up the peg and insert its orange
  head sideways into the hole of the box.

  Sizes change every episode (ManiSkill rebuilds this scene on every reset): the task
  rewrites the peg's and the slabs' geom sizes and positions, their bounding radii and the
  peg's mass and inertia on the simulation's own model copy (`PegInsertionSide::configure`).
  The sizes below are placeholders of the right shape (L = 0.1, r = 0.02, hole centre 0).

  Peg: a dynamic box with half sizes (L, r, r), density 1000. It collides as one box
  ("peg", geom group 3, not drawn); it is drawn as two half-length boxes of no mass, the
  +x half "peg_head" (#EC7357) and the -x half "peg_tail" (#EDF6F9).

  The peg's contacts are softer than the scene's: solref 0.02 on the peg, which MuJoCo
  mixes with the fingers' and the table's 0.01 to 0.015 s. At the scene's 0.01 (the
  stiffest the 5 ms step allows) a grip on a body this heavy (0.15-0.63 kg; the cubes
  weigh 0.064 kg) chatters: the fingers' summed position swings between 18 and 42 mm from
  one control step to the next, and the peg turns in the grip under its own weight (held
  6 cm off its centre), 17 degrees by the time it reaches the box. At 0.015 the grip is
  steady (the fingers within 0.1 mm, the peg's pitch under 0.3 degrees over the whole
  transport). Measured on seed 1 with
  `PEG_VERBOSE=1 PEG_EVERY=1 cargo run --release -p tasks --example peg_plan -- pd_joint_pos 1 1`;
  a cube of this mass in PickCube chatters the same way, so it is the mass, not the peg's
  shape. Mixed time constants of 0.01 / 0.015 / 0.02 s give the solver 82 / 100 / 81
  successes on seeds 0-99 (joint8; 0.02 is solmix 1000 on the peg); 0.015 is kept.

  Box with hole: ManiSkill's kinematic actor, here a mocap body (the task moves it with
  mocap_pos / mocap_quat; mocap bodies collide with the peg and the robot, not with the
  table). The body's frame is the *hole* frame: box pose o (0, c_y, c_z), x the hole axis.
  The box is a cube of half extent L around (0, -c_y, -c_z) in that frame, with a square
  hole of half-width r + 0.003 along x, built from four slabs (#FFD289): top and bottom span
  the whole width, the two side slabs fill between them beside the hole.

  qpos layout: 0..8 robot, 9..15 peg (xyz + wxyz). The robot is panda_wristcam
  (rest joint 7 = -pi/4, keyframe "rest").
-->
<mujoco model="PegInsertionSide-v1">
  <include file="table_scene.xml"/>
  <include file="panda.xml"/>

  <worldbody>
    <body name="peg" pos="0 -0.15 0.02">
      <freejoint name="peg_joint"/>
      <geom name="peg" type="box" size="0.1 0.02 0.02" group="3" rgba="0.93 0.45 0.34 1"
            contype="1" conaffinity="1" density="1000" solref="0.02 1"/>
      <geom name="peg_head" type="box" pos="0.05 0 0" size="0.05 0.02 0.02"
            rgba="0.925 0.451 0.341 1" group="2" contype="0" conaffinity="0" density="0"/>
      <geom name="peg_tail" type="box" pos="-0.05 0 0" size="0.05 0.02 0.02"
            rgba="0.929 0.965 0.976 1" group="2" contype="0" conaffinity="0" density="0"/>
    </body>
    <body name="box_with_hole" mocap="true" pos="0 0.3 0.1" quat="0.7071068 0 0 0.7071068">
      <geom name="box_top" type="box" pos="0 0 0.0615" size="0.1 0.1 0.0385"
            rgba="1 0.824 0.537 1" group="2" contype="1" conaffinity="1"/>
      <geom name="box_bottom" type="box" pos="0 0 -0.0615" size="0.1 0.1 0.0385"
            rgba="1 0.824 0.537 1" group="2" contype="1" conaffinity="1"/>
      <geom name="box_left" type="box" pos="0 0.0615 0" size="0.1 0.0385 0.023"
            rgba="1 0.824 0.537 1" group="2" contype="1" conaffinity="1"/>
      <geom name="box_right" type="box" pos="0 -0.0615 0" size="0.1 0.0385 0.023"
            rgba="1 0.824 0.537 1" group="2" contype="1" conaffinity="1"/>
      <site name="hole" size="0.005" rgba="0 1 0 1" group="4"/>
    </body>
  </worldbody>

  <keyframe>
    <key name="rest" qpos="0 0.3926990817 0 -1.9634954085 0 2.3561944902 -0.7853981634 0.04 0.04
                           0 -0.15 0.02 1 0 0 0"
         mpos="0 0.3 0.1" mquat="0.7071068 0 0 0.7071068"/>
  </keyframe>
</mujoco>
