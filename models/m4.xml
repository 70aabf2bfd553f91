<!--
  M4-like drive-and-fly morphobot (after Sihite et al., Nature Comms 2023), for C MuJoCo and MJX.

  ~6.0 kg, about 0.70 m long x 0.40 m wide. Four wheel-legs on hip hinges about the body x axis:
    hip = 0        rover posture: legs down, wheel axes lateral (y), driving;
    hip = +-0.785  crouch posture: legs splayed 45 deg, body lower and wider;
    hip = +-1.571  flight posture: legs outboard, wheel axes vertical, wheels act as rotors.
  Left legs fold with +angle, right legs with -angle (both fold outward).

  MJX rules this model follows:
    * wheels are spheres (MJX cannot collide cylinders with height fields);
    * the chassis box is visual/inertial only (contype=conaffinity=0); two small belly spheres catch
      high-centring on obstacles;
    * every geom that touches the height field has margin = gap = 0;
    * wheels do not collide with each other (contype/conaffinity bits), so only wheel-ground and
      belly-ground pairs exist;
    * implicitfast integrator plus wheel armature keeps light velocity-controlled wheels stable.

  The height field "terrain" is a placeholder. m4jax.robot.spec loads this file; m4jax.sim.model (label
  rollouts) and m4jax.loop.world (the closed loop) set nrow/ncol/size and the data in memory.
-->
<mujoco model="m4">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01" integrator="implicitfast" iterations="4" ls_iterations="4">
    <flag eulerdamp="disable"/>
  </option>

  <default>
    <geom contype="0" conaffinity="0" margin="0" gap="0" friction="1.0 0.02 0.001" solref="0.02 1"/>
    <default class="ground_touch">
      <geom contype="1" conaffinity="0" condim="3"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" density="0"/>
    </default>
    <default class="hip">
      <joint type="hinge" axis="1 0 0" range="-1.7 1.7" damping="1.0" armature="0.01"/>
      <position kp="60" forcerange="-15 15" ctrlrange="-1.65 1.65"/>
    </default>
    <default class="wheel">
      <joint type="hinge" axis="0 1 0" damping="0.02" armature="0.01"/>
      <velocity kv="1.0" forcerange="-2 2" ctrlrange="-30 30"/>
    </default>
    <default class="thrust">
      <motor gear="0 0 1 0 0 0" ctrlrange="0 20"/>
    </default>
  </default>

  <!-- Facts about the robot that no MuJoCo element holds (read by m4jax.robot; docs/energy.md):
       rotor_radius: propeller radius, m. The wheels act as the rotors in the flight posture, so the rotor
       cannot be larger than the wheel sphere (0.09 m); the power model's disk area is pi r^2 per rotor. -->
  <custom>
    <numeric name="rotor_radius" data="0.09"/>
  </custom>

  <asset>
    <hfield name="terrain" nrow="48" ncol="48" size="1.175 1.175 2.0 0.1"/>
  </asset>

  <worldbody>
    <geom name="terrain" type="hfield" hfield="terrain" contype="0" conaffinity="1" rgba="0.55 0.5 0.45 1"/>

    <body name="chassis" pos="0 0 0.4">
      <freejoint name="root"/>
      <geom name="chassis" type="box" size="0.17 0.09 0.07" mass="3.6" rgba="0.2 0.2 0.25 1"/>
      <geom name="belly_front" class="ground_touch" type="sphere" size="0.04" pos="0.10 0 -0.07" mass="0"/>
      <geom name="belly_rear" class="ground_touch" type="sphere" size="0.04" pos="-0.10 0 -0.07" mass="0"/>
      <site name="imu" pos="0 0 0"/>

      <!-- legs: hip at the chassis corner, 0.14 m link, wheel sphere r = 0.09 at its end -->
      <body name="leg_fl" pos="0.26 0.11 0">
        <joint name="hip_fl" class="hip"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.14" size="0.015" mass="0.3" rgba="0.3 0.3 0.3 1"/>
        <site name="rotor_fl" pos="0 0 -0.14" zaxis="0 1 0"/>
        <body name="wheel_fl" pos="0 0 -0.14">
          <joint name="wheel_fl" class="wheel"/>
          <geom name="wheel_fl" class="ground_touch" type="sphere" size="0.09" mass="0.3" rgba="0.1 0.1 0.1 1"/>
        </body>
      </body>
      <body name="leg_rl" pos="-0.26 0.11 0">
        <joint name="hip_rl" class="hip"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.14" size="0.015" mass="0.3" rgba="0.3 0.3 0.3 1"/>
        <site name="rotor_rl" pos="0 0 -0.14" zaxis="0 1 0"/>
        <body name="wheel_rl" pos="0 0 -0.14">
          <joint name="wheel_rl" class="wheel"/>
          <geom name="wheel_rl" class="ground_touch" type="sphere" size="0.09" mass="0.3" rgba="0.1 0.1 0.1 1"/>
        </body>
      </body>
      <body name="leg_fr" pos="0.26 -0.11 0">
        <joint name="hip_fr" class="hip"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.14" size="0.015" mass="0.3" rgba="0.3 0.3 0.3 1"/>
        <site name="rotor_fr" pos="0 0 -0.14" zaxis="0 -1 0"/>
        <body name="wheel_fr" pos="0 0 -0.14">
          <joint name="wheel_fr" class="wheel"/>
          <geom name="wheel_fr" class="ground_touch" type="sphere" size="0.09" mass="0.3" rgba="0.1 0.1 0.1 1"/>
        </body>
      </body>
      <body name="leg_rr" pos="-0.26 -0.11 0">
        <joint name="hip_rr" class="hip"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.14" size="0.015" mass="0.3" rgba="0.3 0.3 0.3 1"/>
        <site name="rotor_rr" pos="0 0 -0.14" zaxis="0 -1 0"/>
        <body name="wheel_rr" pos="0 0 -0.14">
          <joint name="wheel_rr" class="wheel"/>
          <geom name="wheel_rr" class="ground_touch" type="sphere" size="0.09" mass="0.3" rgba="0.1 0.1 0.1 1"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- order matters: m4jax.sim.modes builds ctrl vectors in this order -->
    <position name="hip_fl" joint="hip_fl" class="hip"/>
    <position name="hip_rl" joint="hip_rl" class="hip"/>
    <position name="hip_fr" joint="hip_fr" class="hip"/>
    <position name="hip_rr" joint="hip_rr" class="hip"/>
    <velocity name="wheel_fl" joint="wheel_fl" class="wheel"/>
    <velocity name="wheel_rl" joint="wheel_rl" class="wheel"/>
    <velocity name="wheel_fr" joint="wheel_fr" class="wheel"/>
    <velocity name="wheel_rr" joint="wheel_rr" class="wheel"/>
    <!-- thrust along the rotor axis plus the propeller's drag torque about it, 0.02 N m per N of thrust (a
         typical torque/thrust ratio, 0.01-0.03 m); fl and rr spin one way, rl and fr the other (m4jax.robot.SPIN).
         Without it four body-z forces cannot control yaw. -->
    <motor name="thrust_fl" site="rotor_fl" class="thrust" gear="0 0 1 0 0 0.02"/>
    <motor name="thrust_rl" site="rotor_rl" class="thrust" gear="0 0 1 0 0 -0.02"/>
    <motor name="thrust_fr" site="rotor_fr" class="thrust" gear="0 0 1 0 0 -0.02"/>
    <motor name="thrust_rr" site="rotor_rr" class="thrust" gear="0 0 1 0 0 0.02"/>
  </actuator>
</mujoco>
