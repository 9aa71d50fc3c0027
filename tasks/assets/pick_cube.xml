<!--
  PickCube-v1 (ManiSkill3) on MuJoCo 2.2.2: pick the red cube up and hold it at the goal.
  Cube: half size 0.02 m, density 1000 (0.064 kg), free joint.
  Goal: a mocap body "goal" (the task moves it with mocap_pos) carrying a visual-only
  green sphere of radius goal_thresh = 0.025 in geom group 5, which the sensor cameras
  do not render (ManiSkill's _hidden_objects); enable group 5 in the render options
  to show it (human render, or a task option that makes the goal visible).
  Default robot in ManiSkill is panda: rest joint 7 = +pi/4 (keyframe "rest").
  qpos layout: 0..8 robot, 9..15 cube.
-->
<mujoco model="PickCube-v1">
  <include file="table_scene.xml"/>
  <include file="panda.xml"/>

  <worldbody>
    <body name="cube" pos="0 0 0.02">
      <freejoint name="cube_joint"/>
      <geom name="cube" type="box" size="0.02 0.02 0.02" rgba="1 0 0 1" group="2"
            contype="1" conaffinity="1" density="1000"/>
    </body>
    <body name="goal" mocap="true" pos="0 0 0.2">
      <geom name="goal" type="sphere" size="0.025" rgba="0 1 0 1" group="5"
            contype="0" conaffinity="0"/>
      <site name="goal" size="0.005" rgba="0 1 0 1" group="4"/>
    </body>
  </worldbody>

  <keyframe>
    <key name="rest" qpos="0 0.3926990817 0 -1.9634954085 0 2.3561944902 0.7853981634 0.04 0.04
                           0 0 0.02 1 0 0 0"/>
  </keyframe>
</mujoco>
