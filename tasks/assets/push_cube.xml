<!--
  PushCube-v1 (ManiSkill3) on MuJoCo 2.2.2: push the blue cube into the red/white target.
  Cube: half size 0.02 m, density 1000 (0.064 kg), free joint, colour (12, 42, 160)/255.
  Goal region: a mocap body "goal_region" (moved by the task) with 5 concentric
  visual-only discs of radius 0.10 .. 0.02, alternating red (194, 19, 22)/255 and white,
  its base at z = 1e-3. ManiSkill makes them 1e-5 thick, each inner one 1e-5 higher; here
  each disc is 2e-5 thick and the steps are 1e-4, which is the same to the physics (no
  collision) and avoids depth-buffer fighting in renders. The region is NOT hidden: it
  is in group 2 and shows in the sensor cameras, as in ManiSkill.
  Site "goal" marks the goal centre on the table.
  Default robot in ManiSkill is panda: rest joint 7 = +pi/4 (keyframe "rest").
  qpos layout: 0..8 robot, 9..15 cube.
-->
<mujoco model="PushCube-v1">
  <include file="table_scene.xml"/>
  <include file="panda.xml"/>

  <default>
    <default class="target_ring">
      <geom type="cylinder" contype="0" conaffinity="0" group="2"/>
    </default>
  </default>

  <worldbody>
    <body name="cube" pos="0 0 0.02">
      <freejoint name="cube_joint"/>
      <geom name="cube" type="box" size="0.02 0.02 0.02" rgba="0.0470588 0.1647059 0.627451 1"
            group="2" contype="1" conaffinity="1" density="1000"/>
    </body>
    <body name="goal_region" mocap="true" pos="0.2 0 0.001">
      <geom name="goal_ring0" class="target_ring" size="0.10 0.00001" pos="0 0 0.00001" rgba="0.7607843 0.0745098 0.0862745 1"/>
      <geom name="goal_ring1" class="target_ring" size="0.08 0.00001" pos="0 0 0.00011" rgba="1 1 1 1"/>
      <geom name="goal_ring2" class="target_ring" size="0.06 0.00001" pos="0 0 0.00021" rgba="0.7607843 0.0745098 0.0862745 1"/>
      <geom name="goal_ring3" class="target_ring" size="0.04 0.00001" pos="0 0 0.00031" rgba="1 1 1 1"/>
      <geom name="goal_ring4" class="target_ring" size="0.02 0.00001" pos="0 0 0.00041" rgba="0.7607843 0.0745098 0.0862745 1"/>
      <site name="goal" size="0.005" rgba="1 0 0 1" group="4"/>
    </body>
  </worldbody>

  <keyframe>
    <key name="rest" qpos="0 0.3926990817 0 -1.9634954085 0 2.3561944902 0.7853981634 0.04 0.04
                           0 0 0.02 1 0 0 0"/>
  </keyframe>
</mujoco>
