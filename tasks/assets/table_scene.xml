<!--
  The shared tabletop scene of every task (ManiSkill's TableSceneBuilder), for
  MuJoCo 2.2.2. Include it first in a scene file:  <include file="table_scene.xml"/>

  World frame: z up, the table top is the plane z = 0. Table box 2.418 x 1.209 x 0.9196 m
  yawed +pi/2 about z, centred at x = -0.12, so its top spans x in [-0.7245, 0.4845],
  y in [-1.209, 1.209]. Ground plane at z = -0.9196429. The table collides as the plane
  z = 0 ("table_top"; see below why), the box is drawn.

  Physics (the choice, and why; measured with eval/examples/physics_candidates.rs: solver
  success per task and controller, the held cube's creep in the hand over a 3 s transport,
  exact replay, conformance with the recorded ManiSkill responses, step rate):
    * timestep 0.005 s = 200 Hz, i.e. 10 physics steps per 20 Hz control step (ManiSkill runs
      100 Hz PhysX with 5 substeps). The arm drive (tasks/src/sim.rs) is solved in code in 8
      sub-iterations per step and clamped per 10 ms window, PhysX's step. 100 Hz was tried:
      the 25 g fingers under kp = 1000 are then at the explicit stability edge; with finger
      armature 0.05 the pinch holds but StackCube drops to 0.97 and the creep doubles
      (4.2 mm mean), so it was not adopted. The task crate takes the substep count as
      round(0.05 / timestep), so changing the timestep here keeps 20 Hz control.
    * Euler integrator: the arm carries no stiff passive force any more (its drive is in
      code), and Euler still treats the fingers' joint damping (100) implicitly; it is cheaper
      than the implicit integrator, whose velocity derivative of a clamped actuator is wrong
      in 2.2.2 anyway.
    * pyramidal friction cones (MuJoCo's default). Elliptic cones with the fingers'
      friction 2.0 make the normal contact several times softer at this timestep
      (a pinched cube sank 6-12 mm into the fingertips); pyramidal holds it with
      about 2.6 mm of soft-contact penetration at the 27 N pinch force.
    * contact solref (0.01, 1) = the stiffest time constant allowed at this timestep
      (2 x timestep), solimp (0.95, 0.99, 0.001).
    * Newton solver, 50 iterations, tolerance 1e-10, 10 noslip iterations. Cheaper settings
      were measured (30 seeds per task and controller): tolerance 1e-6, 10 iterations and
      2 noslip iterations each keep every solver at 1.00, the creep (2.08 mm mean, 3.79 mm
      max over 10 PickCube transports) and the conformance unchanged, and none is measurably
      faster (Newton converges in a few iterations, noslip in one or two). Only dropping
      noslip is: 1.8x the step rate, because it also skips MuJoCo's dense constraint
      projection (about a fifth of a step), but the creep grows to 2.71 / 4.37 mm, past the
      bound, so noslip stays.
  Default contact material 0.3 sliding friction (ManiSkill's default), restitution 0.

  Cameras (SAPIEN look_at(eye, target, up=+z) converted to MuJoCo xyaxes with
  mj_x = -sapien_left, mj_y = sapien_up; a MuJoCo camera looks along its -z):
    * base_camera: eye (0.3, 0, 0.6) -> target (-0.1, 0, 0.1), 128x128, fovy pi/2.
    * render_camera: eye (0.6, 0.7, 0.6) -> (0, 0, 0.35), 512x512, fovy 1.0 rad.
  Image sizes are not part of MJCF; the renderer takes them (128 for sensors, 512 for
  render_camera). MuJoCo 2.2.2 has one near/far for all cameras: near = znear*extent,
  far = zfar*extent; with extent fixed to 1 this gives ManiSkill's 0.01 / 100 m.

  Geom groups: 0 world (table, ground), 1 robot, 2 objects and visible markers,
  4 sites, 5 markers hidden from sensor cameras (PickCube's goal). MuJoCo's default
  mjvOption shows groups 0-2 only.
-->
<mujoco model="table_scene">
  <compiler angle="radian" coordinate="local" inertiafromgeom="auto"/>
  <option timestep="0.005" integrator="Euler" cone="pyramidal" impratio="1"
          solver="Newton" iterations="50" tolerance="1e-10" noslip_iterations="10"
          gravity="0 0 -9.81"/>
  <size njmax="600" nconmax="150"/>
  <statistic extent="1" center="0 0 0.2"/>

  <visual>
    <global offwidth="512" offheight="512" fovy="45"/>
    <quality offsamples="0" shadowsize="1024"/>
    <map znear="0.01" zfar="100"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0 0 0" specular="0 0 0"/>
  </visual>

  <default>
    <geom friction="0.3 0.005 0.0001" solref="0.01 1" solimp="0.95 0.99 0.001"/>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.42 0.44 0.47" rgb2="0.36 0.38 0.41"/>
    <material name="ground" texture="grid" texrepeat="40 40" reflectance="0"/>
    <material name="table" rgba="0.82 0.72 0.58 1" reflectance="0" specular="0.1"/>
  </asset>

  <worldbody>
    <!-- ManiSkill's light directions; the intensities are lower than its (1, 1, 1) because
         MuJoCo's fixed-function lighting adds them up and would saturate the table top. -->
    <light name="sun1" directional="true" castshadow="true" pos="-1 -1 2" dir="1 1 -1" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <light name="sun2" directional="true" castshadow="false" pos="0 0 2" dir="0 0 -1" diffuse="0.4 0.4 0.4" specular="0.1 0.1 0.1"/>

    <!-- A plane's third size is only its rendering grid spacing: MuJoCo draws a plane as a
         grid of quads, and 0.1 m over 100 m x 100 m was 250000 quads, a third of a sensor
         frame's cost on the software renderer. Collisions do not read it. -->
    <geom name="ground" type="plane" pos="0 0 -0.9196429" size="50 50 5" material="ground"
          contype="1" conaffinity="1" group="0"/>
    <!-- The table's collision is the plane z = 0 (MuJoCo 2.2.2's box-box test produces bogus
         contacts over a metre deep between the 4 cm cubes and a table-sized box, which launch
         the cube), so objects pushed past the table edge do not fall. The box is visual only;
         the plane sits in group 3 so it is not drawn over the box top. -->
    <geom name="table" type="box" pos="-0.12 0 -0.45982145" size="0.6045 1.209 0.45982145"
          material="table" contype="0" conaffinity="0" group="0"/>
    <geom name="table_top" type="plane" pos="-0.12 0 0" size="0.6045 1.209 0.01"
          contype="1" conaffinity="1" group="3" rgba="0.82 0.72 0.58 1"/>

    <camera name="base_camera" pos="0.3 0 0.6" fovy="90"
            xyaxes="0 1 0 -0.780869 0 0.624695"/>
    <camera name="render_camera" pos="0.6 0.7 0.6" fovy="57.29578"
            xyaxes="-0.759257 0.650791 0 -0.170320 -0.198707 0.965146"/>
  </worldbody>
</mujoco>
