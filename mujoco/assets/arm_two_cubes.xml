<!-- A test and benchmark scene of the size of a Panda with two cubes: a 7-joint arm, two
     slide fingers, two free 4 cm cubes on a table, and a 128x128 camera. It has no keyframe, so that `mujoco-testspeed` and
     our step loop start from the same state (qpos0, zero controls). It is deliberately
     not the task's Panda (that lives in `tasks`), so that the safe layer's tests do not
     depend on the task crate. -->
<mujoco model="arm_two_cubes">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicit" cone="elliptic" impratio="10"/>
  <size nconmax="100" njmax="500"/>
  <visual>
    <global offwidth="512" offheight="512"/>
    <quality offsamples="0"/>
  </visual>
  <default>
    <joint damping="2" armature="0.1"/>
    <geom contype="1" conaffinity="1" friction="1 0.005 0.0001"/>
    <position kp="200" forcerange="-80 80"/>
  </default>
  <worldbody>
    <light directional="true" pos="0 0 3" dir="0 0 -1"/>
    <geom name="table" type="plane" size="1 1 0.05" rgba="0.8 0.8 0.8 1"/>
    <camera name="base_camera" pos="0.3 0 0.6" xyaxes="0 1 0 -0.781 0 0.625" fovy="90"/>
    <body name="link0" pos="-0.615 0 0">
      <geom type="cylinder" size="0.06 0.05" pos="0 0 0.05" rgba="0.9 0.9 0.9 1"/>
      <body name="link1" pos="0 0 0.333">
        <joint name="j1" axis="0 0 1" range="-2.9 2.9"/>
        <geom type="capsule" fromto="0 0 -0.2 0 0 0" size="0.05" mass="3"/>
        <body name="link2">
          <joint name="j2" axis="0 1 0" range="-1.76 1.76"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.1" size="0.05" mass="3"/>
          <body name="link3" pos="0 0 0.316">
            <joint name="j3" axis="0 0 1" range="-2.9 2.9"/>
            <geom type="capsule" fromto="0 0 -0.2 0 0 0" size="0.045" mass="2.5"/>
            <body name="link4" pos="0.0825 0 0">
              <joint name="j4" axis="0 -1 0" range="-3.07 -0.07"/>
              <geom type="capsule" fromto="0 0 0 -0.0825 0 0.1" size="0.045" mass="2.5"/>
              <body name="link5" pos="-0.0825 0 0.384">
                <joint name="j5" axis="0 0 1" range="-2.9 2.9"/>
                <geom type="capsule" fromto="0 0 -0.25 0 0 0" size="0.04" mass="2"/>
                <body name="link6">
                  <joint name="j6" axis="0 -1 0" range="-0.02 3.75"/>
                  <geom type="capsule" fromto="0 0 0 0.088 0 0" size="0.04" mass="1.5"/>
                  <body name="link7" pos="0.088 0 0" euler="3.14159 0 0">
                    <joint name="j7" axis="0 0 1" range="-2.9 2.9"/>
                    <geom type="cylinder" size="0.04 0.05" pos="0 0 0.05" mass="0.7"/>
                    <body name="hand" pos="0 0 0.107">
                      <geom type="box" size="0.02 0.1 0.03" pos="0 0 0.03" mass="0.7"/>
                      <site name="tcp" pos="0 0 0.1034"/>
                      <body name="left_finger" pos="0 0 0.0584">
                        <joint name="finger1" type="slide" axis="0 1 0" range="0 0.04"/>
                        <geom name="left_pad" type="box" size="0.01 0.005 0.025" pos="0 0.005 0.025" mass="0.02"/>
                      </body>
                      <body name="right_finger" pos="0 0 0.0584">
                        <joint name="finger2" type="slide" axis="0 -1 0" range="0 0.04"/>
                        <geom name="right_pad" type="box" size="0.01 0.005 0.025" pos="0 -0.005 0.025" mass="0.02"/>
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
    <body name="cubeA" pos="0.05 0.05 0.02">
      <freejoint/>
      <geom name="cubeA" type="box" size="0.02 0.02 0.02" rgba="1 0 0 1" mass="0.064"/>
    </body>
    <body name="cubeB" pos="-0.05 -0.08 0.02">
      <freejoint/>
      <geom name="cubeB" type="box" size="0.02 0.02 0.02" rgba="0 1 0 1" mass="0.064"/>
    </body>
  </worldbody>
  <actuator>
    <position name="a1" joint="j1"/>
    <position name="a2" joint="j2"/>
    <position name="a3" joint="j3"/>
    <position name="a4" joint="j4" ctrlrange="-3.07 -0.07" ctrllimited="true"/>
    <position name="a5" joint="j5"/>
    <position name="a6" joint="j6"/>
    <position name="a7" joint="j7"/>
    <position name="finger1" joint="finger1" kp="100"/>
    <position name="finger2" joint="finger2" kp="100"/>
  </actuator>
</mujoco>
