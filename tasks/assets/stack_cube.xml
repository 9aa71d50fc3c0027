<!--
  StackCube-v1 (ManiSkill3) on MuJoCo 2.2.2: stack the red cube A on the green cube B.
  Cubes: half size 0.02 m, density 1000 (0.064 kg), free joints, both dynamic.
  The poses below are placeholders; the task samples them on every reset.
  Default robot in ManiSkill is panda_wristcam: rest joint 7 = -pi/4 (keyframe "rest").
  qpos layout: 0..8 robot, 9..15 cubeA (xyz + wxyz), 16..22 cubeB.
-->
<mujoco model="StackCube-v1">
  <include file="table_scene.xml"/>
  <include file="panda.xml"/>

  <worldbody>
    <body name="cubeA" pos="0 -0.05 0.02">
      <freejoint name="cubeA_joint"/>
      <geom name="cubeA" type="box" size="0.02 0.02 0.02" rgba="1 0 0 1" group="2"
            contype="1" conaffinity="1" density="1000"/>
    </body>
    <body name="cubeB" pos="0 0.05 0.02">
      <freejoint name="cubeB_joint"/>
      <geom name="cubeB" type="box" size="0.02 0.02 0.02" rgba="0 1 0 1" group="2"
            contype="1" conaffinity="1" density="1000"/>
    </body>
  </worldbody>

  <keyframe>
    <key name="rest" qpos="0 0.3926990817 0 -1.9634954085 0 2.3561944902 -0.7853981634 0.04 0.04
                           0 -0.05 0.02 1 0 0 0
                           0 0.05 0.02 1 0 0 0"/>
  </keyframe>
</mujoco>
