<!-- A camera 1 m above the floor looking straight down at a 10 cm box whose top is at
     z = 0.2, so the depth and geom under known pixels are known exactly: the image centre
     sees the box top at 0.8 m, a corner sees the floor at 1.0 m along the optical axis. -->
<mujoco model="depth_probe">
  <visual>
    <global offwidth="256" offheight="256"/>
    <map znear="0.01" zfar="10"/>
  </visual>
  <statistic extent="1" center="0 0 0"/>
  <worldbody>
    <light directional="true" pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.5 0.5 0.5 1"/>
    <geom name="box" type="box" pos="0 0 0.1" size="0.05 0.05 0.1" rgba="1 0 0 1"/>
    <geom name="marker" type="sphere" pos="0.3 0.3 0.05" size="0.03" group="5" rgba="0 1 0 1"/>
    <camera name="top" pos="0 0 1" xyaxes="1 0 0 0 1 0" fovy="60"/>
  </worldbody>
</mujoco>
