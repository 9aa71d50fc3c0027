<!-- Two 4 cm cubes on a table plane, seen by ManiSkill's base camera (eye (0.3, 0, 0.6) to
     (-0.1, 0, 0.1), fovy 90 deg, the StackCube scene's `base_camera`), so that vision's tests
     and benchmarks see cubes (and a goal-marker sphere) the size the tasks' images show them (about 30 pixels at
     128 x 128) without depending on `tasks`. The cubes have free joints; tests pose them. -->
<mujoco model="cube_scene">
  <visual>
    <global offwidth="256" offheight="256"/>
    <map znear="0.01" zfar="100"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0 0 0" specular="0 0 0"/>
  </visual>
  <statistic extent="1" center="0 0 0.2"/>
  <worldbody>
    <light directional="true" pos="0 0 2" dir="0 0 -1" diffuse="0.5 0.5 0.5"/>
    <geom name="table" type="plane" size="1 1 0.5" rgba="0.82 0.72 0.58 1"/>
    <body name="cubeA" pos="0 -0.05 0.02">
      <freejoint/>
      <geom name="cubeA" type="box" size="0.02 0.02 0.02" rgba="1 0 0 1"/>
    </body>
    <body name="cubeB" pos="0 0.05 0.02">
      <freejoint/>
      <geom name="cubeB" type="box" size="0.02 0.02 0.02" rgba="0 1 0 1"/>
    </body>
    <!-- A 2.5 cm sphere (PickCube's goal marker), out of view until a test moves it. -->
    <body name="ball" mocap="true" pos="5 5 5">
      <geom name="ball" type="sphere" size="0.025" rgba="0 1 0 1" contype="0" conaffinity="0"/>
    </body>
    <camera name="base_camera" pos="0.3 0 0.6" fovy="90" xyaxes="0 1 0 -0.780869 0 0.624695"/>
  </worldbody>
</mujoco>
